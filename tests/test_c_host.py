"""The FMU in a non-Python host: a small C program (``c_host/host.c``).

What a partner's Modelica, Simulink or SSP tool does: load the FMU's
binary, instantiate, run, see fmi2Error and a formatted message for bad
input, unload. The host runs in a Python-free environment (no PYTHON*
variables, no LD_PRELOAD): the FMU's native bridge finds libpython itself
(see ``fmu_src/native/README.md``). Needs a C compiler.
"""

import os
import re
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

RUN = "RUN status=0 reps=10 t_exhausted=42.98"
BAD_MESSAGE = ("status=3 category=logStatusError instance=c_host: invalid value: "
               "fit_min = 1.5 is out of range; allowed: (0, 1)")
INSTALL_HINT = ("Set NRM_FMU_LIBPYTHON=/path/to/libpython3.x.so.1.0, or install the "
                "python3 shared library package")


@pytest.fixture(scope="module")
def c_host(fmu_path, tmp_path_factory):
    """(host executable, extracted FMU folder)."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        pytest.skip("needs a C compiler")
    folder = tmp_path_factory.mktemp("c_host")
    host = folder / "host"
    subprocess.run([cc, "-O1", "-Wall", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(HERE / "c_host" / "host.c"), "-o", str(host), "-ldl", "-pthread"],
                   check=True)
    zipfile.ZipFile(fmu_path).extractall(folder / "fmu")
    return host, folder / "fmu"


@pytest.fixture(scope="module")
def fmu_without_record(c_host, tmp_path_factory):
    """The extracted FMU without resources/libpython.txt (a build whose
    interpreter had no shared libpython)."""
    folder = tmp_path_factory.mktemp("c_host_norecord") / "fmu"
    shutil.copytree(c_host[1], folder)
    (folder / "resources" / "libpython.txt").unlink(missing_ok=True)
    return folder


def _python_free_env(**extra):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHON", "NRM_FMU_LIBPYTHON")) and k != "LD_PRELOAD"}
    env.update(extra)
    return env


def _run(c_host, *args, fmu=None, wrapper=(), timeout=120, **env):
    host, unzipped = c_host
    run = subprocess.run([*wrapper, str(host), str(fmu or unzipped), *args],
                         capture_output=True, text=True, env=_python_free_env(**env),
                         timeout=timeout)
    return run.returncode, run.stdout + run.stderr


def _log_lines(out):
    return [line for line in out.splitlines() if line.startswith("LOG")]


def _build_libpython():
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    libpython = Path(sysconfig.get_config_var("LIBDIR") or "") / (name or "")
    if not (name and ".so" in name and libpython.is_file()):
        pytest.skip("needs a shared libpython")
    return libpython


def test_fmu_runs_in_a_c_host_without_preload(c_host):
    code, out = _run(c_host)
    assert code == 0, out
    assert RUN in out
    assert "BAD status=3" in out
    assert BAD_MESSAGE in out
    # The host unloaded the FMU's binary and it is really gone.
    assert "UNLOADED mappings=0" in out
    # The way this FMU's documentation used to ask for still works.
    code, out = _run(c_host, LD_PRELOAD=str(_build_libpython()))
    assert code == 0, out
    assert RUN in out and BAD_MESSAGE in out and "UNLOADED mappings=0" in out


def test_the_builds_libpython_is_found_without_a_search(c_host):
    """The build records its interpreter's libpython in resources/libpython.txt,
    which suffices with the search of the usual places off."""
    libpython = _build_libpython()
    record = c_host[1] / "resources" / "libpython.txt"
    assert record.is_file()
    assert record.read_text().strip() == str(libpython)
    code, out = _run(c_host, NRM_FMU_LIBPYTHON_SEARCH="0")
    assert code == 0, out
    assert RUN in out and BAD_MESSAGE in out


def test_nrm_fmu_libpython_names_the_library(c_host, fmu_without_record):
    code, out = _run(c_host, fmu=fmu_without_record, NRM_FMU_LIBPYTHON_SEARCH="0",
                     NRM_FMU_LIBPYTHON=str(_build_libpython()))
    assert code == 0, out
    assert RUN in out and BAD_MESSAGE in out


def test_unloadable_nrm_fmu_libpython_is_a_clear_error(c_host):
    code, out = _run(c_host, NRM_FMU_LIBPYTHON="/nonexistent")
    assert code == 1 and "instantiate failed" in out
    message = [line for line in out.splitlines() if line.startswith("LOG")]
    assert len(message) == 1, out
    assert message[0].startswith("LOG status=3 category=logStatusError instance=c_host: ")
    assert "NRM_FMU_LIBPYTHON=/nonexistent" in message[0]
    assert "cannot open shared object file" in message[0]  # the loader's reason


def test_no_libpython_anywhere_says_what_to_install_or_set(c_host, fmu_without_record):
    """No Python in the process, no NRM_FMU_LIBPYTHON, no libpython.txt and
    the search of the usual places switched off (NRM_FMU_LIBPYTHON_SEARCH=0,
    documented for deployments that must not pick up a system Python): what
    a machine without any shared libpython sees."""
    code, out = _run(c_host, fmu=fmu_without_record, NRM_FMU_LIBPYTHON_SEARCH="0")
    assert code == 1 and "instantiate failed" in out
    message = [line for line in out.splitlines() if line.startswith("LOG")]
    assert len(message) == 1, out
    assert message[0].startswith("LOG status=3 category=logStatusError instance=c_host: ")
    assert "no Python shared library" in message[0]
    assert INSTALL_HINT in message[0]


def _system_libpython():
    arch = subprocess.run([shutil.which("cc") or "gcc", "-print-multiarch"],
                          capture_output=True, text=True).stdout.strip()
    for folder in ("/usr/local/lib", "/usr/lib64", f"/usr/lib/{arch}", "/usr/lib"):
        for minor in range(13, 9, -1):
            if Path(folder, f"libpython3.{minor}.so.1.0").is_file():
                return Path(folder, f"libpython3.{minor}.so.1.0")
    return None


def test_search_of_the_usual_places_finds_a_system_libpython(c_host, fmu_without_record):
    found = _system_libpython()
    if found is None:
        pytest.skip("no system libpython3.x.so.1.0 in the usual places")
    code, out = _run(c_host, fmu=fmu_without_record, LD_LIBRARY_PATH="")
    assert code == 0, out
    assert RUN in out and BAD_MESSAGE in out


@pytest.mark.parametrize("scenario", ["run", "reject", "concurrent"])
def test_c_host_under_valgrind_has_no_invalid_access(c_host, scenario):
    """One short run (instantiate, one 48 s step, reset, a rejected value,
    free, unload; the bridge's own rejections; two instances from two
    threads) under valgrind with Python's allocator replaced by malloc.

    CPython 3.11 itself reports uses of uninitialised values (int.from_bytes
    leaves a digit unset, gh-issues on maybe_small_long), so the exit code
    (99 on any error) is not the criterion: no invalid read, write or free
    anywhere, and no error raised in the FMU's binary itself.
    """
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("needs valgrind")
    code, out = _run(c_host, "-", scenario,
                     wrapper=(valgrind, "--error-exitcode=99", "--num-callers=30"),
                     PYTHONMALLOC="malloc", timeout=600)
    assert code in (0, 99), out[-3000:]
    assert "UNLOADED mappings=0" in out, out[-3000:]
    expected = {"run": [RUN, BAD_MESSAGE], "reject": ["valid=0 step=3"],
                "concurrent": ["logger=ok"]}[scenario]
    assert all(e in out for e in expected), out[-3000:]
    for kind in ("Invalid read", "Invalid write", "Invalid free", "Mismatched free",
                 "overlap in memcpy", "Jump to the invalid address"):
        assert kind not in out, out[-6000:]
    # Every error's innermost frame: none may be in the FMU's binary.
    innermost = re.findall(r"==\d+==    at 0x[0-9A-F]+: (.*)", out)
    assert not [f for f in innermost if "LumbarExtensor.so" in f], innermost


# --- what the reviewer found ----------------------------------------------------------

def test_a_pythonfmu_on_the_hosts_path_does_not_shadow_the_fmus(c_host, tmp_path):
    """The pythonfmu in the FMU's resources is the one the slave imports, not
    one that comes first on the host's sys.path (here: PYTHONPATH)."""
    fake = tmp_path / "site" / "pythonfmu"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('raise ImportError("a fake pythonfmu on the host path")\n')
    code, out = _run(c_host, PYTHONPATH=str(fake.parent))
    assert code == 0, out
    assert RUN in out and BAD_MESSAGE in out and "UNLOADED mappings=0" in out
    assert "fake pythonfmu" not in out


def test_a_bad_pythonhome_is_a_message_not_a_dead_host(c_host):
    """Python itself would exit the process in Py_InitializeEx ("No module
    named 'encodings'"); the bridge refuses to instantiate instead, with one
    message, and the host goes on (here: unloads the FMU and exits 0)."""
    code, out = _run(c_host, "-", "instantiate", PYTHONHOME="/nonexistent")
    assert code == 0, out
    assert "INSTANTIATE failed" in out and "UNLOADED mappings=0" in out, out
    assert "Fatal Python error" not in out and "encodings" not in out, out
    message = _log_lines(out)
    assert len(message) == 1, out
    assert message[0].startswith("LOG status=3 category=logStatusError instance=c_host: "
                                 "fmi2Instantiate: PYTHONHOME=/nonexistent "), message
    assert "/nonexistent/lib/python3.%d/os.py" % sys.version_info[1] in message[0]


def test_a_good_pythonhome_is_used(c_host):
    """PYTHONHOME naming the library's installation, also in the form
    prefix:exec_prefix, passes the check."""
    for home in (sys.base_prefix, f"{sys.base_prefix}:{sys.base_exec_prefix}"):
        code, out = _run(c_host, PYTHONHOME=home)
        assert code == 0, (home, out)
        assert RUN in out and BAD_MESSAGE in out, (home, out)


REJECTIONS = ("SetReal-NULL-values", "GetReal-NULL-values", "SetString-NULL-string",
              "SetFMUstate-unknown", "CancelStep", "GetDirectionalDerivative")


def test_rejections_made_in_the_bridge_invalidate_the_instance(c_host):
    """fmi2SetReal(c, &vr, 1, NULL) and the other calls the bridge refuses by
    itself are fmi2Error, and like any rejected call make the instance invalid
    (the output `valid` false, fmi2DoStep failing) until fmi2Reset."""
    code, out = _run(c_host, "-", "reject")
    assert code == 0, out
    rows = dict(re.findall(r"REJECT (\S+) (.*)", out))
    assert sorted(rows) == sorted(REJECTIONS), out
    logged = _log_lines(out)
    assert all(line.startswith("LOG status=3 category=logStatusError instance=c_host: fmi2")
               for line in logged), logged
    for name in REJECTIONS:
        assert rows[name] == "status=3 valid_before=1 valid=0 step=3", (name, out)


def test_the_logger_is_called_without_the_gil(c_host):
    """Instance A's logger waits until another thread's call on instance B has
    returned. With the GIL held around the logger, B's call could not start
    (the logger gave up after 10 s); the bridge calls the logger after
    releasing the GIL."""
    code, out = _run(c_host, "-", "concurrent", timeout=60)
    assert code == 0, out
    assert "CONCURRENT a_status=3 b_status=0 logger=ok" in out, out
    logged = _log_lines(out)
    assert len(logged) == 1 and "instance=A: invalid value: fit_min = 1.5" in logged[0], out
