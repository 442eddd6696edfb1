"""Checks from a device engineer's trial of the native (C) FMUs, used as a
partner would: only the .fmu files, no nrm Python code.

Each test states what the partner expected (each failed on the build the
trial had).

* The Linux binaries must load on the hosts the FMU documentation names
  (glibc 2.14 or newer): ``objdump -T`` shows the symbol versions each
  binary needs from glibc. The native LumbarExtensor and
  ActivationController bind ``exp`` to GLIBC_2.29 (glibc 2019), so an
  older long-term-support host (glibc 2.17 to 2.28) cannot load them,
  although the Python FMU's bridge keeps to 2.14.
* The documentation inside a native FMU must describe that FMU: its
  ``documentation/index.html`` and ``README.md`` are the Python twin's,
  which tell the reader that the FMU runs its model in Python, needs a
  libpython and ships for linux64 only.
* ``NRM_FMU`` pointing to the wrong one of the three FMUs must give one
  line naming ``NRM_FMU`` and what it should be, not an internal error.
"""

import re
import shutil
import subprocess
import sys
import zipfile

import pytest

from nrm.fmi.build import GLIBC_FLOOR

#: The oldest glibc the FMUs' documentation promises to load on.
DOCUMENTED_GLIBC = GLIBC_FLOOR

NAMES = ("LumbarExtensor", "TrainerDevice", "ActivationController")


@pytest.fixture(scope="module")
def native_paths(native_fmu_path, native_trainer_path, native_controller_path):
    return dict(zip(NAMES, (native_fmu_path, native_trainer_path, native_controller_path)))


def glibc_versions(so_path):
    """{symbol: (major, minor)} of every glibc-versioned dynamic symbol."""
    dump = subprocess.run(["objdump", "-T", str(so_path)], capture_output=True, text=True,
                          check=True).stdout
    found = {}
    for line in dump.splitlines():
        m = re.search(r"\(?GLIBC_(\d+)\.(\d+)(?:\.\d+)?\)?\s+(\S+)\s*$", line)
        if m:
            found[m.group(3)] = (int(m.group(1)), int(m.group(2)))
    return found


@pytest.mark.skipif(shutil.which("objdump") is None, reason="objdump (binutils) missing")
@pytest.mark.parametrize("name", NAMES)
def test_native_linux_binary_loads_on_the_documented_glibc(native_paths, name, tmp_path):
    with zipfile.ZipFile(native_paths[name]) as z:
        z.extract(f"binaries/linux64/{name}.so", tmp_path)
    versions = glibc_versions(tmp_path / f"binaries/linux64/{name}.so")
    assert versions, "objdump found no glibc-versioned symbol"
    too_new = {sym: "%d.%d" % v for sym, v in versions.items() if v > DOCUMENTED_GLIBC}
    assert not too_new, (f"{name}.so needs a newer glibc than the documented "
                         f"{DOCUMENTED_GLIBC[0]}.{DOCUMENTED_GLIBC[1]}: {too_new}")


@pytest.mark.parametrize("name", NAMES)
def test_native_fmu_documentation_describes_the_native_fmu(native_paths, name):
    with zipfile.ZipFile(native_paths[name]) as z:
        for doc in ("documentation/index.html", "documentation/README.md"):
            text = z.read(doc).decode("utf-8")
            for claim in ("runs its model in python", "this python fmu ships for linux64 only",
                          "libpython shared library must be available"):
                assert claim not in text.lower(), f"{name}.fmu {doc} says: '{claim}'"
            assert "win64" in text, f"{name}.fmu {doc} does not mention its win64 binary"
            assert "needs no Python" in text, f"{name}.fmu {doc}"
            assert "glibc %d.%d or newer" % GLIBC_FLOOR in text, f"{name}.fmu {doc}"
            assert "Simulink, Dymola, OpenModelica, dSPACE, real-time" in text
            assert "for reading and changing" in text
            assert "python-fmu:" not in text, f"{name}.fmu {doc}: a Python-only block is left"
        for doc in ("documentation/index.html", "documentation/native.txt"):
            assert "glibc %d.%d" % GLIBC_FLOOR in z.read(doc).decode("utf-8")


@pytest.mark.parametrize("name", NAMES)
def test_native_fmu_documentation_keeps_the_model_and_variables(native_paths, name):
    """Only the platform text differs from the Python twin's README: the
    equations and the variable table stay."""
    with zipfile.ZipFile(native_paths[name]) as z:
        page = z.read("documentation/index.html").decode("utf-8")
    assert "<math" in page and "<h2>Variables</h2>" in page
    assert page.count("<tr>") > 5


def test_python_fmu_readme_states_the_glibc_floor():
    """The Python FMU's README names the bridge's floor: the same value."""
    from nrm.fmi.build import SOURCE_DIR
    text = (SOURCE_DIR / "lumbar_extensor/documentation/README.md").read_text("utf-8")
    assert "glibc %d.%d or newer" % GLIBC_FLOOR in text


def test_nrm_fmu_pointing_to_another_fmu_is_named(native_paths, tmp_path):
    env_code = ("import os, sys; os.environ['NRM_FMU'] = sys.argv[1]; "
                "from nrm.frontends.cli import main; "
                "sys.argv = ['nrm', 'predict', '--m-max', '119.82', '--t-fat', '6.99', "
                "'--fit-min', '0.58', '--shoulder-height', '0.68', '--body-mass', '60', "
                "'--reps', '10']; sys.exit(main())")
    run = subprocess.run([sys.executable, "-c", env_code, str(native_paths["TrainerDevice"])],
                         capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert "internal error" not in lines[0] and "NRM_FMU" in lines[0], lines[0]


@pytest.mark.parametrize("kind", ["native", "python"])
def test_predict_json_names_the_fmu_kind_it_ran(native_paths, fmu_path, kind, tmp_path):
    """``nrm predict --json`` says which kind of LumbarExtensor FMU it used
    (here NRM_FMU names it), and None when it ran no FMU (the formula)."""
    import json
    fmu = native_paths["LumbarExtensor"] if kind == "native" else fmu_path
    code = ("import os, sys; os.environ['NRM_FMU'] = sys.argv[1]; "
            "from nrm.frontends.cli import main; "
            "sys.argv = ['nrm', 'predict', '--m-max', '119.82', '--t-fat', '6.99', "
            "'--fit-min', '0.58', '--shoulder-height', '0.68', '--body-mass', '60', "
            "'--reps', '10', '--json', '--method', sys.argv[2]]; sys.exit(main())")
    import os
    env = {k: v for k, v in os.environ.items() if k != "NRM_FMU_KIND"}
    for method, expected in (("simulate", kind), ("closed-form", None)):
        run = subprocess.run([sys.executable, "-c", code, str(fmu), method], env=env,
                             capture_output=True, text=True, cwd=tmp_path, timeout=600)
        assert run.returncode == 0, run.stderr
        assert json.loads(run.stdout)["fmu_kind"] == expected, method
