"""The FMUs in the project's own C host (``c_host/fmu_script.c``), on Linux
and on Windows (win64 build under wine), and how robust the native FMUs are
in it: imports and exports of the binaries, valgrind, memory over many
load/instantiate cycles, threads, and one table of bad FMI calls run
against both implementations (native C and the Python twin).

Needs a C compiler; the win64 part needs x86_64-w64-mingw32-gcc (Debian
gcc-mingw-w64-x86-64) and wine (Debian wine64), valgrind its own; each
part skips, saying what is missing.
"""

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import fmu_script_host as fh

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux host")

MODELS = ("LumbarExtensor", "TrainerDevice", "ActivationController")


# --- fixtures -----------------------------------------------------------------------

def _host_once(build_once, key, build):
    """The host ``build(folder)`` makes (None without its compiler),
    compiled once per test run for all workers."""
    def make(folder):
        folder.mkdir(exist_ok=True)
        exe = build(folder)
        (folder / "exe.txt").write_text(exe.name if exe else "")

    folder = build_once(key, make)
    name = (folder / "exe.txt").read_text()
    return folder / name if name else None


@pytest.fixture(scope="module")
def linux_host(build_once):
    exe = _host_once(build_once, "fmu_script/linux64", fh.build_linux_host)
    if exe is None:
        pytest.skip("needs a C compiler (cc)")
    return exe


@pytest.fixture(scope="module")
def windows_host(build_once):
    exe = _host_once(build_once, "fmu_script/win64", fh.build_windows_host)
    if exe is None:
        pytest.skip(f"needs {fh.MINGW} (Debian package gcc-mingw-w64-x86-64)")
    return exe


@pytest.fixture(scope="module")
def wine(build_once, windows_host):
    """One wine prefix for the test run, initialised once (its first start
    takes most of a wine run's time) and shared by all workers: wine runs
    any number of processes in one prefix, and its server ends by itself
    after the last one. Its server is kept up while this module's tests
    run (each case still runs its own wine process)."""
    if not Path(fh.WINE).exists():
        pytest.skip(f"needs wine ({fh.WINE}, Debian package wine64)")

    def make(folder):
        folder.mkdir(exist_ok=True)
        first = fh.Wine(folder / "prefix").run(windows_host)
        (folder / "first.json").write_text(json.dumps([first.returncode, first.stderr]))

    folder = build_once("wine", make)
    code, stderr = json.loads((folder / "first.json").read_text())
    if code != 2 or "usage: fmu_script" not in stderr:
        pytest.skip(f"wine does not run the win64 host: {stderr[-500:]}")
    with fh.Wine(folder / "prefix").server_kept_up() as kept:
        yield kept


@pytest.fixture(scope="module")
def native_fmus(native_fmu_path, native_trainer_path, native_controller_path,
                tmp_path_factory):
    """{model identifier: extracted native FMU folder} (the session's builds)."""
    folder = tmp_path_factory.mktemp("native")
    return {model: fh.extract(path, folder / model) for model, path in
            zip(MODELS, (native_fmu_path, native_trainer_path, native_controller_path))}


def _native(native_fmus, model):
    if model not in native_fmus:
        pytest.skip(f"no native {model} FMU in this tree")
    return native_fmus[model]


@pytest.fixture(scope="module")
def python_fmus(fmu_path, trainer_path, controller_path, tmp_path_factory):
    folder = tmp_path_factory.mktemp("python_fmus")
    return {model: fh.extract(path, folder / model)
            for model, path in zip(MODELS, (fmu_path, trainer_path, controller_path))}


def _fmus(request, kind, model):
    if kind == "native":
        return _native(request.getfixturevalue("native_fmus"), model)
    return request.getfixturevalue("python_fmus")[model]


# --- scenarios ----------------------------------------------------------------------

def _lines(*parts):
    return "\n".join(parts) + "\n"


LUMBAR_START = "instantiate {name}\nsetup 0\nenter\n"

SCENARIOS = {
    # isometric MVC: the measured moment, fitness and fatigue over a held and
    # a partial contraction
    ("LumbarExtensor", "mvc"): _lines(
        LUMBAR_START.format(name="mvc") +
        "set mode 2 M_max 150 fit_min 0.45 T_fat 12 T_s 0.2 a 1",
        "exit", "getall",
        "run 60 0.25 M_meas M_m F_m fit f_fat a_peak valid",
        "set a 0.3", "run 20 0.25 M_meas M_m fit f_fat", "terminate", "free"),
    # inverse: the required activation of the reference motion with a load
    # until exhaustion, with the force-length and force-velocity curves
    ("LumbarExtensor", "inverse"): _lines(
        LUMBAR_START.format(name="inverse") +
        "set mode 3 m 39 fl_curve true fv_curve true T_fat 9.5 fit_min 0.5",
        "exit", "getall",
        "run 80 0.5 a_req a_peak fit phi omega alpha M_m M_load reps exhausted t_exhausted valid",
        "free",
        LUMBAR_START.format(name="inverse2") + "set mode 3 m 20 h_S 0.9 m_P 95", "exit",
        "run 40 1 a_req fit reps exhausted t_exhausted", "free"),
    # forward (dynamic): an activation varying per step drives the trunk
    ("LumbarExtensor", "forward"): _lines(
        LUMBAR_START.format(name="forward") +
        "set mode 1 m 25 fl_curve true fv_curve true phi0 -0.3 omega0 0.2",
        "exit",
        *[f"set a {0.55 + 0.45 * math.sin(k / 4.0):.17g}\n"
          "run 1 0.05 phi omega alpha M_m M_stop M_load fit reps exhausted valid"
          for k in range(120)],
        "getall", "free"),
    # FMU state: get, serialize, run on, restore, rerun (the same numbers),
    # reset and restore a state of the earlier run
    ("LumbarExtensor", "state"): _lines(
        LUMBAR_START.format(name="state") + "set mode 3 m 35", "exit",
        "run 5 1 fit a_req reps", "getstate 0", "serialize 0",
        "run 5 1 fit a_req reps phi", "deserialize 0", "setstate 0", "get fit a_req reps",
        "run 5 1 fit a_req reps phi", "getstate 1", "setstate 0", "setstate 1",
        "get fit reps", "reset", "setstate 0", "run 3 1 fit a_req reps", "freestate 1",
        "free"),
    # a start time other than 0: the clock and the time outputs follow it
    ("LumbarExtensor", "start time"): _lines(
        "instantiate start", "setup 12.5", "enter", "set mode 3 m 45", "exit",
        "run 12 2.5 fit reps exhausted t_exhausted a_req", "free",
        "instantiate start2", "setup 3.25 40", "enter", "set mode 2 a 1", "exit",
        "run 10 0.5 M_meas fit", "free"),
    # a rejected call: valid false and the outputs NaN, the next step refused,
    # then the two ways back: a state saved while valid, and fmi2Reset
    ("LumbarExtensor", "recovery"): _lines(
        LUMBAR_START.format(name="recovery") + "set mode 1 m 20 a 0.9", "exit",
        "run 10 0.1 phi omega fit valid", "getstate 0", "set a 2",
        "get valid phi omega fit M_m reps exhausted t_exhausted", "step 0.1",
        "setstate 0", "get valid phi fit", "run 5 0.1 phi fit valid", "set m -3",
        "get valid phi", "reset", "get valid fit", "setup 0", "enter", "exit",
        "run 5 0.1 phi fit valid", "free"),
    ("TrainerDevice", "run"): _lines(
        "instantiate trainer", "setup 0", "enter", "set m_stack 30 stack_inertia true",
        "exit", "getall",
        *[f"set phi {0.6 * math.sin(k / 10.0):.17g} omega {0.6 * math.cos(k / 10.0) / 0.5:.17g}"
          f" alpha {-0.6 * math.sin(k / 10.0) / 0.25:.17g}\n"
          "run 1 0.05 M_load F_cable x_stack v_stack r_arm Theta_reflected valid"
          for k in range(100)],
        "getstate 0", "serialize 0", "deserialize 0", "setstate 0", "getall", "free"),
    ("ActivationController", "run"): _lines(
        "instantiate controller", "setup 0", "enter", "set M_max 140 T_fat 8", "exit",
        "getall",
        *[f"set phi {0.34 * math.sin(k / 12.5):.17g} omega {0.34 * math.cos(k / 12.5) / 0.625:.17g}"
          f" M_resist {60 + 5 * math.sin(k / 3.0):.17g}\n"
          "run 1 0.05 a a_ff a_ff_peak phi_ref omega_ref alpha_ref fit_est reps set_over "
          "stop_cause t_over valid"
          for k in range(200)],
        "getstate 0", "serialize 0", "deserialize 0", "setstate 0", "getall", "free"),
}


# --- the table of bad FMI calls -------------------------------------------------------

# Preludes: a fresh instance of the case, then these lines.
FRESH = ()
INIT = ("setup 0", "enter")
RUNNING = ("setup 0", "enter", "exit", "step 1")
SAVED = RUNNING + ("getstate 0", "serialize 0")

LOGGED, SILENT = True, False   # whether the FMU can log (no instance: it cannot)

#: (case, prelude, the bad call, its fmi2Status, whether a message is logged).
#: The status is the Python twin's; both implementations must give it. The
#: calls name the variables by role ({input}, {param_bad}, ...: NAMES); a
#: case whose role a model does not have is left out for that model.
BAD_CALLS = [
    # NULL arguments
    ("SetReal NULL values", INIT, "set {input} NULL", 3, LOGGED),
    ("SetReal NULL value references", INIT, "set R:NULL 1", 3, LOGGED),
    ("SetInteger NULL values", INIT, "set {int_param} NULL", 3, LOGGED),
    ("SetBoolean NULL values", INIT, "set {bool_param} NULL", 3, LOGGED),
    ("SetString NULL values", INIT, "set S:0 NULL", 3, LOGGED),
    ("GetReal NULL values", RUNNING, "getnull {output}", 3, LOGGED),
    ("GetInteger NULL values", RUNNING, "getnull {int_output}", 3, LOGGED),
    ("GetBoolean NULL values", RUNNING, "getnull valid", 3, LOGGED),
    ("GetReal NULL value references", RUNNING, "get R:NULL", 3, LOGGED),
    ("GetFMUstate NULL", RUNNING, "getstatenull", 3, LOGGED),
    ("SetFMUstate NULL", RUNNING, "setstate NULL", 3, LOGGED),
    ("DoStep NULL instance", RUNNING, "@NULL step 1", 3, SILENT),
    ("GetReal NULL instance", RUNNING, "@NULL get {output}", 3, SILENT),
    ("SetupExperiment NULL instance", FRESH, "@NULL setup 0", 3, SILENT),
    ("Instantiate NULL GUID", None, "instantiate bad NULL", "null", LOGGED),
    ("Instantiate NULL resources", None, "instantiate bad - NULL", "null", LOGGED),
    # NaN and infinities
    ("SetReal NaN parameter", INIT, "set {param} nan", 3, LOGGED),
    ("SetReal NaN input", RUNNING, "set {input} nan", 3, LOGGED),
    ("SetReal inf input", RUNNING, "set {input2} inf", 3, LOGGED),
    ("SetReal -inf parameter", INIT, "set {param3} -inf", 3, LOGGED),
    ("SetupExperiment NaN start", FRESH, "setup nan", 3, LOGGED),
    ("DoStep NaN step", RUNNING, "stepat 1 nan", 3, LOGGED),
    ("DoStep NaN time", RUNNING, "stepat nan 1", 3, LOGGED),
    # out of range
    ("second parameter out of range", INIT, "set {param2} {param2_bad}", 3, LOGGED),
    ("parameter out of range", INIT, "set {param} {param_bad}", 3, LOGGED),
    ("third parameter out of range", INIT, "set {param3} {param3_bad}", 3, LOGGED),
    ("Integer parameter out of range", INIT, "set {int_param} {int_bad}", 3, LOGGED),
    ("input out of range", RUNNING, "set {input} {input_bad}", 3, LOGGED),
    ("second input out of range", RUNNING, "set {input2} {input2_bad}", 3, LOGGED),
    ("negative start time", FRESH, "setup -1", 3, LOGGED),
    ("stop before start", FRESH, "setup 10 5", 3, LOGGED),
    ("negative step", RUNNING, "step -1", 3, LOGGED),
    # wrong call order
    ("DoStep before initialization", FRESH, "step 1", 3, LOGGED),
    ("DoStep in initialization mode", INIT, "step 1", 3, LOGGED),
    ("DoStep after terminate", RUNNING + ("terminate",), "step 1", 3, LOGGED),
    ("fixed parameter after initialization", RUNNING, "set {param2} {param2_ok}", 3, LOGGED),
    # wrong types, unknown value references, what FMI allows to be unsupported
    ("SetInteger on a Real", INIT, "set I@{param} 3", 3, LOGGED),
    ("GetInteger on a Real", RUNNING, "get I@{output}", 3, LOGGED),
    ("SetReal on an Integer", INIT, "set R@{int_param} 2", 3, LOGGED),
    ("SetBoolean on a Real", RUNNING, "set B@{input} 1", 3, LOGGED),
    ("GetString on a Real", RUNNING, "get S@{output}", 3, LOGGED),
    ("SetReal unknown value reference", INIT, "set R:9999 1", 3, LOGGED),
    ("GetReal unknown value reference", RUNNING, "get R:9999", 3, LOGGED),
    ("CancelStep", RUNNING, "cancel", 3, LOGGED),
    ("GetDirectionalDerivative", RUNNING, "dirder {output} {input}", 3, LOGGED),
    ("SetRealInputDerivatives", RUNNING, "inder {input} 1 0.5", 3, LOGGED),
    ("GetRealOutputDerivatives", RUNNING, "outder {output} 1", 3, LOGGED),
    # garbage states
    ("SetFMUstate garbage pointer", RUNNING, "setstate GARBAGE", 3, LOGGED),
    ("DeSerialize random bytes", SAVED, "deserialize 1 random 64", 3, LOGGED),
    ("DeSerialize zero bytes", SAVED, "deserialize 1 zero 256", 3, LOGGED),
    ("DeSerialize empty", SAVED, "deserialize 1 zero 0", 3, LOGGED),
    ("DeSerialize half a state", SAVED, "deserialize 0 half", 3, LOGGED),
    ("DeSerialize one byte changed", SAVED, "deserialize 0 flip 40", 3, LOGGED),
    ("Serialize into a short buffer", SAVED, "serialize 0 SMALL", 3, LOGGED),
    ("garbage instance DoStep", RUNNING, "@GARBAGE step 1", 3, SILENT),
    ("garbage instance GetReal", RUNNING, "@GARBAGE get {output}", 3, SILENT),
    # wrong GUID, resource location, FMU type
    ("wrong GUID", None, "instantiate bad 0000-not-this-guid", "null", LOGGED),
    ("resources not a file URI", None, "instantiate bad - http://example.org/resources",
     "null", LOGGED),
    ("resources of no FMU", None, "instantiate bad - file:///nonexistent/resources",
     "null", LOGGED),
    ("model exchange", None, "instantiate bad - - me", "null", LOGGED),
]


#: Each model's variables for the roles of BAD_CALLS, and values out of
#: their ranges (from the modelDescription.xml).
NAMES = {
    "LumbarExtensor": dict(
        param="M_max", param_bad="0", param2="fit_min", param2_bad="1.5", param2_ok="0.5",
        param3="T_fat", param3_bad="0", int_param="mode", int_bad="7", bool_param="fl_curve",
        input="a", input_bad="2", input2="m", input2_bad="-1", output="fit",
        int_output="reps"),
    "TrainerDevice": dict(
        param="m_stack", param_bad="-1", param2="r0", param2_bad="0", param2_ok="0.2",
        param3="v_eps", param3_bad="0", bool_param="stack_inertia", input="phi",
        input_bad="4", input2="omega", input2_bad="200", output="M_load"),
    "ActivationController": dict(
        param="M_max", param_bad="0", param2="fit_min", param2_bad="1.5", param2_ok="0.5",
        param3="T_fat", param3_bad="0", int_param="stop", int_bad="3", input="phi",
        input_bad="4", input2="omega", input2_bad="200", output="a", int_output="reps"),
}

#: After each bad call: what the instance says and whether it runs on.
AFTER = ("get valid {output}", "step 1")


def bad_cases(model):
    """BAD_CALLS for ``model``: (case, the case's lines, its bad call's index,
    status, logged), the roles filled in."""
    out = []
    for case, prelude, call, status, logged in BAD_CALLS:
        start = [] if prelude is None else ["instantiate case", *prelude]
        try:
            lines = [line.format(**NAMES[model]) for line in (*start, call, *AFTER)]
        except KeyError:
            continue
        out.append((case, lines + ["free"], len(start), status, logged))
    return out


def bad_calls_script(model="LumbarExtensor"):
    return _lines(*[line for case, lines, *_ in bad_cases(model)
                    for line in (f"# CASE {case}", *lines)])


def bad_call_results(out, model="LumbarExtensor"):
    """{case: the case's calls} for the cases the host finished (the bad
    call is ``calls[index]`` of bad_cases): matched to the table in order
    (the host echoes each command)."""
    calls = iter(fh.parse(out))
    results = {}
    for case, lines, *_ in bad_cases(model):
        got = [next(calls, None) for _ in lines]
        if any(c is None for c in got) or [c.command for c in got] != lines:
            break
        results[case] = got
    return results


#: Where the native FMU differs from its Python twin by design (its
#: documentation, "Differences from the Python FMUs" in
#: fmu_src/native/README.md, which says `why`): (why, the native bad call's
#: result, a text its message has). Left out of the comparisons below and held by
#: test_the_documented_differences_of_the_native_fmu.
DOCUMENTED_NATIVE_DIFFERENCES = {
    "Instantiate NULL resources":
        ("fmuResourceLocation is not used: the native FMUs need no resources", "ok", None),
    "resources not a file URI":
        ("fmuResourceLocation is not used: the native FMUs need no resources", "ok", None),
    "resources of no FMU":
        ("fmuResourceLocation is not used: the native FMUs need no resources", "ok", None),
    "DeSerialize one byte changed":
        ("the checksum of a serialized state is FNV-1a 64", "3 state=null",
         "the serialized state is damaged (its checksum does not match)"),
}


def _state_sizes_masked(text):
    """The two implementations' serialized states differ in size by design."""
    text = re.sub(r"size=\d+", "size=N", text)
    text = re.sub(r"\d+ bytes of payload, its header says \d+", "N bytes of payload, "
                  "its header says M", text)
    return re.sub(r"the state needs \d+ bytes, the buffer has \d+",
                  "the state needs N bytes, the buffer has M", text)


def _case_text(calls):
    return _state_sizes_masked("\n".join(
        line for c in calls for line in (f"CALL {c.command}", *c.logs, f"-> {c.result}",
                                          *c.steps)))


# --- linux64 against win64 --------------------------------------------------------------

def _windows_binary(folder, model):
    path = Path(folder) / "binaries" / "win64" / f"{model}.dll"
    if not path.is_file():
        pytest.skip(f"the native {model} FMU has no binaries/win64 (build with mingw)")
    return path


WINDOWS_CASES = sorted(SCENARIOS) + [(model, "bad calls") for model in MODELS]


@pytest.mark.parametrize("model,scenario", WINDOWS_CASES,
                         ids=[f"{m}-{s}" for m, s in WINDOWS_CASES])
def test_win64_under_wine_equals_linux64(model, scenario, linux_host, windows_host, wine,
                                         native_fmus, tmp_path):
    """The same script in the linux64 host on the .so and in the win64 host
    (mingw, run by wine) on the DLL: the same calls, statuses and messages,
    every number within 1e-12 (scaled by max(1, |value|)); the win64 C
    runtime's libm (sin, exp, pow) may differ from glibc's in the last bit,
    which a run of a few hundred steps does not amplify beyond that."""
    folder = _native(native_fmus, model)
    _windows_binary(folder, model)
    script = bad_calls_script(model) if scenario == "bad calls" else SCENARIOS[model, scenario]
    code, linux = fh.run_script(linux_host, folder, model, script, tmp_path, name="linux")
    assert code == 0 and "DONE ok" in linux, linux[-3000:]
    code, windows = fh.run_script(windows_host, folder, model, script, tmp_path, wine=wine,
                                  name="windows")
    assert code == 0 and "DONE ok" in windows, windows[-3000:]
    assert "HOST win64" in windows and "HOST linux64" in linux
    worst, mismatches = fh.compare(linux, windows)
    print(f"{model} {scenario}: worst scaled difference win64 - linux64 {worst:.3g}")
    assert not mismatches, "\n".join(mismatches[:20])
    assert len(fh.parse(linux)) > 5


GERMAN = "German_Germany.1252"   # a locale with a decimal comma, known to wine


@pytest.mark.parametrize("model", MODELS)
def test_win64_messages_keep_the_decimal_point_in_a_german_locale(
        model, linux_host, windows_host, wine, native_fmus, tmp_path):
    """A host application that sets a locale with a decimal comma
    (setlocale(LC_ALL, "German_Germany.1252") in the win64 host): the DLL's
    messages and values are those of linux64 in the C locale, "1.5" and not
    "1,5"."""
    folder = _native(native_fmus, model)
    _windows_binary(folder, model)
    script = bad_calls_script(model) + SCENARIOS[
        model, "recovery" if model == "LumbarExtensor" else "run"]
    code, linux = fh.run_script(linux_host, folder, model, script, tmp_path, name="linux")
    assert code == 0 and "DONE ok" in linux, linux[-3000:]
    code, windows = fh.run_script(windows_host, folder, model, f"locale {GERMAN}\n" + script,
                                  tmp_path, wine=wine, name="windows")
    assert code == 0 and "DONE ok" in windows, windows[-3000:]
    lines = fh.protocol_lines(windows)
    assert lines[:2] == [f"CALL locale {GERMAN}", "-> ok decimal_point=,"], lines[:2]
    worst, mismatches = fh.compare(linux, "\n".join(lines[2:]))
    assert not mismatches, "\n".join(mismatches[:20])


@pytest.mark.parametrize("model", MODELS)
def test_linux64_messages_keep_the_decimal_point_in_a_german_locale(
        model, linux_host, native_fmus, comma_locale, tmp_path):
    """The same on linux64: setlocale(LC_ALL, "de_DE.UTF-8") in the host
    changes nothing in the FMU's messages and values."""
    folder = _native(native_fmus, model)
    script = bad_calls_script(model) + SCENARIOS[
        model, "recovery" if model == "LumbarExtensor" else "run"]
    code, plain = fh.run_script(linux_host, folder, model, script, tmp_path, name="plain")
    assert code == 0 and "DONE ok" in plain, plain[-3000:]
    code, german = fh.run_script(linux_host, folder, model, "locale de_DE.UTF-8\n" + script,
                                 tmp_path, name="german", env={"LOCPATH": str(comma_locale)})
    assert code == 0 and "DONE ok" in german, german[-3000:]
    lines = fh.protocol_lines(german)
    assert lines[:2] == ["CALL locale de_DE.UTF-8", "-> ok decimal_point=,"], lines[:2]
    worst, mismatches = fh.compare(plain, "\n".join(lines[2:]))
    assert not mismatches, "\n".join(mismatches[:20])


# --- native against the Python twin, in the same C host --------------------------------

TWIN_CASES = sorted(SCENARIOS) + [(model, "bad calls") for model in MODELS]
#: Native against Python: the bound of issue 16 (1e-9), here scaled by
#: max(1, |value|) rather than by each output's range.
TWIN_TOLERANCE = 1e-9


@pytest.mark.parametrize("model,scenario", TWIN_CASES, ids=[f"{m}-{s}" for m, s in TWIN_CASES])
def test_native_behaves_as_its_python_twin_in_a_c_host(model, scenario, linux_host,
                                                       native_fmus, python_fmus, tmp_path):
    """The same script in the C host on the native FMU and on the Python
    one: the same calls and statuses, the same messages character for
    character (rejections, the error state, the GUID and resource checks,
    the state checks), valid false and the outputs NaN after a rejected
    call, the same start time and recovery, and every number within 1e-9."""
    script = bad_calls_script(model) if scenario == "bad calls" else SCENARIOS[model, scenario]
    results = []
    for folder in (python_fmus[model], _native(native_fmus, model)):
        code, out = fh.run_script(linux_host, folder, model, script, tmp_path)
        assert code == 0 and "DONE ok" in out, out[-3000:]
        results.append(out)
    if scenario == "bad calls":
        python, native = (bad_call_results(out, model) for out in results)
        assert len(python) == len(native) == len(bad_cases(model))
        results = ["\n".join(_case_text(r[case]) for case, *_ in bad_cases(model)
                             if case not in DOCUMENTED_NATIVE_DIFFERENCES)
                   for r in (python, native)]
    worst, mismatches = fh.compare(*map(_state_sizes_masked, results),
                                   tolerance=TWIN_TOLERANCE)
    print(f"{model} {scenario}: worst scaled difference native - Python {worst:.3g}")
    assert not mismatches, "\n".join(mismatches[:20])


# --- what the binaries need and offer ------------------------------------------------

ALLOWED_DLLS = ("kernel32.dll", "msvcrt.dll")
ALLOWED_NEEDED = ("libc.so.6", "libm.so.6", "ld-linux-x86-64.so.2")


def _objdump(*args):
    tool = shutil.which("objdump") or shutil.which("x86_64-w64-mingw32-objdump")
    if tool is None:
        pytest.skip("needs objdump (binutils)")
    return subprocess.run([tool, *args], capture_output=True, text=True, check=True).stdout


def dll_imports_and_exports(path):
    out = _objdump("-p", str(path))
    imports = [line.split(":", 1)[1].strip() for line in out.splitlines()
               if line.strip().startswith("DLL Name:")]
    table = out.split("[Ordinal/Name Pointer] Table", 1)
    exports = re.findall(r"^\s*\[\s*\d+\]\s+(\S+)", table[1].split("\n\n", 1)[0], re.M) \
        if len(table) == 2 else []
    return imports, exports


def so_needed_and_exports(path):
    out = _objdump("-p", str(path))
    needed = [line.split()[1] for line in out.splitlines() if line.strip().startswith("NEEDED")]
    symbols = _objdump("-T", str(path))
    exports = []
    for line in symbols.splitlines():
        parts = line.split()
        # address flags section [alignment/size] [version] name; defined = not *UND*
        if len(parts) >= 4 and "*UND*" not in line and (" g " in line or " w " in line) \
                and (" DF " in line or " DO " in line or " D  " in line):
            exports.append(parts[-1])
    return needed, exports


@pytest.mark.parametrize("model", MODELS)
def test_the_dll_needs_only_kernel32_and_the_c_runtime(model, native_fmus):
    imports, exports = dll_imports_and_exports(_windows_binary(_native(native_fmus, model), model))
    bad = [d for d in imports if d.lower() not in ALLOWED_DLLS
           and not d.lower().startswith("api-ms-win-crt-")]
    assert imports and not bad, imports
    assert exports and all(e.startswith("fmi2") for e in exports), exports
    assert "fmi2DoStep" in exports and "fmi2Instantiate" in exports


@pytest.mark.parametrize("model", MODELS)
def test_the_so_needs_only_libc_and_libm(model, native_fmus):
    so = Path(_native(native_fmus, model)) / "binaries" / "linux64" / f"{model}.so"
    needed, exports = so_needed_and_exports(so)
    assert needed and all(n in ALLOWED_NEEDED for n in needed), needed
    assert exports and all(e.startswith("fmi2") for e in exports), sorted(exports)
    assert "fmi2DoStep" in exports and "fmi2Instantiate" in exports


def test_the_export_checks_can_fail(fmu_path, tmp_path):
    """The checks above see a binary that needs more or exports more: the
    Python FMU's Linux bridge (it needs libdl), and a DLL built here that
    calls into USER32 and exports another function."""
    folder = fh.extract(fmu_path, tmp_path / "py")
    needed, exports = so_needed_and_exports(folder / "binaries/linux64/LumbarExtensor.so")
    assert [n for n in needed if n not in ALLOWED_NEEDED], needed
    assert "fmi2DoStep" in exports
    if shutil.which(fh.MINGW) is None:
        pytest.skip(f"needs {fh.MINGW} for the DLL half")
    source = tmp_path / "other.c"
    source.write_text("#include <windows.h>\n"
                      "__declspec(dllexport) int fmi2DoStep(void) { return 0; }\n"
                      "__declspec(dllexport) int other(void) "
                      "{ return MessageBoxA(0, \"\", \"\", 0); }\n")
    dll = tmp_path / "other.dll"
    subprocess.run([fh.MINGW, "-shared", str(source), "-o", str(dll), "-luser32"], check=True)
    imports, exports = dll_imports_and_exports(dll)
    assert "USER32.dll" in imports, imports
    assert sorted(exports) == ["fmi2DoStep", "other"], exports


# --- robustness in the C host ----------------------------------------------------------

FULL_RUN = _lines(
    "instantiate valgrind", "setup 0", "enter", "set mode 3 m 39 fl_curve true", "exit",
    "run 30 1 fit a_req reps exhausted", "getstate 0", "serialize 0", "run 5 1 fit",
    "deserialize 1", "setstate 0", "getstate 2", "deserialize 0", "setstate 0",
    "run 5 1 fit", "freestate 1", "set a nan", "reset", "setup 0", "enter",
    "set mode 1 a 1 m 10", "exit", "run 20 0.1 phi omega fit", "terminate", "free")


def _valgrind():
    tool = shutil.which("valgrind")
    if tool is None:
        pytest.skip("needs valgrind")
    return (tool, "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=definite",
            "--track-origins=yes", "--num-callers=30")


@pytest.mark.parametrize("model", MODELS + ("bad calls",))
def test_valgrind_clean_in_the_c_host(model, linux_host, native_fmus, tmp_path):
    """instantiate, steps, state get/set/serialize/deserialize, a rejected
    value, reset, free, unload (and the table of bad calls on
    LumbarExtensor): memcheck finds no error (exit code 99 on any), no
    definite leak."""
    if model == "bad calls":
        model, script = "LumbarExtensor", bad_calls_script()
    else:
        script = FULL_RUN if model == "LumbarExtensor" else _lines(
            *SCENARIOS[model, "run"].splitlines()[:60], "getstate 1", "serialize 1",
            "deserialize 1", "setstate 1", "deserialize 0 half", "setstate GARBAGE", "free")
    code, out = fh.run_script(linux_host, _native(native_fmus, model), model, script,
                              tmp_path, wrapper=_valgrind())
    assert code == 0, out[-6000:]
    assert "DONE ok" in out and "ERROR SUMMARY: 0 errors" in out, out[-6000:]


@pytest.mark.parametrize("kind,count", [("loadcycles", 1000), ("instcycles", 10000)])
def test_memory_does_not_grow_over_cycles(kind, count, linux_host, native_fmus, tmp_path):
    """1000 load/instantiate/step/free/unload cycles, 10 000
    instantiate/step/free cycles: the resident memory after the last cycle
    is less than 5 MB above that after the tenth."""
    growth = {}
    for model in [m for m in MODELS if m in native_fmus]:
        code, out = fh.run_script(linux_host, native_fmus[model], model,
                                  f"{kind} {count}\n", tmp_path)
        assert code == 0 and "DONE ok" in out, out[-3000:]
        early, end = fh.rss_growth(fh.parse(out)[0])
        growth[model] = end - early
    print(f"{kind} {count}: RSS growth KiB {growth}")
    assert all(g < 5 * 1024 for g in growth.values()), growth


def _threads_script(model, repeat=5):
    """The model's scenario, ``repeat`` times over (long enough for the two
    threads to overlap), as a threads block."""
    body = SCENARIOS[model, "inverse" if model == "LumbarExtensor" else "run"]
    return _lines("threads 2", *[body.rstrip("\n")] * repeat, "end")


@pytest.mark.parametrize("kind", ["native", "python"])
@pytest.mark.parametrize("model", MODELS)
def test_two_threads_are_bit_identical_to_a_serial_run(model, kind, linux_host, request,
                                                       tmp_path):
    """The host runs the scenario once serially, then in two threads at
    once, each with its own instance; every thread's output (all values in
    %.17g, the logged messages) is the serial one, character for
    character."""
    folder = _fmus(request, kind, model)
    code, out = fh.run_script(linux_host, folder, model, _threads_script(model), tmp_path)
    assert code == 0 and "DONE ok" in out, out[-3000:]
    first = fh.parse(out)[0]
    assert first.command == "threads 2", out[:500]
    assert first.result.startswith("0 identical=1"), out[-6000:]
    assert out.count("STEP t=") > 20


@pytest.mark.parametrize("kind", ["native", "python"])
@pytest.mark.parametrize("model", MODELS)
def test_the_table_of_bad_calls(model, kind, linux_host, request, tmp_path):
    """Every bad call of BAD_CALLS the model has roles for: the status the
    table gives (the Python twin's: fmi2Error, or no instance), a message
    logged in that call with that status where the FMU has an instance to
    log to, and the host goes on to the next case (no crash, no hang)."""
    folder = _fmus(request, kind, model)
    code, out = fh.run_script(linux_host, folder, model, bad_calls_script(model), tmp_path,
                              timeout=600)
    results = bad_call_results(out, model)
    cases = bad_cases(model)
    missing = [case for case, *_ in cases if case not in results]
    assert code == 0 and "DONE ok" in out and not missing, (missing[:1], out[-3000:])
    assert len(cases) >= 45
    wrong = []
    for case, _, index, status, logged in cases:
        if kind == "native" and case in DOCUMENTED_NATIVE_DIFFERENCES:
            continue
        call = results[case][index]
        got = call.result.split(" ", 1)[0] if status == "null" else call.status
        errors = [line for line in call.logs if line.startswith(("LOG status=3", "LOG status=2"))]
        if got != status:
            wrong.append(f"{case}: status {got}, expected {status} ({call.result})")
        elif logged and not errors:
            wrong.append(f"{case}: no message logged ({call.logs})")
        elif not logged and call.logs:
            wrong.append(f"{case}: a message without an instance? {call.logs}")
    assert not wrong, "\n".join(wrong)


@pytest.fixture(scope="module")
def bad_calls_both(linux_host, native_fmus, python_fmus, tmp_path_factory):
    """(Python twin's, native's) bad_call_results of the whole table."""
    tmp = tmp_path_factory.mktemp("bad_calls")
    outs = []
    for folder in (python_fmus["LumbarExtensor"], _native(native_fmus, "LumbarExtensor")):
        code, out = fh.run_script(linux_host, folder, "LumbarExtensor", bad_calls_script(), tmp)
        assert code == 0 and "DONE ok" in out, out[-3000:]
        outs.append(bad_call_results(out))
    return outs


def _bad_call(results, case):
    index = next(i for c, _, i, *_ in bad_cases("LumbarExtensor") if c == case)
    return results[case][index]


@pytest.mark.parametrize("case", sorted(DOCUMENTED_NATIVE_DIFFERENCES))
def test_the_documented_differences_of_the_native_fmu(case, bad_calls_both):
    """A case of DOCUMENTED_NATIVE_DIFFERENCES: the native FMU does what its
    documentation says, and the Python twin does otherwise."""
    python, native = (_bad_call(r, case) for r in bad_calls_both)
    why, result, message = DOCUMENTED_NATIVE_DIFFERENCES[case]
    assert native.result == result, (why, native)
    if message:
        assert any(message in line for line in native.logs), (why, native.logs)
    assert _case_text([python]) != _case_text([native])
    readme = (Path(__file__).parent.parent / "fmu_src" / "native" / "README.md").read_text()
    assert why.lower() in " ".join(readme.replace("`", "").split()).lower()
