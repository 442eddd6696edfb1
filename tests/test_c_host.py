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


def _libpython():
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    path = Path(sysconfig.get_config_var("LIBDIR") or "") / (name or "")
    return path if name and path.is_file() else None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux host test")
def test_fmu_runs_in_a_c_host(fmu_path, tmp_path):
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    libpython = _libpython()
    if cc is None or libpython is None:
        pytest.skip("needs a C compiler and a shared libpython")
    host = tmp_path / "host"
    subprocess.run([cc, "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(HERE / "c_host" / "host.c"), "-o", str(host), "-ldl"], check=True)
    unzipped = tmp_path / "fmu"
    zipfile.ZipFile(fmu_path).extractall(unzipped)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["LD_PRELOAD"] = str(libpython)
    run = subprocess.run([str(host), str(unzipped)], capture_output=True, text=True,
                         env=env, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    out = run.stdout
    assert "RUN status=0 reps=10 t_exhausted=42.98" in out
    assert "BAD status=3" in out
    assert ("status=3 category=logStatusError instance=c_host: invalid value: "
            "fit_min = 1.5 is out of range; allowed: (0, 1)") in out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux host test")
def test_c_host_without_libpython_gets_a_clear_message(fmu_path, tmp_path):
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        pytest.skip("needs a C compiler")
    host = tmp_path / "host"
    subprocess.run([cc, "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(HERE / "c_host" / "host.c"), "-o", str(host), "-ldl"], check=True)
    unzipped = tmp_path / "fmu"
    zipfile.ZipFile(fmu_path).extractall(unzipped)
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    run = subprocess.run([str(host), str(unzipped)], capture_output=True, text=True,
                         env=env, timeout=120)
    assert "status=4" in run.stdout and "LD_PRELOAD=libpython3.x.so" in run.stdout
    assert "instantiate failed" in run.stdout
