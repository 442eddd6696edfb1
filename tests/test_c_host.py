"""The FMU in a non-Python host: a small C program (``c_host/host.c``).

What a partner's Modelica, Simulink or SSP tool does: load the FMU's
binary, instantiate, run, see fmi2Error and a formatted message for bad
input, unload. The host runs in a Python-free environment (no PYTHON*
variables, no LD_PRELOAD): the FMU's native bridge finds libpython itself
(see ``fmu_src/native/README.md``). Needs a C compiler.
"""

import json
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


FREEING = "FREEING set=3 cancel=3 calls=2 after=3"


def test_a_logger_that_frees_the_instance(c_host):
    """A logger that calls fmi2FreeInstance on the instance that logs (held
    messages, and one of the bridge's own that also invalidates): the call
    returns fmi2Error, the pointer is dead afterwards, no crash (under
    valgrind below: no use after free)."""
    code, out = _run(c_host, "-", "freeing")
    assert code == 0, out
    assert FREEING in out, out


VALGRIND_SCENARIOS = ("run", "reject", "concurrent", "reenter", "hardening", "freeing",
                      "calls")


@pytest.fixture(scope="module")
def valgrind_run(c_host, build_once):
    """(exit code, {scenario: its part of the output}): every scenario of
    VALGRIND_SCENARIOS in one host process under valgrind (the host loads,
    runs and unloads the FMU once per scenario, so the embedded Python
    starts under valgrind once, not seven times), made once per test run.
    valgrind's reports go to the same pipe as the host's line-buffered
    output, so each lands in the part of the scenario that caused it."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("needs valgrind")

    def make(path):
        host, unzipped = c_host
        run = subprocess.run([valgrind, "--error-exitcode=99", "--num-callers=30", str(host),
                              str(unzipped), "-", ",".join(VALGRIND_SCENARIOS)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env=_python_free_env(PYTHONMALLOC="malloc"), timeout=1200)
        path.write_text(json.dumps({"code": run.returncode, "out": run.stdout}))

    run = json.loads(build_once("c_host/valgrind.json", make).read_text())
    parts = re.split(r"^SCENARIO (\w+)\n", run["out"], flags=re.M)
    return run["code"], dict(zip(parts[1::2], parts[2::2])), parts[0]


@pytest.mark.parametrize("scenario", VALGRIND_SCENARIOS)
def test_c_host_under_valgrind_has_no_invalid_access(valgrind_run, scenario):
    """One short run (instantiate, one 48 s step, reset, a rejected value,
    free, unload; the bridge's own rejections; two instances from two
    threads; a logger that calls back; garbage pointers, short buffers and
    bad states) under valgrind with Python's allocator replaced by malloc.
    The scenarios run one after the other in one valgrind process (see
    ``valgrind_run``); each test checks its own scenario's part.

    CPython 3.11 itself reports uses of uninitialised values (int.from_bytes
    leaves a digit unset, gh-issues on maybe_small_long), so the exit code
    (99 on any error) is not the criterion: no invalid read, write or free
    anywhere, and no error raised in the FMU's binary itself.
    """
    code, parts, head = valgrind_run
    assert code in (0, 99), (head + "".join(parts.values()))[-3000:]
    assert scenario in parts, f"scenario {scenario} did not run: {sorted(parts)}"
    out = (head if scenario == VALGRIND_SCENARIOS[0] else "") + parts[scenario]
    assert "UNLOADED mappings=0" in out, out[-3000:]
    expected = {"run": [RUN, BAD_MESSAGE], "reject": ["valid=0 step=3"],
                "concurrent": ["logger=ok"], "reenter": ["REENTER set=3 exit=3 step=3"],
                "freeing": [FREEING],
                "calls": ["ERRORSTATE setup=3 again=3 enter=3 set=3 exit=3",
                          "TYPES setup=0 enter=0 setreal_mode=3"],
                "hardening": ["GARBAGE step=3 get=3 status=3", "HALF status=3",
                              "URI refused"]}[scenario]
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


def test_set_up_calls_after_an_error_and_wrong_types_in_a_c_host(c_host):
    """In a bare C host: fmi2SetupExperiment(startTime = 10, stopTime = 5) is
    fmi2Error, and so are the set-up calls and setters after it (FMI 2.0's
    error state) until fmi2Reset; fmi2SetReal on the Integer `mode` and
    fmi2GetInteger on the Real `m` are fmi2Error naming the variable, its
    type and the call to use."""
    code, out = _run(c_host, "-", "calls")
    assert code == 0, out
    assert "ERRORSTATE setup=3 again=3 enter=3 set=3 exit=3" in out, out
    assert "TYPES setup=0 enter=0 setreal_mode=3" in out, out
    assert "TYPES getinteger_m=3" in out, out
    for message in ("stopTime = 5.0 s is before startTime = 10.0 s",
                    "fmi2EnterInitializationMode: the FMU is in error state",
                    "mode (valueReference 0) is an Integer; use fmi2SetInteger",
                    "m (valueReference", "is a Real; use fmi2GetReal"):
        assert message in out, out
    assert "internal error" not in out, out
    assert "UNLOADED mappings=0" in out, out


def test_rejections_made_in_the_bridge_invalidate_the_instance(c_host):
    """fmi2SetReal(c, &vr, 1, NULL) and the other calls the bridge refuses by
    itself are fmi2Error, and like any rejected call make the instance invalid
    (the output `valid` false, fmi2DoStep failing) until fmi2Reset -- but for
    a state that is not this instance's, which leaves the run valid."""
    code, out = _run(c_host, "-", "reject")
    assert code == 0, out
    rows = dict(re.findall(r"REJECT (\S+) (.*)", out))
    assert sorted(rows) == sorted(REJECTIONS), out
    logged = _log_lines(out)
    assert all(line.startswith("LOG status=3 category=logStatusError instance=c_host: fmi2")
               for line in logged), logged
    for name in REJECTIONS:
        if name == "SetFMUstate-unknown":
            # the host's mistake with a state: an error, the run goes on
            assert rows[name] == "status=3 valid_before=1 valid=1 step=0", (name, out)
        else:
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


def test_a_logger_that_calls_back_keeps_the_error(c_host):
    """The logger reads a variable of the instance that is logging (a GUI
    host refreshing its display): the rejected fmi2SetReal(fit_min = 1.5),
    fmi2ExitInitializationMode and fmi2DoStep still return fmi2Error."""
    code, out = _run(c_host, "-", "reenter")
    assert code == 0, out
    assert "REENTER set=3 exit=3 step=3 valid=0" in out, out
    assert re.search(r"logger_calls=[3-9]", out), out


def test_hostile_calls_are_errors_and_the_run_goes_on(c_host):
    """A garbage instance pointer is an error (no crash); a too-small
    serialization buffer, 64 random bytes and half a state to deserialize
    are errors that leave the instance valid and running; a negative start
    time fails at fmi2SetupExperiment; a non-file or relative resource
    location is refused."""
    code, out = _run(c_host, "-", "hardening")
    assert code == 0, out
    for line in ("GARBAGE step=3 get=3 status=3", "SMALL status=3 valid=1 step=0",
                 "RANDOM status=3 state=null valid=1 step=0",
                 "HALF status=3 state=null valid=1 step=0",
                 "WHOLE status=0 set=0 step=0", "START status=3", "URI refused",
                 "RELATIVE refused", "UNLOADED mappings=0"):
        assert line in out, out
    for message in ("the state needs", "the instance is unchanged",
                    "not a serialized state of an nrm FMU", "cut or padded",
                    "startTime = -1.0 s is not allowed; allowed: [0, inf) s",
                    'fmuResourceLocation "http://example.org/resources" is not a local'):
        assert message in out, out


# --- two builds, and two FMUs of one build, in one process ------------------------

CHANGED_LINE = ('Var("h_S", P, "Real", _default("h_S"), "m",',
                'Var("h_S", P, "Real", 0.70, "m",')


@pytest.fixture(scope="module")
def other_build(build_once):
    """LumbarExtensor.fmu built from a copy of the sources with one line
    changed (the default sitting shoulder height): another GUID, other
    results. Built once per test run for all workers."""
    def make(root):
        root.mkdir(exist_ok=True)
        here = HERE.parent
        for part in ("fmu_src", "nrm"):
            shutil.copytree(here / part, root / part, dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("__pycache__"))
        model = root / "fmu_src" / "lumbar_extensor" / "nrm_lumbar_model.py"
        text = model.read_text()
        assert text.count(CHANGED_LINE[0]) == 1
        model.write_text(text.replace(*CHANGED_LINE))
        fmu = root / "LumbarExtensor.fmu"
        env = dict(os.environ, PYTHONPATH=str(root))
        subprocess.run([sys.executable, "-m", "nrm.fmi.build_cli", "--fmu", "LumbarExtensor",
                        "--output", str(fmu)], cwd=root, env=env, check=True,
                       capture_output=True)
        zipfile.ZipFile(fmu).extractall(root / "unzipped")

    root = build_once("c_host/other_build", make)
    return root / "LumbarExtensor.fmu", root / "unzipped"


def _fit_after_20_s(path):
    from nrm.fmi.session import FmuSession
    s = FmuSession(path, instance_name="two-builds")
    try:
        s.start({"m": 39.0})
        s.step(20.0)
        return s.get(["fit"])["fit"]
    finally:
        s.close()


def _guid(folder):
    return re.search(r'\sguid="([^"]+)"', (Path(folder) / "modelDescription.xml")
                     .read_text()).group(1)


def test_two_builds_run_side_by_side_in_a_c_host(c_host, other_build):
    """Two builds differing in one line in one C process (what libcosim and
    Ecos do with a package that mixes releases): both instantiate, each
    gives its own result (the same as alone); and TrainerDevice of the
    first build beside its LumbarExtensor."""
    _, first = c_host
    _, second = other_build
    assert _guid(first) != _guid(second)
    code, out = _run(c_host, "-", "pair", str(second), "LumbarExtensor")
    assert code == 0, out
    both = dict(re.findall(r"^(FIRST|OTHER) status=0 fit=(\S+)$", out, re.M))
    assert set(both) == {"FIRST", "OTHER"}, out
    assert both["FIRST"] != both["OTHER"]
    assert float(both["OTHER"]) == _fit_after_20_s(other_build[0])
    code, out = _run(c_host, "-", "pair", str(second), "LumbarExtensor")
    assert float(re.search(r"FIRST status=0 fit=(\S+)", out).group(1)) == float(both["FIRST"])


def test_two_builds_and_a_trainer_in_one_fmpy_process(fmu_path, trainer_path, other_build):
    from nrm.fmi.session import FmuSession
    alone = _fit_after_20_s(other_build[0])
    first_alone = _fit_after_20_s(fmu_path)
    sessions = [FmuSession(p, instance_name=f"side-{i}")
                for i, p in enumerate((fmu_path, other_build[0], trainer_path))]
    try:
        fits = []
        for s in sessions[:2]:
            s.start({"m": 39.0})
        for s in sessions[:2]:
            s.step(20.0)
            fits.append(s.get(["fit"])["fit"])
        sessions[2].start()
        sessions[2].step(0.1)
        assert sessions[2].get(["valid"])["valid"] is True
    finally:
        for s in sessions:
            s.close()
    assert fits[1] == alone and fits[0] == first_alone and fits[0] != fits[1]


def test_a_trainer_of_the_same_build_beside_the_lumbar_extensor(c_host, trainer_path,
                                                                tmp_path):
    zipfile.ZipFile(trainer_path).extractall(tmp_path / "trainer")
    code, out = _run(c_host, "-", "pair", str(tmp_path / "trainer"), "TrainerDevice")
    assert code == 0, out
    assert "OTHER status=0" in out and "FIRST status=0" in out, out


def test_two_builds_instantiated_from_two_threads_at_once(c_host, other_build, trainer_path,
                                                          tmp_path):
    """The other build's LumbarExtensor and this build's TrainerDevice (both
    with modules named nrm_fmi_common and nrm_limits) instantiated from two
    threads at the same moment: each runs its own code (the other build's
    fit as alone, the trainer valid). The swap of modules itself is raced
    deterministically in test_native_bridge (two loads at once); here the
    timing is the threads', so this checks that the lock does not deadlock
    a C host and the two loads stay apart."""
    zipfile.ZipFile(trainer_path).extractall(tmp_path / "trainer")
    code, out = _run(c_host, "-", "race", str(other_build[1]), "LumbarExtensor",
                     str(tmp_path / "trainer"), "TrainerDevice")
    assert code == 0, out
    rows = re.findall(r"^OTHER status=(\d+) fit=(\S+)$", out, re.M)
    assert len(rows) == 2 and all(s == "0" for s, _ in rows), out
    fits = sorted(float(f) for _, f in rows)
    assert fits[0] == 0.0                      # the trainer has no fit
    assert fits[1] == _fit_after_20_s(other_build[0])


def test_the_search_is_open_ended_in_named_folders(c_host, fmu_without_record, tmp_path):
    """NRM_FMU_LIBPYTHON_SEARCH=folders searches those for the newest
    libpython3.N.so.1.0 that loads, N >= 10 without an upper limit: a
    library named for Python 3.27 is found; a newer name that does not load
    (3.30) is passed over."""
    folder = tmp_path / "libs"
    folder.mkdir()
    shutil.copy2(_build_libpython(), folder / "libpython3.27.so.1.0")
    (folder / "libpython3.30.so.1.0").write_bytes(b"not a library")
    (folder / "libpython3.9.so.1.0").write_bytes(b"too old, never tried")
    code, out = _run(c_host, "-", "instantiate", fmu=fmu_without_record,
                     NRM_FMU_LIBPYTHON_SEARCH=f"{tmp_path / 'none'}:{folder}")
    assert "INSTANTIATE ok" in out, out
    assert f"LIBPYTHON {folder / 'libpython3.27.so.1.0'}" in out, out


def test_the_location_is_checked_before_libpython_is_chosen(c_host, tmp_path):
    """A resources folder that is not this FMU's, or a wrong GUID, is
    refused before the bridge loads a libpython (a process-wide choice):
    NRM_FMU_LIBPYTHON naming no library is not even looked at."""
    empty = tmp_path / "not_an_fmu"
    shutil.copytree(c_host[1], empty)
    (empty / "resources" / "slavemodule.txt").unlink()
    code, out = _run(c_host, "-", "instantiate", fmu=empty,
                     NRM_FMU_LIBPYTHON="/nonexistent/libpython3.99.so.1.0")
    assert "INSTANTIATE failed" in out, out
    assert "is not the resources folder of this FMU" in out, out
    assert "cannot load the Python library" not in out and "LIBPYTHON" not in out, out
    code, out = _run(c_host, "0000-wrong-guid", "instantiate",
                     NRM_FMU_LIBPYTHON="/nonexistent/libpython3.99.so.1.0")
    assert "INSTANTIATE failed" in out, out
    assert "fmuGUID 0000-wrong-guid does not match this FMU's GUID" in out, out
    assert "cannot load the Python library" not in out, out
