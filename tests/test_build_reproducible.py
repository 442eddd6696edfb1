"""Two builds of the same sources give the same FMU.

Built twice (nrm.fmi.build.build_in_subprocess) into two temporary
folders (the test run's own build and conftest's ``python_rebuild``, made
into a new folder of its own by a second build process): the same
modelDescription.xml byte for byte, the same entries in the same (sorted)
order with fixed time stamps and permissions, every non-binary entry byte
for byte the same, and the same results. The compiled
binaries, and so the whole archive, are the same as long as the C compiler
is deterministic (test_whole_archive_is_byte_identical says so if not).
"""

import json
import os
import subprocess
import sys
import textwrap
import zipfile

import pytest

from nrm.fmi import build as fmu_build
from nrm.fmi.build import MODEL_IDENTIFIER, archive_date_time, build_in_subprocess

BINARY_SUFFIXES = (".so", ".dll", ".dylib")


@pytest.fixture(scope="module")
def two_builds(fmu_path, python_rebuild):
    """The test run's own build (conftest's ``fmu_path``, made the same way)
    and a second one into a folder of its own (conftest's ``python_rebuild``)."""
    return [fmu_path, python_rebuild]


def _entries(path):
    with zipfile.ZipFile(path) as z:
        return {info.filename: (info, z.read(info)) for info in z.infolist()}


def test_model_description_is_byte_identical(two_builds):
    first, second = (_entries(p)["modelDescription.xml"][1] for p in two_builds)
    if first != second:
        import difflib
        diff = "".join(difflib.unified_diff(first.decode().splitlines(True),
                                            second.decode().splitlines(True), n=0))
        pytest.fail(f"modelDescription.xml differs between two builds:\n{diff}")


def test_same_entries_in_sorted_order(two_builds):
    first, second = (list(_entries(p)) for p in two_builds)
    assert first == second
    assert first == sorted(first)
    assert not [n for n in first if "__pycache__" in n or n.endswith((".pyc", ".pyo"))]
    assert not [n for n in first if n.endswith("/")]


def test_every_non_binary_entry_is_byte_identical(two_builds):
    """modelDescription.xml has its own test above."""
    first, second = (_entries(p) for p in two_builds)
    differ = [n for n in first if not n.endswith(BINARY_SUFFIXES)
              and n != "modelDescription.xml" and first[n][1] != second[n][1]]
    assert differ == []


def test_fixed_time_stamps_and_permissions(two_builds):
    stamp = archive_date_time()  # SOURCE_DATE_EPOCH if set, else 1980-01-01
    if not os.environ.get("SOURCE_DATE_EPOCH"):
        assert stamp == (1980, 1, 1, 0, 0, 0)
    for path in two_builds:
        for name, (info, _) in _entries(path).items():
            assert info.date_time == stamp, name
            assert info.create_system == 3, name
            assert info.compress_type == zipfile.ZIP_DEFLATED, name
            mode = 0o100755 if name.startswith("binaries/") else 0o100644
            assert info.external_attr >> 16 == mode, (name, oct(info.external_attr >> 16))
            assert info.extra == b"", name


def test_source_date_epoch_sets_the_time_stamps(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")  # 2023-11-14 22:13:20 UTC
    path = build_in_subprocess(tmp_path / f"{MODEL_IDENTIFIER}.fmu")
    assert {info.date_time for info, _ in _entries(path).values()} == {(2023, 11, 14, 22, 13, 20)}


@pytest.mark.parametrize("value, expected", [
    ("", (1980, 1, 1, 0, 0, 0)), ("0", (1980, 1, 1, 0, 0, 0)),
    ("1700000001", (2023, 11, 14, 22, 13, 21)), ("99999999999", (2107, 12, 31, 23, 59, 58))])
def test_archive_date_time(monkeypatch, value, expected):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", value)
    assert archive_date_time() == expected


def test_malformed_source_date_epoch_fails_the_build(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(RuntimeError, match="SOURCE_DATE_EPOCH"):
        build_in_subprocess(tmp_path / f"{MODEL_IDENTIFIER}.fmu")
    assert list(tmp_path.iterdir()) == []


def test_whole_archive_is_byte_identical(two_builds):
    first, second = (p.read_bytes() for p in two_builds)
    if first != second:
        a, b = (_entries(p) for p in two_builds)
        differ = [n for n in a if n in b and a[n][1] != b[n][1]]
        if differ and all(n.endswith(BINARY_SUFFIXES) for n in differ):
            pytest.skip(f"only compiled binaries differ (non-deterministic compiler?): {differ}")
        pytest.fail(f"the two FMUs differ; entries that differ: {differ}")


def test_every_fmu_carries_the_bridge_of_a_build_of_its_own(fmu_path, trainer_path,
                                                           controller_path, python_rebuild):
    """The test run builds the three FMUs in one process, as ``build_fmu.py``
    does, which compiles the native bridge once (for the first) and ships
    those bytes in the others: each carries byte for byte the bridge of
    ``python_rebuild``, a build of its own in another process."""
    def bridge(path):
        with zipfile.ZipFile(path) as z:
            return z.read(fmu_build.spec_of(path.stem).linux_binary)
    alone = bridge(python_rebuild)
    if bridge(fmu_path) != alone:       # both compiled: the compiler's doing
        pytest.skip("two compiles of the bridge differ (non-deterministic compiler?)")
    for path in (trainer_path, controller_path):
        assert bridge(path) == alone, path.name


# One 48 s step of mode 3 (m = 39 kg, person 2) through nrm.fmi.session.FmuSession,
# in a process of its own per FMU (two identical builds would share their
# private modules in one process).
RUN = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    from nrm.fmi.session import FmuSession
    s = FmuSession(sys.argv[1], instance_name="reproducible")
    outputs = [v.name for v in s.model_description.modelVariables if v.causality == "output"]
    out = s.final({"mode": 3}, 48.0, outputs, inputs={"m": 39.0})
    # The FMU's modules are private to its build: _nrm_fmu_<hash>.<name>.
    model, = [m.__file__ for n, m in list(sys.modules.items())
              if n.startswith("_nrm_fmu_") and n.endswith(".nrm_lumbar_model")]
    inside = Path(model).resolve().is_relative_to(Path(s.unzip_dir).resolve())
    print(json.dumps({"out": {k: repr(v) for k, v in out.items()}, "inside": inside}))
""")


def _run(path):
    env = dict(os.environ)
    root = str(fmu_build.SOURCE_DIR.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    run = subprocess.run([sys.executable, "-c", RUN, str(path)], capture_output=True,
                         text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_both_builds_give_identical_results(two_builds):
    first, second = (_run(p) for p in two_builds)
    assert first["inside"] and second["inside"], "each run must use its own FMU's model code"
    assert first["out"] == second["out"]  # repr of every output: bit for bit
    assert first["out"]["reps"] == "10"
    assert float(first["out"]["t_exhausted"]) == pytest.approx(42.98, abs=5e-3)
