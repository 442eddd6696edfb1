"""The FMU-kind switch: ``NRM_FMU_KIND`` / ``--fmu-kind`` native|python, and
every command on both kinds.

Each command runs with ``--fmu-kind KIND`` in a folder that holds only that
kind's LumbarExtensor (``NRM_FMU_DIR``, laid out as ``dist/``: Python FMUs
at the top, native ones in ``native/``) and a cache that cannot be written:
a lookup of the other kind fails, so a command that succeeds ran the kind
asked for. The answers are compared with the Python FMU's, the readable
reference, run through the API in this process, and with the paper where it
gives a figure. The native cases skip where the tree has no native
LumbarExtensor.
"""

import csv
import json
import os

import numpy as np
import pytest

from nrm.experiments.mvc import emulate_mvc
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.fmi import cache as fmu_cache
from nrm.fmi.session import FmuSession
from nrm.frontends.cli import main
from nrm.frontends.paper import TABLE1
from nrm.subject import PERSON2

SUBJECT = ["--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58",
           "--shoulder-height", "0.68", "--body-mass", "60"]
KINDS = ("python", "native")
OTHERS = ("TrainerDevice", "ActivationController")


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def python_session(fmu_path):
    s = FmuSession(fmu_path, instance_name="reference")
    yield s
    s.close()


def _kind_folder(root, kind, fmu_path, trainer_path, controller_path, native):
    """``root`` laid out as dist/ with only ``kind``'s LumbarExtensor."""
    root.mkdir()
    python = {"LumbarExtensor": fmu_path, "TrainerDevice": trainer_path,
              "ActivationController": controller_path}
    if kind == "native":
        (root / "native").mkdir()
        for f in native.glob("*.fmu"):
            os.symlink(f, root / "native" / f.name)
        del python["LumbarExtensor"]
    for name, path in python.items():
        os.symlink(path, root / f"{name}.fmu")
    return root


@pytest.fixture(params=KINDS)
def kind(request, tmp_path, monkeypatch, fmu_path, trainer_path, controller_path):
    """The kind, with NRM_FMU_DIR holding only its LumbarExtensor and an
    unwritable cache (see the module notes)."""
    native = request.getfixturevalue("native_dir") if request.param == "native" else None
    folder = _kind_folder(tmp_path / f"dist-{request.param}", request.param, fmu_path,
                          trainer_path, controller_path, native)
    (tmp_path / "not-a-folder").write_text("")
    monkeypatch.delenv("NRM_FMU", raising=False)
    monkeypatch.delenv("NRM_FMU_KIND", raising=False)
    monkeypatch.setenv("NRM_FMU_DIR", str(folder))
    monkeypatch.setenv("NRM_CACHE_DIR", str(tmp_path / "not-a-folder" / "cache"))
    return request.param


# --- the switch ---------------------------------------------------------------------

def test_the_kind_is_read_from_the_file(fmu_path, request):
    assert fmu_cache.fmu_kind_of(fmu_path) == "python"
    native = request.getfixturevalue("native_dir") / "LumbarExtensor.fmu"
    assert fmu_cache.fmu_kind_of(native) == "native"


def test_requested_kind(monkeypatch):
    monkeypatch.delenv("NRM_FMU_KIND", raising=False)
    default = "native" if fmu_cache.native_available() else "python"
    assert fmu_cache.requested_kind() == (default, False)
    monkeypatch.setenv("NRM_FMU_KIND", "python")
    assert fmu_cache.requested_kind() == ("python", True)
    assert fmu_cache.requested_kind("native") == ("native", True)
    fmu_cache.select_kind("native")
    try:
        assert fmu_cache.requested_kind() == ("native", True)
    finally:
        fmu_cache.select_kind(None)
    monkeypatch.setenv("NRM_FMU_KIND", "rust")
    with pytest.raises(ValueError, match="NRM_FMU_KIND = 'rust' is unknown; allowed: "
                                         "native, python"):
        fmu_cache.requested_kind()
    with pytest.raises(ValueError, match="fmu_kind = 'c' is unknown"):
        fmu_cache.fmu_path(kind="c")


def test_a_bad_kind_is_one_line_and_exit_2(capsys, monkeypatch):
    code, _, err = run(capsys, "predict", *SUBJECT, "--reps", "10", "--fmu-kind", "rust")
    assert code == 2 and err.count("\n") == 1 and "invalid choice: 'rust'" in err
    monkeypatch.setenv("NRM_FMU_KIND", "rust")
    code, _, err = run(capsys, "predict", *SUBJECT, "--reps", "10", "--method", "simulate")
    assert code == 2 and err.count("\n") == 1
    assert "NRM_FMU_KIND = 'rust' is unknown; allowed: native, python" in err


def test_nrm_fmu_against_nrm_fmu_kind(capsys, monkeypatch, fmu_path):
    monkeypatch.setenv("NRM_FMU", str(fmu_path))
    monkeypatch.setenv("NRM_FMU_KIND", "native")
    code, _, err = run(capsys, "predict", *SUBJECT, "--reps", "10", "--method", "simulate")
    assert code == 2 and err.count("\n") == 1
    assert f"NRM_FMU = {fmu_path} is a python FMU but NRM_FMU_KIND = native" in err
    monkeypatch.setenv("NRM_FMU_KIND", "python")      # agreeing: used
    assert fmu_cache.fmu_path() == fmu_path


def test_nrm_fmu_may_be_native(monkeypatch, native_dir):
    native = native_dir / "LumbarExtensor.fmu"
    monkeypatch.setenv("NRM_FMU", str(native))
    monkeypatch.delenv("NRM_FMU_KIND", raising=False)
    assert fmu_cache.fmu_path() == native
    fmu_cache.select_kind("python")       # an explicit --fmu-kind beats NRM_FMU
    try:
        assert fmu_cache.fmu_kind_of(fmu_cache.fmu_path()) == "python"
    finally:
        fmu_cache.select_kind(None)


def test_the_other_kind_is_not_found_in_a_kind_folder(kind, capsys):
    other = "native" if kind == "python" else "python"
    code, _, err = run(capsys, "predict", *SUBJECT, "--reps", "10", "--method", "simulate",
                       "--fmu-kind", other)
    assert code == 2 and err.count("\n") == 1
    assert ("not-a-folder" in err if fmu_cache.native_available() else
            "this nrm has no native LumbarExtensor FMU" in err)
    assert fmu_cache.fmu_kind_of(fmu_cache.fmu_path(kind=kind)) == kind


def test_no_c_compiler_is_one_line(capsys, monkeypatch, tmp_path):
    if not fmu_cache.native_available():
        pytest.skip("no native LumbarExtensor in this tree")
    for name in ("NRM_FMU", "NRM_FMU_DIR", "NRM_FMU_KIND"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("NRM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setenv("PATH", str(tmp_path))       # no cc, gcc or clang either
    code, _, err = run(capsys, "predict", *SUBJECT, "--reps", "10", "--method", "simulate")
    assert code == 2 and err.count("\n") == 1
    assert "none was found (cc, gcc or clang; or set CC)" in err
    assert "--fmu-kind python" in err


# --- every command on both kinds ---------------------------------------------------

def test_predict(kind, capsys, python_session):
    code, out, err = run(capsys, "predict", *SUBJECT, "--reps", "10", "--method", "simulate",
                         "--json", "--fmu-kind", kind)
    assert code == 0, err
    got = json.loads(out)["simulated_kg"]
    assert got == pytest.approx(TABLE1[1][5], rel=0.02)       # the paper's m_sim
    assert got == pytest.approx(simulated_nrm(PERSON2, 10, session=python_session).load_kg,
                                abs=1e-6)


def test_mvc_emulate(kind, capsys, tmp_path, python_session):
    out = tmp_path / "mvc.csv"
    code, _, err = run(capsys, "mvc", "emulate", "--m-max", "119.82", "--t-s", "0.11",
                       "--t-fat", "6.99", "--fit-min", "0.58", "--duration", "5", "-o", out,
                       "--fmu-kind", kind)
    assert code == 0, err
    with open(out) as f:
        rows = list(csv.reader(f))[1:]
    got = np.array([[float(x) for x in r] for r in rows])
    ref = emulate_mvc(PERSON2, duration=5.0, session=python_session)
    assert np.allclose(got[:, 1], ref.moment, rtol=1e-9, atol=1e-9 * 119.82)


def test_invert(kind, capsys, tmp_path):
    code, out, err = run(capsys, "invert", *SUBJECT, "--load", "39", "--reps", "12", "-o",
                         tmp_path / "a.csv", "--json", "--fmu-kind", kind)
    assert code == 0, err
    data = json.loads(out)
    assert data["exhausted"] is True and data["reps_completed"] == 10
    assert data["t_exhausted_s"] == pytest.approx(43.0, abs=0.05)


def test_prescribe(kind, capsys, python_session):
    code, out, err = run(capsys, "prescribe", *SUBJECT, "--reps", "10", "--method", "simulate",
                         "--json", "--fmu-kind", kind)
    assert code == 0, err
    row, = json.loads(out)["rows"]
    assert row["simulated_kg"] == pytest.approx(
        simulated_nrm(PERSON2, 10, session=python_session).load_kg, abs=1e-6)


def test_virtual_test(kind, capsys):
    code, out, err = run(capsys, "virtual-test", *SUBJECT, "--load", 39, "--step", 0.02,
                         "--json", "--fmu-kind", kind)
    assert code == 0, err
    d = json.loads(out)
    assert d["reps"] == 10 and d["cause"] == "saturation"
    assert d["t_end"] == pytest.approx(42.983, abs=0.005)


def test_device_study(kind, capsys, tmp_path):
    table = tmp_path / "reps.csv"
    code, out, err = run(capsys, "device-study", *SUBJECT, "--load", 39, "--vary",
                         "Theta_lever=0:0.8728:2", "--step", 0.02, "-o", table,
                         "--fmu-kind", kind)
    assert code == 0, err
    with open(table) as f:
        assert [int(r["reps"]) for r in csv.DictReader(f)] == [10, 8]


def test_ssp_export(kind, capsys, tmp_path, python_session):
    rec = tmp_path / "mvc.csv"
    emulate_mvc(PERSON2, noise=1.0, seed=3, session=python_session).to_csv(rec)
    code, out, err = run(capsys, "ssp", "export", "--mvc", rec, "--shoulder-height", "0.68",
                         "--body-mass", "60", "-o", tmp_path / "s.ssv", "--json",
                         "--fmu-kind", kind)
    assert code == 0, err
    m_stack = json.loads(out)["m_stack_kg"]
    assert 0.9 * TABLE1[1][5] < m_stack < 1.1 * TABLE1[1][5]


@pytest.fixture(scope="module")
def python_package(tmp_path_factory, fmu_path, trainer_path, controller_path):
    from ssp_packages import build, fmus
    folder = tmp_path_factory.mktemp("ssp-python")
    return build(folder, fmus(fmu_path, trainer_path, controller_path),
                 names=("LumbarTraining",))["LumbarTraining"]


def _ssp_result(capsys, package, out):
    code, text, err = run(capsys, "ssp", "run", package, "--stop-time", "10", "-o", out,
                          "--json")
    assert code == 0, err
    with open(out) as f:
        rows = list(csv.reader(f))
    return json.loads(text), rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


def test_ssp_run(kind, capsys, tmp_path, python_package):
    """The package carries its FMUs: a package over the kind's FMUs runs and
    gives the Python package's trajectories (1e-9 of each column's range)."""
    from ssp_packages import build
    folder = os.environ["NRM_FMU_DIR"]
    fmus = {name: fmu_cache.fmu_path(name, kind=kind) for name in
            ("LumbarExtensor",) + OTHERS}
    assert str(fmus["LumbarExtensor"]).startswith(folder)
    package = build(tmp_path / "pkg", fmus, names=("LumbarTraining",))["LumbarTraining"]
    summary, header, got = _ssp_result(capsys, package, tmp_path / "k.csv")
    ref_summary, ref_header, ref = _ssp_result(capsys, python_package, tmp_path / "p.csv")
    assert header == ref_header and got.shape == ref.shape
    span = np.maximum(np.ptp(ref, axis=0), 1e-300)
    assert np.all(np.abs(got - ref) <= 1e-9 * span + 1e-12)
    assert summary["final"] == ref_summary["final"] or all(
        summary["final"][k] == pytest.approx(v, rel=1e-9, abs=1e-12)
        for k, v in ref_summary["final"].items())


@pytest.mark.parametrize("workers", ["0", "2"])
def test_batch_local(kind, workers, capsys, tmp_path, monkeypatch, fmu_path):
    from batch_support import as_pairs, cohort, read_results, serial, write
    rows = cohort(6, seed=31)
    with monkeypatch.context() as m:        # the reference: the Python FMU
        m.setenv("NRM_FMU", str(fmu_path))
        ref = serial(rows, (10,))
    cohort_file = write(rows, tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    code, _, err = run(capsys, "batch", cohort_file, "-o", out, "--workers", workers,
                       "--fmu-kind", kind)
    assert code == 0, err
    _, written = read_results(out)
    got = as_pairs(written)
    assert got.keys() == ref.keys()
    for key, (closed, simulated) in ref.items():
        assert got[key][0] == closed
        assert got[key][1] == pytest.approx(simulated, abs=1e-6)
