"""`nrm virtual-test` and `nrm device-study`: the CLI contract, the design
study's table and figure, and bad input (exit 2, one line on stderr, no
file left behind). Through the FMUs built from the working tree (conftest
points NRM_FMU / NRM_FMU_DIR at them)."""

import csv
import json

import pytest

from nrm.experiments.device_study import check_grid, parse_vary
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.experiments.virtual_test import VirtualBench
from nrm.frontends.cli import main
from nrm.subject import PERSON2

SUBJECT = ["--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58",
           "--shoulder-height", "0.68", "--body-mass", "60"]
PNG = b"\x89PNG\r\n\x1a\n"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def files(folder):
    """Every file in ``folder`` (temporary files included)."""
    return sorted(p.name for p in folder.iterdir())


# --- virtual-test -----------------------------------------------------------------------

def test_virtual_test_json_and_plot(capsys, tmp_path):
    """Person 2 at 39 kg, ideal trainer: 10 repetitions, the set ends by
    saturation at 42.983 s (mode 3's exhaustion: 42.983 s)."""
    fig = tmp_path / "set.png"
    code, out, err = run(capsys, "virtual-test", *SUBJECT, "--load", 39, "--step", 0.02,
                         "--json", "--plot", fig)
    assert code == 0, err
    d = json.loads(out)
    for key in ("reps", "t_end", "cause", "load_kg", "stop", "step", "trunk_reps",
                "trunk_failed", "fit_end", "a_ff_peak", "trainer", "subject", "plot"):
        assert key in d, key
    assert d["reps"] == 10 and d["cause"] == "saturation" and d["stop"] == "saturation"
    assert d["t_end"] == pytest.approx(42.983, abs=0.005)
    assert d["trainer"]["m_stack"] == 39.0 and d["trainer"]["r0"] == pytest.approx(0.1496)
    assert fig.read_bytes().startswith(PNG)
    assert files(tmp_path) == ["set.png"]


def test_virtual_test_trainer_options_and_text(capsys):
    """The hand trial's trainer by options: 4 repetitions at 39 kg."""
    code, out, err = run(capsys, "virtual-test", *SUBJECT, "--load", 39, "--step", 0.02,
                         "--cam-slope", -0.2, "--friction", 20, "--viscous", 50,
                         "--stack-inertia")
    assert code == 0, err
    assert "repetitions           4" in out
    assert "(saturation)" in out


def test_virtual_test_find_nrm(capsys, session):
    """--find-nrm 10 gives the inversion-based 10-RM of person 2 (39.157 kg)
    within the search tolerance; --stop rom a heavier one."""
    code, out, err = run(capsys, "virtual-test", *SUBJECT, "--find-nrm", 10, "--step", 0.05,
                         "--tolerance", 0.05, "--json")
    assert code == 0, err
    d = json.loads(out)
    inv = simulated_nrm(PERSON2, 10, session=session).load_kg
    assert d["nrm_kg"] == pytest.approx(inv, abs=0.06)
    assert d["nrm_reps"] == 10 and d["reps"] == 10 and d["evaluations"] <= 6
    assert d["bracket"][1] - d["bracket"][0] <= 0.05
    code, out, err = run(capsys, "virtual-test", *SUBJECT, "--find-nrm", 10, "--step", 0.05,
                         "--tolerance", 0.05, "--stop", "rom", "--json")
    assert code == 0, err
    assert json.loads(out)["nrm_kg"] > 1.02 * inv


# --- device-study -----------------------------------------------------------------------

def test_device_study_nrm_table_and_plot(capsys, tmp_path):
    """A 2 x 2 grid of Coulomb friction and cam slope: one row per point,
    the N-RM falls with friction and with the shrinking cam arm, the ideal
    corner is the ideal trainer's N-RM. Measured (20 ms): F_coulomb 0 / 20
    N and cam_slope -0.2 / 0: 36.94, 39.16, 35.41, 37.57 kg."""
    table, fig = tmp_path / "study.csv", tmp_path / "study.png"
    code, out, err = run(capsys, "device-study", *SUBJECT, "--reps", 10,
                         "--vary", "F_coulomb=0:20:2", "--vary", "cam_slope=-0.2:0:2",
                         "--step", 0.05, "--tolerance", 0.05, "-o", table, "--plot", fig,
                         "--json")
    assert code == 0, err
    d = json.loads(out)
    with open(table) as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["F_coulomb", "cam_slope", "nrm_kg", "evaluations", "status"]
    assert {r["status"] for r in rows} == {"ok"}
    assert len(rows) == 4 == len(d["rows"])
    nrm = {(float(r["F_coulomb"]), float(r["cam_slope"])): float(r["nrm_kg"]) for r in rows}
    assert nrm[(0.0, 0.0)] == pytest.approx(d["ideal"], abs=0.06)
    assert nrm[(20.0, 0.0)] < nrm[(0.0, 0.0)] - 1.0
    assert nrm[(0.0, -0.2)] < nrm[(0.0, 0.0)] - 1.0
    assert nrm[(20.0, -0.2)] < min(nrm[(20.0, 0.0)], nrm[(0.0, -0.2)])
    assert [p["unit"] for p in d["parameters"]] == ["N", "1/rad"]
    assert fig.read_bytes().startswith(PNG)
    assert files(tmp_path) == ["study.csv", "study.png"]


def test_device_study_repetitions_at_a_load(capsys, tmp_path):
    """--load instead of --reps: the repetitions at 39 kg over the lever's
    inertia; 0.87 kg.m2 (the stack's reflected inertia) costs 2 of 10."""
    table = tmp_path / "reps.csv"
    code, out, err = run(capsys, "device-study", *SUBJECT, "--load", 39,
                         "--vary", "Theta_lever=0:0.8728:2", "--step", 0.02, "-o", table)
    assert code == 0, err
    with open(table) as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["Theta_lever", "reps", "t_end_s", "cause", "status"]
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert [int(r["reps"]) for r in rows] == [10, 8]
    assert "ideal trainer: 10 repetitions at 39 kg" in out


# --- bad input --------------------------------------------------------------------------

STUDY = ["device-study", *SUBJECT, "--reps", "10"]


@pytest.mark.parametrize("argv, text", [
    (STUDY + ["--vary", "friction=0:20:3"],
     "friction is not a parameter of TrainerDevice; allowed: r0, cam_slope"),
    (STUDY + ["--vary", "stack_inertia=0:1:2"], "is not a Real parameter of TrainerDevice"),
    (STUDY + ["--vary", "m_stack=30:40:3"], "m_stack is the load"),
    (STUDY + ["--vary", "F_coulomb=0:20"], "expected PARAM=START:STOP:COUNT"),
    (STUDY + ["--vary", "F_coulomb=zero:20:3"], "START and STOP must be numbers"),
    (STUDY + ["--vary", "F_coulomb=0:20:2.5"], "COUNT must be a whole number"),
    (STUDY + ["--vary", "F_coulomb=0:20:51"], "COUNT = 51 is out of range"),
    (STUDY + ["--vary", "F_coulomb=0:20:0"], "COUNT = 0 is out of range"),
    (STUDY + ["--vary", "F_coulomb=0:20:10", "--vary", "c_visc=0:50:10",
              "--vary", "cam_slope=-0.2:0:3"], "the grid has 300 points"),
    (STUDY + ["--vary", "F_coulomb=-5:20:3"], "-5 is out of range; allowed: [0, 10000] N"),
    (STUDY + ["--vary", "g=0:9.81:2"], "g is not a design parameter of the trainer"),
    (STUDY + ["--vary", "r0=0:0.2:2"], "0 is out of range; allowed: [0.01, 2] m"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "--friction", "5"], "conflicts with"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "--vary", "F_coulomb=1:2:2"], "given twice"),
    (STUDY + ["--vary", "cam_slope=-20:-10:2"], "grid point cam_slope = -20"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "--step", "0"], "--step: 0 is out of range"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "--step", "-0.01"], "is out of range"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "--step", "0.5"], "allowed: (0, 0.1] s"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "--load", "39"], "give either --reps N"),
    (["device-study", *SUBJECT, "--vary", "F_coulomb=0:20:3"], "give either --reps N"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "-o", "no/such/folder/t.csv"], "does not exist"),
    (STUDY + ["--vary", "F_coulomb=0:20:3", "--plot", "fig.txt"], "must be a .png"),
    (["virtual-test", *SUBJECT], "give --load KG"),
    (["virtual-test", *SUBJECT, "--load", "39", "--step", "0"], "--step: 0 is out of range"),
    (["virtual-test", *SUBJECT, "--load", "600"], "--load: 600 is out of range"),
    (["virtual-test", *SUBJECT, "--load", "39", "--stop", "therapist"], "invalid choice"),
    (["virtual-test", *SUBJECT, "--load", "39", "--cam-slope", "-5"],
     "the cam's load arm r(phi)"),
    (["virtual-test", "--shoulder-height", "0.68", "--body-mass", "60", "--load", "39"],
     "give --m-max, --t-fat, --fit-min or --mvc FILE.csv"),
])
def test_bad_input_exits_2_with_one_line_and_no_file(capsys, tmp_path, monkeypatch,
                                                      argv, text):
    monkeypatch.chdir(tmp_path)
    argv = list(argv)
    if "-o" not in argv and argv[0] == "device-study":
        argv += ["-o", "table.csv"]
    if "--plot" not in argv:
        argv += ["--plot", "fig.png"]
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert text in err, err
    assert files(tmp_path) == []


def test_grid_checks_without_the_cli(native_trainer_path, native_fmu_path, native_controller_path):
    bench = VirtualBench({"trunk": native_fmu_path, "trainer": native_trainer_path,
                          "controller": native_controller_path})
    try:
        params = check_grid(bench, [parse_vary("c_visc=0:50:3"), parse_vary("r0 = 0.1:0.2:2")])
        assert [p.values for p in params] == [(0.0, 25.0, 50.0), (0.1, 0.2)]
        assert [p.unit for p in params] == ["N.s/m", "m"]
        assert parse_vary("g=9.81:9.81:1") == ("g", (9.81,))
    finally:
        bench.close()


def test_a_failing_figure_leaves_no_file(capsys, tmp_path, monkeypatch):
    """The table and the figure are renamed into place only when both are
    complete: a figure that fails half-way leaves neither (nor a
    temporary file)."""
    import nrm.frontends.virtual_plots as plots

    def broken(study, path):
        with open(path, "wb") as f:
            f.write(PNG)
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots, "plot_device_study", broken)
    code, out, err = run(capsys, "device-study", *SUBJECT, "--load", 39,
                         "--vary", "F_coulomb=0:20:2", "--step", 0.05,
                         "-o", tmp_path / "t.csv", "--plot", tmp_path / "f.png")
    assert code == 2 and err == "nrm: error: disk full\n"
    assert files(tmp_path) == []


def test_design_review_figure_shows_units_and_one_line_per_second_value(tmp_path):
    """The figure of a 3 x 2 study (made-up numbers, no FMU): x axis the first
    parameter with its unit, y axis the N-RM in kg, the change against the
    ideal trainer in % on the right, one line per value of the second
    parameter, the ideal trainer as a reference line."""
    from nrm.experiments.device_study import DeviceStudy, StudyParameter, StudyRow
    from nrm.frontends.virtual_plots import plot_device_study

    params = (StudyParameter("F_coulomb", "N", (0.0, 10.0, 20.0)),
              StudyParameter("cam_slope", "1/rad", (-0.2, 0.0)))
    rows = tuple(StudyRow({"F_coulomb": f, "cam_slope": k}, nrm_kg=39.0 - 0.08 * f + 10 * k,
                          evaluations=3) for f in (0.0, 10.0, 20.0) for k in (-0.2, 0.0))
    study = DeviceStudy("nrm", params, rows, 10, None, "saturation", 0.02, {"c_visc": 5.0},
                        39.0, {"M_max": 119.82, "T_s": 0.11, "fit_min": 0.58, "T_fat": 6.99,
                               "shoulder_height": 0.68, "body_mass": 60.0})
    left, right = plot_device_study(study, tmp_path / "fig.png")
    assert left["xlabel"] == "F_coulomb [N]"
    assert left["ylabel"] == "virtual 10-RM [kg]"
    assert right["ylabel"] == "change against the ideal trainer [%]"
    assert left["lines"] == ["cam_slope = -0.2 1/rad", "cam_slope = 0 1/rad",
                             "ideal trainer: 39.00 kg"]
    assert "base design: c_visc = 5" in left["title"] and "M_max 119.82 N.m" in left["title"]
    assert (tmp_path / "fig.png").read_bytes().startswith(PNG)


def test_cli_error_of_virtual_cli_under_python_m():
    """Under ``python -m nrm.frontends.cli`` the CLI module is __main__ and
    virtual_cli imports a second copy of it: a CliError of virtual_cli is
    still the class main catches (nrm.frontends.errors), so it is a user
    error (exit 2, "error: ..."), not an "internal error"."""
    import subprocess
    import sys

    from nrm.frontends import cli, errors, virtual_cli
    assert cli.CliError is errors.CliError is virtual_cli.CliError
    out = subprocess.run([sys.executable, "-m", "nrm.frontends.cli", "virtual-test",
                          "--shoulder-height", "0.68", "--body-mass", "60", "--load", "39"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == ("error: nrm virtual-test: give --m-max, --t-fat, --fit-min or "
                          "--mvc FILE.csv\n"), out.stderr


def test_device_study_rows_show_their_status(tmp_path):
    """A row whose search failed (0 kg, "too weak") or hit the load ceiling
    is marked in the table (status column) and in the figure (own markers
    with a legend entry); ordinary rows are "ok"."""
    from nrm.experiments.device_study import DeviceStudy, StudyParameter, StudyRow
    from nrm.frontends.virtual_plots import plot_device_study

    params = (StudyParameter("F_coulomb", "N", (0.0, 10.0, 20.0)),)
    rows = (StudyRow({"F_coulomb": 0.0}, nrm_kg=500.0, evaluations=9, status="at ceiling"),
            StudyRow({"F_coulomb": 10.0}, nrm_kg=39.0, evaluations=3, status="ok"),
            StudyRow({"F_coulomb": 20.0}, nrm_kg=0.0, evaluations=2, status="too weak"))
    study = DeviceStudy("nrm", params, rows, 10, None, "saturation", 0.02, {}, 39.0, None)
    assert study.columns() == ["F_coulomb", "nrm_kg", "evaluations", "status"]
    assert [r[-1] for r in study.table()] == ["at ceiling", "ok", "too weak"]
    assert study.as_dict()["columns"][-1] == "status"
    left = plot_device_study(study, tmp_path / "fig.png")[0]
    assert "too weak: search failed: too weak, no load" in left["lines"]
    assert "at ceiling: at the load ceiling" in left["lines"]


@pytest.mark.parametrize("name", ["g", "v_eps", "phi_min", "phi_max", "phi_rest"])
def test_vary_rejects_what_is_no_design_parameter(native_trainer_path, native_fmu_path,
                                                  native_controller_path, name):
    bench = VirtualBench({"trunk": native_fmu_path, "trainer": native_trainer_path,
                          "controller": native_controller_path})
    try:
        with pytest.raises(ValueError) as err:
            check_grid(bench, [(name, (0.1, 0.2))])
        text = str(err.value)
        assert f"--vary {name}: {name} is not a design parameter of the trainer" in text
        assert text.endswith("allowed: r0, cam_slope, cam_curvature, F_coulomb, c_visc, "
                             "Theta_lever"), text
    finally:
        bench.close()
