"""The FMU in a non-Python host: a small C program, libpython preloaded.

What a partner's Modelica, Simulink or SSP tool does: load the FMU's
binary, instantiate, run; see fmi2Error and a formatted message for bad
input. Needs a C compiler and a shared libpython (both part of this
project's build requirements on Linux).
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import fmpy
import pytest

HERE = Path(__file__).parent
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux host")


@pytest.fixture(scope="module")
def c_host(fmu_path, tmp_path_factory):
    """(host executable, extracted FMU folder)."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        pytest.skip("needs a C compiler")
    folder = tmp_path_factory.mktemp("c_host")
    host = folder / "host"
    subprocess.run([cc, "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(HERE / "c_host" / "host.c"), "-o", str(host), "-ldl"], check=True)
    zipfile.ZipFile(fmu_path).extractall(folder / "fmu")
    return host, folder / "fmu"


def _run(c_host, preload):
    host, unzipped = c_host
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("PYTHON") and k != "LD_PRELOAD"}
    if preload:
        env["LD_PRELOAD"] = str(preload)
    run = subprocess.run([str(host), str(unzipped)], capture_output=True, text=True,
                         env=env, timeout=120)
    return run.returncode, run.stdout + run.stderr


def test_fmu_runs_in_a_c_host(c_host):
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    libpython = Path(sysconfig.get_config_var("LIBDIR") or "") / (name or "")
    if not (name and libpython.is_file()):
        pytest.skip("needs a shared libpython")
    code, out = _run(c_host, libpython)
    assert code == 0, out
    assert "RUN status=0 reps=10 t_exhausted=42.98" in out
    assert "BAD status=3" in out
    assert ("status=3 category=logStatusError instance=c_host: invalid value: "
            "fit_min = 1.5 is out of range; allowed: (0, 1)") in out


def test_c_host_without_libpython_gets_a_clear_message(c_host):
    code, out = _run(c_host, None)
    assert "status=4" in out and "LD_PRELOAD=libpython3.x.so" in out
    assert "instantiate failed" in out
