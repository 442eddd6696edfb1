"""The FMU in co-simulation engines other than fmpy, as a device partner runs it.

* libcosim (the Open Simulation Platform's engine) through ``libcosimpy``:
  mode 3 and mode 1 against fmpy, an input one ulp above its bound, an
  invalid parameter before initialisation (libcosim aborts the process, with
  the FMU's message), an invalid input during the run (libcosim stops the
  execution with the FMU's message), two coupled instances, an SSP file, and
  libcosim's C API in a host without Python.
* Ecos through ``ecospy``: the same runs; Ecos ignores fmi2Error, so there
  the FMU's ``valid`` output (false, Real outputs NaN, reps -1) is what a
  master sees; and Ecos's native command-line tool on an SSP file.

Every engine runs in a subprocess (libcosim calls std::terminate on an
fmi2Error during initialisation, which would take pytest with it), with
TMPDIR in the test's folder (an aborted libcosim leaves its extracted FMU
there). A test is skipped, saying why, when its engine is not installed (both
are in the ``test`` extra) or cannot load.
"""

import importlib.util
import json
import math
import os
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmpy import read_model_description, simulate_fmu

import ssp_engines as engines

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"),
    reason="the FMU's Linux binary returns fmi2Error for rejected calls (its Windows binary "
           "is pythonfmu's, which does not)")

LOAD = 39.0          # kg, mode 3: person 2's 10-RM region
STOP = 48.0          # s
T_EXHAUSTED = 42.983  # s, mode 3 at 39 kg through fmpy
ONE_ULP_ABOVE_1 = 1.0000000000000002
TOO_HIGH = 1.0 + 1e-9
BAD_FIT_MIN = "invalid value: fit_min = 1.5 is out of range; allowed: (0, 1)"
BAD_A = f"invalid value: a = {TOO_HIGH!r} is out of range; allowed: [0, 1]"
MODE1 = {"mode": 1, "a": 0.5, "m": 20.0}
MODE1_OUT = ["phi", "omega", "alpha", "fit", "M_m", "M_stop", "reps", "valid"]
MODE3_OUT = ["reps", "t_exhausted", "exhausted", "a_peak", "valid"]


# --- engines ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def libcosim():
    error = engines.engine_error(*engines.PROBES["libcosim"])
    if error:
        pytest.skip(error)


@pytest.fixture(scope="module")
def ecos():
    error = engines.engine_error(*engines.PROBES["ecos"])
    if error:
        pytest.skip(error)


@pytest.fixture(scope="module")
def types(fmu_path):
    """FMI type of each variable, by name."""
    return {v.name: v.type for v in read_model_description(str(fmu_path)).modelVariables}


# Drivers: argv[1] is a JSON spec; the last stdout line "RESULT {...}" is the outcome.
# A spec has "step" [s], "instances" [[name, fmu, {initial values}]], "connections"
# [[from, output, to, input]], "phases" [{"until": s or "steps": n, "set": {instance:
# {input: value}}}], "read" {instance: [names]} and "types" {name: FMI type}.

LIBCOSIM_DRIVER = textwrap.dedent("""
    import gc, json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
    from libcosimpy._internal import get_last_error_message

    def main(spec):
        log_output_level(CosimLogLevel.WARNING)
        step = round(spec["step"] * 1e9)
        slaves = []
        if "ssp" in spec:
            ex = CosimExecution.from_ssp_file(spec["ssp"], step_size=step)
        else:
            ex = CosimExecution.from_step_size(step_size=step)
        index = {}
        for name, fmu, _ in spec.get("instances", []):
            slaves.append(CosimLocalSlave(fmu_path=fmu, instance_name=name))
            index[name] = ex.add_local_slave(slaves[-1])
            assert index[name] >= 0, get_last_error_message()
        for name in spec["read"]:
            index.setdefault(name, ex.slave_index_from_instance_name(name))
        vr = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)}
              for name, i in index.items()}
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        man = CosimManipulator.create_override()
        ex.add_manipulator(man)
        initial = {"Real": ex.real_initial_value, "Integer": ex.integer_initial_value,
                   "Boolean": ex.boolean_initial_value}
        for name, _, values in spec.get("instances", []):
            for var, value in values.items():
                assert initial[spec["types"][var]](index[name], vr[name][var], value)
        for src, out, dst, inp in spec.get("connections", []):
            assert ex.connect_real_variables(index[src], vr[src][out],
                                             index[dst], vr[dst][inp]) == 0
        getters = {"Real": obs.last_real_values, "Integer": obs.last_integer_values,
                   "Boolean": obs.last_boolean_values}
        phases = []
        for phase in spec["phases"]:
            for name, values in phase.get("set", {}).items():
                for var, value in values.items():
                    assert man.slave_real_values(index[name], [vr[name][var]], [value])
            ok = ex.simulate_until(target_time=round(phase["until"] * 1e9))
            status = ex.status()
            values = {name: {var: getters[spec["types"][var]](index[name], [vr[name][var]])[0]
                             for var in names} for name, names in spec["read"].items()}
            phases.append(dict(ok=ok, time=status.current_time / 1e9, state=status.state,
                               values=values, last_error=get_last_error_message()))
        # Free everything here, while the interpreter runs: a slave freed in the
        # interpreter's own teardown can no longer call into it (fmi2Terminate
        # then logs an error).
        del ex, obs, man, slaves, initial, getters
        gc.collect()
        return phases

    print("RESULT " + json.dumps(main(json.loads(sys.argv[1]))), flush=True)
""")

ECOS_DRIVER = textwrap.dedent("""
    import json, sys
    from ecospy import EcosSimulation, EcosSimulationStructure, EcosLib

    def main(spec):
        EcosLib.set_log_level(spec.get("log", "warn"))
        ss = EcosSimulationStructure()
        params = {}
        for name, fmu, values in spec["instances"]:
            ss.add_model(name, fmu)
            params.update({f"{name}::{var}": value for var, value in values.items()})
        for src, out, dst, inp in spec.get("connections", []):
            ss.make_real_connection(f"{src}::{out}", f"{dst}::{inp}")
        if params:
            ss.add_parameter_set("initial", params)
        sim = EcosSimulation(structure=ss, step_size=spec["step"])
        initialised = sim.init(parameter_set="initial" if params else None)
        get = {"Real": sim.get_real, "Integer": sim.get_integer, "Boolean": sim.get_bool}
        phases = []
        for phase in spec["phases"]:
            for name, values in phase.get("set", {}).items():
                for var, value in values.items():
                    sim.set_real(f"{name}::{var}", value)
            sim.step(phase["steps"])
            values = {name: {var: get[spec["types"][var]](f"{name}::{var}") for var in names}
                      for name, names in spec["read"].items()}
            phases.append(dict(initialised=initialised, time=sim.get_time(), values=values))
        sim.terminate()
        sim.free()
        ss.free()
        return phases

    print("RESULT " + json.dumps(main(json.loads(sys.argv[1]))), flush=True)
""")


def _run_driver(driver, spec, tmp_path, timeout=600):
    """(returncode, phases or None, stdout + stderr) of a driver in a subprocess."""
    script = tmp_path / "driver.py"
    script.write_text(driver)
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env["TMPDIR"] = str(tmp_path)
    run = subprocess.run([sys.executable, str(script), json.dumps(spec)], capture_output=True,
                         text=True, timeout=timeout, env=env, cwd=tmp_path)
    results = [line[len("RESULT "):] for line in run.stdout.splitlines()
               if line.startswith("RESULT ")]
    return run.returncode, (json.loads(results[-1]) if results else None), \
        run.stdout + run.stderr


def _spec(types, fmu_path, initial, phases, read, step=0.01, **more):
    return dict(step=step, instances=[["trunk", str(fmu_path), initial]], phases=phases,
                read={"trunk": read}, types=types, **more)


def _ok(code, phases, out):
    assert code == 0 and phases is not None, out
    assert "[error]" not in out and "fmi2Error" not in out, out
    return phases


# --- fmpy, the reference ------------------------------------------------------------------

def _fmpy_rows(fmu_path, start_values, names, stop):
    result = simulate_fmu(str(fmu_path), stop_time=stop, step_size=0.01, output_interval=0.01,
                          start_values=start_values, output=names)
    return result


def _row_at(result, t):
    row = result[abs(result["time"] - t) < 1e-6]
    assert len(row) == 1
    return {name: row[name][0].item() for name in result.dtype.names if name != "time"}


@pytest.fixture(scope="module")
def fmpy_mode3(fmu_path):
    return _row_at(_fmpy_rows(fmu_path, {"m": LOAD}, MODE3_OUT, STOP), STOP)


@pytest.fixture(scope="module")
def fmpy_mode1(fmu_path):
    result = _fmpy_rows(fmu_path, MODE1, MODE1_OUT, STOP)
    return {1.0: _row_at(result, 1.0), STOP: _row_at(result, STOP)}


def _assert_mode3(values, fmpy_mode3):
    assert fmpy_mode3["reps"] == 10 and fmpy_mode3["t_exhausted"] == pytest.approx(
        T_EXHAUSTED, abs=5e-4)
    assert values["reps"] == 10
    assert values["exhausted"] is True and values["valid"] is True
    assert values["t_exhausted"] == pytest.approx(fmpy_mode3["t_exhausted"], rel=1e-12)
    assert values["a_peak"] == pytest.approx(fmpy_mode3["a_peak"], rel=1e-12)


def _assert_like_fmpy(values, reference):
    for name in MODE1_OUT:
        if isinstance(reference[name], float):
            assert values[name] == pytest.approx(reference[name], rel=1e-9, abs=1e-12), name
        else:
            assert values[name] == reference[name], name


# --- libcosim -------------------------------------------------------------------------------

def test_libcosim_mode3_gives_fmpys_reps_and_exhaustion(libcosim, fmu_path, types, fmpy_mode3,
                                                        tmp_path):
    phases = _ok(*_run_driver(LIBCOSIM_DRIVER, _spec(
        types, fmu_path, {"m": LOAD}, [{"until": STOP}], MODE3_OUT), tmp_path))
    assert phases[0]["ok"] and phases[0]["time"] == STOP
    _assert_mode3(phases[0]["values"]["trunk"], fmpy_mode3)


def test_libcosim_mode1_follows_fmpy(libcosim, fmu_path, types, fmpy_mode1, tmp_path):
    phases = _ok(*_run_driver(LIBCOSIM_DRIVER, _spec(
        types, fmu_path, MODE1, [{"until": 1.0}, {"until": STOP}], MODE1_OUT), tmp_path))
    for phase, t in zip(phases, (1.0, STOP)):
        assert phase["ok"] and phase["time"] == t
        _assert_like_fmpy(phase["values"]["trunk"], fmpy_mode1[t])


def test_libcosim_takes_one_ulp_above_the_bound_as_the_bound(libcosim, fmu_path, types,
                                                              tmp_path):
    """a = 1 + 2**-52 as the initial value and as an input during the run."""
    read = ["a_req", "a_peak", "valid"]
    for initial, phases in (
            ({**MODE1, "a": ONE_ULP_ABOVE_1}, [{"until": 1.0}]),
            (MODE1, [{"until": 1.0}, {"until": 2.0, "set": {"trunk": {"a": ONE_ULP_ABOVE_1}}}])):
        result = _ok(*_run_driver(LIBCOSIM_DRIVER, _spec(types, fmu_path, initial, phases, read),
                                  tmp_path))
        last = result[-1]
        assert last["ok"] and last["time"] == phases[-1]["until"]
        assert last["values"]["trunk"] == {"a_req": 1.0, "a_peak": 1.0, "valid": True}


def test_libcosim_aborts_on_an_invalid_parameter_with_the_fmus_message(libcosim, fmu_path,
                                                                       types, tmp_path):
    """fit_min = 1.5 before initialisation: fmi2Error from fmi2SetReal; libcosim
    0.0.6 throws cosim::error out of its worker thread, std::terminate aborts
    the process. The FMU's message is all a partner gets: it must say what is
    wrong and what is allowed."""
    code, phases, out = _run_driver(LIBCOSIM_DRIVER, _spec(
        types, fmu_path, {"fit_min": 1.5, "m": LOAD}, [{"until": 1.0}], ["valid"]), tmp_path)
    assert phases is None and code != 0, out
    assert BAD_FIT_MIN in out
    if code == -signal.SIGABRT:
        assert "terminate called after throwing an instance of 'cosim::error'" in out


def test_libcosim_stops_on_an_invalid_input_during_the_run(libcosim, fmu_path, types,
                                                           tmp_path):
    """a = 1 + 1e-9 from t = 1 s: libcosim does not ignore the fmi2Error of the
    set; simulate_until returns false, the execution is in its error state at
    t = 1 s and its last error is the FMU's message. The process goes on."""
    phases = [{"until": 1.0}, {"until": 2.0, "set": {"trunk": {"a": TOO_HIGH}}}]
    code, result, out = _run_driver(LIBCOSIM_DRIVER, _spec(types, fmu_path, MODE1, phases,
                                                           ["valid"]), tmp_path)
    assert code == 0 and result is not None, out
    before, after = result
    assert before["ok"] and before["values"]["trunk"]["valid"] is True
    assert after["ok"] is False and after["state"] == 2 and after["time"] == 1.0  # ERROR
    assert BAD_A in after["last_error"]
    assert BAD_A in out   # logged through libcosim's logger too


def test_libcosim_two_instances_own_load_through_m_ext(libcosim, fmu_path, types, tmp_path):
    """Two instances in one process: "load" (mode 3, m = 39 kg) gives its M_load
    to "trunk"'s M_ext (mode 1, a = 0.5, m = 0); trunk moves exactly as one
    instance with its own load m = 39 kg (M_load is known at initialisation)."""
    read = ["phi", "omega", "fit", "M_m"]
    mode1 = {"mode": 1, "a": 0.5}
    one = _ok(*_run_driver(LIBCOSIM_DRIVER, _spec(
        types, fmu_path, {**mode1, "m": LOAD}, [{"until": 1.0}], read), tmp_path))
    two = _ok(*_run_driver(LIBCOSIM_DRIVER, dict(
        step=0.01, types=types, phases=[{"until": 1.0}], read={"trunk": read + ["M_ext"]},
        instances=[["load", str(fmu_path), {"m": LOAD}], ["trunk", str(fmu_path), mode1]],
        connections=[["load", "M_load", "trunk", "M_ext"]]), tmp_path))
    single, coupled = one[0]["values"]["trunk"], two[0]["values"]["trunk"]
    assert coupled.pop("M_ext") == pytest.approx(0.1496 * LOAD * 9.81, rel=1e-12)
    assert coupled == single
    assert -0.7 < single["phi"] < -0.1   # sinking, not yet on the flexion stop


SSD = textwrap.dedent("""\
    <?xml version="1.0" encoding="UTF-8"?>
    <ssd:SystemStructureDescription version="1.0" name="lumbar"
        xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
        xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
      <ssd:System name="system">
        <ssd:Elements>
          <ssd:Component name="trunk" source="resources/LumbarExtensor.fmu">
            <ssd:ParameterBindings>
              <ssd:ParameterBinding>
                <ssd:ParameterValues>
                  <ssv:ParameterSet version="1.0" name="load">
                    <ssv:Parameters>
                      <ssv:Parameter name="m"><ssv:Real value="{load}"/></ssv:Parameter>
                    </ssv:Parameters>
                  </ssv:ParameterSet>
                </ssd:ParameterValues>
              </ssd:ParameterBinding>
            </ssd:ParameterBindings>
          </ssd:Component>
        </ssd:Elements>
      </ssd:System>
      <ssd:DefaultExperiment startTime="0" stopTime="{stop}"/>
    </ssd:SystemStructureDescription>
""")


def _ssp_folder(fmu_path, folder):
    """An unpacked SSP: LumbarExtensor, parameter set "load" with m = 39 kg."""
    (folder / "resources").mkdir(parents=True)
    shutil.copy(fmu_path, folder / "resources" / "LumbarExtensor.fmu")
    (folder / "SystemStructure.ssd").write_text(SSD.format(load=LOAD, stop=STOP))
    return folder


def test_libcosim_runs_an_ssp(libcosim, fmu_path, types, fmpy_mode3, tmp_path):
    ssp = _ssp_folder(fmu_path, tmp_path / "lumbar")
    phases = _ok(*_run_driver(LIBCOSIM_DRIVER, dict(
        step=0.01, types=types, ssp=str(ssp / "SystemStructure.ssd"), phases=[{"until": STOP}],
        read={"trunk": MODE3_OUT}), tmp_path))
    _assert_mode3(phases[0]["values"]["trunk"], fmpy_mode3)


COSIM_C_HOST = textwrap.dedent("""
    /* A libcosim host without Python: libcosimc's C API (no header ships with
       libcosimpy; these are its declarations). argv: fmu m vr_m vr_reps
       vr_t_exhausted vr_valid stop_ns step_ns */
    #include <stdbool.h>
    #include <stdint.h>
    #include <stdio.h>
    #include <stdlib.h>
    typedef struct cosim_execution_s cosim_execution;
    typedef struct cosim_slave_s cosim_slave;
    typedef struct cosim_observer_s cosim_observer;
    typedef uint32_t vref;
    void cosim_log_set_output_level(int);
    cosim_execution *cosim_execution_create(int64_t start, int64_t step);
    cosim_slave *cosim_local_slave_create(const char *path, const char *name);
    int cosim_execution_add_slave(cosim_execution *, cosim_slave *);
    int cosim_execution_set_real_initial_value(cosim_execution *, int, vref, double);
    int cosim_execution_simulate_until(cosim_execution *, int64_t);
    cosim_observer *cosim_last_value_observer_create(void);
    int cosim_execution_add_observer(cosim_execution *, cosim_observer *);
    int cosim_observer_slave_get_real(cosim_observer *, int, const vref *, size_t, double *);
    int cosim_observer_slave_get_integer(cosim_observer *, int, const vref *, size_t, int *);
    int cosim_observer_slave_get_boolean(cosim_observer *, int, const vref *, size_t, bool *);
    const char *cosim_last_error_message(void);
    int cosim_execution_destroy(cosim_execution *);
    int cosim_local_slave_destroy(cosim_slave *);
    int cosim_observer_destroy(cosim_observer *);

    int main(int argc, char **argv) {
        if (argc != 9) return 2;
        vref m = atoi(argv[3]), reps_vr = atoi(argv[4]), te_vr = atoi(argv[5]),
             valid_vr = atoi(argv[6]);
        cosim_log_set_output_level(3); /* warnings and worse */
        cosim_execution *ex = cosim_execution_create(0, atoll(argv[8]));
        cosim_slave *slave = cosim_local_slave_create(argv[1], "trunk");
        if (!ex || !slave) { printf("CREATE %s\\n", cosim_last_error_message()); return 1; }
        int i = cosim_execution_add_slave(ex, slave);
        cosim_observer *obs = cosim_last_value_observer_create();
        cosim_execution_add_observer(ex, obs);
        if (i < 0 || cosim_execution_set_real_initial_value(ex, i, m, atof(argv[2])) != 0) {
            printf("SETUP %s\\n", cosim_last_error_message()); return 1;
        }
        int ok = cosim_execution_simulate_until(ex, atoll(argv[7]));
        int reps = -99; double t_exhausted = -99; bool valid = false;
        cosim_observer_slave_get_integer(obs, i, &reps_vr, 1, &reps);
        cosim_observer_slave_get_real(obs, i, &te_vr, 1, &t_exhausted);
        cosim_observer_slave_get_boolean(obs, i, &valid_vr, 1, &valid);
        printf("RUN ok=%d reps=%d t_exhausted=%.17g valid=%d\\n", ok, reps, t_exhausted, valid);
        cosim_execution_destroy(ex);
        cosim_observer_destroy(obs);
        cosim_local_slave_destroy(slave);
        printf("FREED\\n");
        return 0;
    }
""")


def test_libcosim_c_api_host_without_python(libcosim, fmu_path, fmpy_mode3, tmp_path):
    """libcosim's C library in a C program: no Python in the process until the
    FMU brings it, an environment with nothing but PATH (no PYTHON*, no
    LD_PRELOAD): the FMU's bridge finds libpython itself."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        pytest.skip("needs a C compiler")
    lib = Path(importlib.util.find_spec("libcosimpy").submodule_search_locations[0]) / "libcosimc"
    if not (lib / "libcosimc.so").is_file():
        pytest.skip("this libcosimpy has no libcosimc.so")
    (tmp_path / "host.c").write_text(COSIM_C_HOST)
    subprocess.run([cc, "-O1", "-Wall", "-o", str(tmp_path / "host"), str(tmp_path / "host.c"),
                    f"-L{lib}", "-l:libcosimc.so", f"-Wl,-rpath,{lib}"], check=True)
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu_path)).modelVariables}
    run = subprocess.run(
        [str(tmp_path / "host"), str(fmu_path), str(LOAD), *(str(vr[n]) for n in (
            "m", "reps", "t_exhausted", "valid")), str(round(STOP * 1e9)), str(10_000_000)],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
        env={"PATH": os.defpath, "TMPDIR": str(tmp_path)})
    out = run.stdout + run.stderr
    assert run.returncode == 0, out
    assert f"RUN ok=1 reps=10 t_exhausted={fmpy_mode3['t_exhausted']!r} valid=1" in out
    assert "FREED" in out and "error" not in out.lower()


# --- Ecos -----------------------------------------------------------------------------------

def test_ecos_mode3_gives_fmpys_reps_and_exhaustion(ecos, fmu_path, types, fmpy_mode3,
                                                    tmp_path):
    phases = _ok(*_run_driver(ECOS_DRIVER, _spec(
        types, fmu_path, {"m": LOAD}, [{"steps": 4800}], MODE3_OUT), tmp_path))
    assert phases[0]["initialised"] is True
    assert phases[0]["time"] == pytest.approx(STOP, rel=1e-12)
    _assert_mode3(phases[0]["values"]["trunk"], fmpy_mode3)


def test_ecos_mode1_follows_fmpy(ecos, fmu_path, types, fmpy_mode1, tmp_path):
    phases = _ok(*_run_driver(ECOS_DRIVER, _spec(
        types, fmu_path, MODE1, [{"steps": 100}, {"steps": 4700}], MODE1_OUT), tmp_path))
    for phase, t in zip(phases, (1.0, STOP)):
        assert phase["time"] == pytest.approx(t, rel=1e-12)
        _assert_like_fmpy(phase["values"]["trunk"], fmpy_mode1[t])


def test_ecos_takes_one_ulp_above_the_bound_as_the_bound(ecos, fmu_path, types, tmp_path):
    read = ["a_req", "a_peak", "valid"]
    for initial, phases in (
            ({**MODE1, "a": ONE_ULP_ABOVE_1}, [{"steps": 100}]),
            (MODE1, [{"steps": 100}, {"steps": 100, "set": {"trunk": {"a": ONE_ULP_ABOVE_1}}}])):
        result = _ok(*_run_driver(ECOS_DRIVER, _spec(types, fmu_path, initial, phases, read),
                                  tmp_path))
        assert result[-1]["values"]["trunk"] == {"a_req": 1.0, "a_peak": 1.0, "valid": True}


def _real_outputs(fmu_path):
    return [v.name for v in read_model_description(str(fmu_path)).modelVariables
            if v.causality == "output" and v.type == "Real"]


def _assert_invalid(values, real_outputs):
    assert values["valid"] is False and values["reps"] == -1
    assert all(math.isnan(values[name]) for name in real_outputs), values


def test_ecos_ignores_fmi2error_and_valid_tells(ecos, fmu_path, types, tmp_path):
    """Ecos 0.7 ignores every fmi2Error (its init returns true, it goes on
    stepping): the FMU's valid output is false, every Real output NaN and
    reps -1, from the rejected call on, so the run cannot pass for a good one.
    Both for an invalid parameter before initialisation (fit_min = 1.5) and an
    invalid input during the run (a = 1 + 1e-9 from t = 1 s)."""
    real = _real_outputs(fmu_path)
    read = real + ["valid", "reps"]
    code, phases, out = _run_driver(ECOS_DRIVER, _spec(
        types, fmu_path, {"fit_min": 1.5, "m": LOAD}, [{"steps": 100}], read, log="debug"),
        tmp_path)
    assert code == 0 and phases is not None, out
    assert phases[0]["initialised"] is True
    _assert_invalid(phases[0]["values"]["trunk"], real)
    assert BAD_FIT_MIN in out      # Ecos shows FMU messages at its debug level only

    code, phases, out = _run_driver(ECOS_DRIVER, _spec(
        types, fmu_path, MODE1, [{"steps": 100}, {"steps": 100, "set": {"trunk": {"a": TOO_HIGH}}}],
        read, log="debug"), tmp_path)
    assert code == 0 and phases is not None, out
    before, after = (p["values"]["trunk"] for p in phases)
    assert before["valid"] is True and before["reps"] == 0
    assert not any(math.isnan(before[name]) for name in real)
    _assert_invalid(after, real)
    assert BAD_A in out


def test_ecos_command_line_runs_an_ssp_without_python(ecos, fmu_path, fmpy_mode3, tmp_path):
    """Ecos's native command-line tool (shipped in ecospy's wheel, without its
    execute bit) on an SSP with the parameter set m = 39 kg, in an environment
    with nothing but PATH."""
    binary = Path(importlib.util.find_spec("ecospy").submodule_search_locations[0]) \
        / "binaries" / "ecos"
    if not binary.is_file():
        pytest.skip("this ecospy has no ecos command-line binary")
    ecos_cli = tmp_path / "ecos"
    shutil.copy(binary, ecos_cli)
    ecos_cli.chmod(ecos_cli.stat().st_mode | stat.S_IXUSR)
    ssp = _ssp_folder(fmu_path, tmp_path / "lumbar")
    run = subprocess.run([str(ecos_cli), "simulate", "--path", str(ssp), "--stopTime", str(STOP),
                          "--stepSize", "0.01", "--parameterSet", "load", "-l", "warn"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path,
                         env={"PATH": os.defpath, "TMPDIR": str(tmp_path)})
    out = run.stdout + run.stderr
    assert run.returncode == 0, out
    csv_files = list(tmp_path.rglob("*.csv"))
    assert len(csv_files) == 1, out
    lines = csv_files[0].read_text().splitlines()
    header = [h.strip() for h in lines[0].split(",")]
    last = dict(zip(header, (x.strip() for x in lines[-1].split(","))))
    assert float(last["time"]) == pytest.approx(STOP)
    assert int(last["trunk::reps[INT]"]) == 10
    assert last["trunk::valid[BOOL]"] == "1"
    # The CSV has 6 decimals.
    assert float(last["trunk::t_exhausted[REAL]"]) == pytest.approx(
        fmpy_mode3["t_exhausted"], abs=1e-6)
