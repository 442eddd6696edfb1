"""The LumbarExtensor FMU as an FMI 2.0 component, through fmpy.

Model description, error statuses with logged messages, reset, FMU state
round trips, independent instances and clean process exit.
"""

import math
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Error

from fmu_archive import assert_fmpy_validates, model_description, shipped_imports
from nrm.fmi.session import FmuError, FmuSession, FmuValueError

INVERSE = dict(mode=3, m=39.5)

#: This file is about the Python FMU: ``session`` and nrm's own lookup give it.
pytestmark = pytest.mark.usefixtures("python_fmu_kind")


@pytest.fixture(scope="module")
def session(python_session):
    """The Python LumbarExtensor FMU's shared instance."""
    return python_session


# --- model description --------------------------------------------------------

def test_fmpy_validate_reports_no_problems(fmu_path):
    assert_fmpy_validates(fmu_path)


def test_every_variable_has_description_and_unit(fmu_path):
    root, _ = model_description(fmu_path)
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    assert {"N.m", "kg", "s", "rad", "rad/s", "m", "kg.m2", "m/s2", "1"} <= units
    for sv in root.find("ModelVariables"):
        assert sv.get("description"), sv.get("name")
        typed = sv[0]
        if typed.tag == "Real":
            assert typed.get("unit") in units, sv.get("name")
        else:  # FMI 2.0 has no unit attribute on Integer/Boolean: named in the text
            assert "[1]" in sv.get("description"), sv.get("name")


def test_contract_variables_present_with_units(fmu_path):
    root, _ = model_description(fmu_path)
    by_name = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    expected = {
        "parameter": {"mode": None, "M_max": "N.m", "r_L": "m", "fit_min": "1",
                      "T_fat": "s", "T_rec": "s", "T_s": "s", "Theta": "kg.m2",
                      "r_load": "m", "g": "m/s2", "phi0": "rad", "phi_min": "rad",
                      "phi_max": "rad", "A0": "rad", "A1": "rad", "Omega": "rad/s",
                      "l0": "m", "l_opt": "m", "epsilon": "1", "fv_a0": "1",
                      "fv_a1": "1", "fv_a2": "1", "fv_a3": "1", "v_m": "m/s"},
        "input": {"a": "1", "m": "kg", "M_ext": "N.m"},
        "output": {"phi": "rad", "omega": "rad/s", "fit": "1", "M_m": "N.m",
                   "M_meas": "N.m", "a_req": "1", "a_peak": "1", "exhausted": None,
                   "reps": None},
    }
    for causality, variables in expected.items():
        for name, unit in variables.items():
            sv = by_name[name]
            assert sv.get("causality") == causality, name
            if unit is not None:
                assert sv[0].get("unit") == unit, name
    assert by_name["mode"][0].tag == "Integer"
    assert by_name["exhausted"][0].tag == "Boolean"
    assert by_name["reps"][0].tag == "Integer"
    fit_min = by_name["fit_min"][0]
    # fit_min is in the open interval (0, 1): declared as the nearest doubles inside.
    assert (fit_min.get("min"), fit_min.get("max")) == ("5e-324", "0.9999999999999999")


def test_capabilities_structure_and_documentation(fmu_path):
    root, names = model_description(fmu_path)
    cs = root.find("CoSimulation")
    assert cs.get("needsExecutionTool") == "false"
    assert cs.get("canGetAndSetFMUstate") == "true"
    assert cs.get("canSerializeFMUstate") == "true"
    experiment = root.find("DefaultExperiment")
    assert float(experiment.get("stopTime")) > 0
    structure = root.find("ModelStructure")
    variables = list(root.find("ModelVariables"))
    causality = {str(i): sv.get("causality") for i, sv in enumerate(variables, start=1)}
    outputs = [u.get("index") for u in structure.find("Outputs")]
    initial = [u.get("index") for u in structure.find("InitialUnknowns")]
    assert outputs == [i for i, c in causality.items() if c == "output"]
    # Outputs change only in fmi2DoStep: no direct feedthrough from any input,
    # so a master sees no algebraic loop with a trainer FMU (M_ext in, phi out).
    assert all(u.get("dependencies") == "" for u in structure.find("Outputs"))
    assert initial == [i for i, c in causality.items()
                       if c in ("output", "calculatedParameter")]
    assert "documentation/index.html" in names
    assert "documentation/README.md" in names
    text = zipfile.ZipFile(fmu_path).read("documentation/README.md").decode()
    for topic in ("## Equations", "## Modes", "## Sign conventions", "libpython"):
        assert topic in text
    # The model's Python sources are inside the FMU: a partner needs no nrm code.
    for module in ("nrm_lumbar_extensor.py", "nrm_lumbar_model.py", "nrm_lumbar_states.py",
                   "nrm_lumbar_physics.py"):
        assert f"resources/{module}" in names


def test_fmu_sources_use_only_the_standard_library(fmu_path):
    """Every import in the FMU's Python (parsed, so docstrings do not count)
    is the standard library, pythonfmu (shipped inside) or the FMU's own."""
    import sys
    own = {"pythonfmu", "nrm_fmi_common", "nrm_fmi_slave", "nrm_limits", "nrm_lumbar_model",
           "nrm_lumbar_states", "nrm_lumbar_physics"}
    imports = shipped_imports(fmu_path)
    assert len(imports) >= 4
    for name, roots in imports.items():
        for root in roots:
            assert root in own or root in sys.stdlib_module_names, (name, root)


# --- invalid values: fmi2Error with a message naming the variable --------------

@pytest.mark.parametrize("name, value, allowed", [
    ("fit_min", 0.0, "(0, 1)"),
    ("fit_min", 1.0, "(0, 1)"),
    ("fit_min", 1.5, "(0, 1)"),
    ("fit_min", -0.2, "(0, 1)"),
    ("T_fat", 0.0, "[0.01, 100000] s"),
    ("T_fat", -3.0, "[0.01, 100000] s"),
    ("T_fat", 1e-300, "T_fat = 1e-300 s"),
    ("T_rec", 0.005, "0 or [0.01, 1e+06] s"),
    ("T_rec", -1.0, "0 or [0.01, 1e+06] s"),
    ("Theta", 1e-3, "0 or [0.01, 500] kg.m2"),
    ("a", 1.0 + 1e-9, "a = 1.000000001 is out of range"),
    ("M_max", float("nan"), "[1, 5000]"),
    ("mode", 0, "1 (dynamic), 2 (isometric MVC) or 3 (inverse)"),
    ("mode", 4, "1 (dynamic), 2 (isometric MVC) or 3 (inverse)"),
    ("a", 1.2, "[0, 1]"),
    ("a", -0.1, "[0, 1]"),
    ("m", -1.0, "[0, 1000]"),
    ("M_ext", float("inf"), "[-100000, 100000]"),
])
def test_invalid_value_gets_fmi2error_and_message(session, name, value, allowed):
    with pytest.raises(FmuValueError) as err:
        session.start({name: value})
    assert err.value.status == fmi2Error
    message = str(err.value)
    assert name in message and allowed in message
    # The rejected value is not stored: the instance is still usable after reset.
    out = session.final({"mode": 2}, 1.0, ["M_meas"], inputs={"a": 1.0})
    assert np.isfinite(out["M_meas"]) and out["M_meas"] > 0


def test_invalid_input_during_simulation_poisons_the_run(session):
    """A rejected input is an error no engine can swallow: valid turns false,
    the Real outputs turn NaN and every later step fails, until reset."""
    session.start(INVERSE)
    session.step(1.0)
    assert session.get(["valid"])["valid"] is True
    for name, value in (("a", 2.0), ("m", -5.0), ("a", float("nan"))):
        with pytest.raises(FmuValueError) as err:
            session.set({name: value})
        assert err.value.status == fmi2Error and name in str(err.value)
    out = session.get(["valid", "fit", "a_req", "phi", "reps"])
    assert out["valid"] is False
    assert all(math.isnan(out[n]) for n in ("fit", "a_req", "phi"))
    assert out["reps"] == -1
    with pytest.raises(FmuError, match="error state since an earlier call was rejected"):
        session.step(1.0)
    # Still in error: the first message is kept and steps keep failing.
    with pytest.raises(FmuError, match="a = 2.0 is out of range"):
        session._call("fmi2DoStep", session._fmu.doStep, session.time, 1.0)
    # fmi2Reset (start() resets) makes it valid again.
    session.start(INVERSE)
    session.step(1.0)
    assert session.get(["valid"])["valid"] is True and math.isfinite(session.get(["fit"])["fit"])


def test_rejected_parameter_makes_initialization_fail(session):
    """An engine that ignores the fmi2Error of a set call must not get a run
    with the default value instead: fmi2ExitInitializationMode fails too."""
    session.start({})           # reset; fresh instance
    session._call("fmi2Reset", session._fmu.reset)
    session._call("fmi2SetupExperiment", session._fmu.setupExperiment, None, 0.0)
    session._call("fmi2EnterInitializationMode", session._fmu.enterInitializationMode)
    with pytest.raises(FmuValueError):
        session.set({"fit_min": 1.5})
    with pytest.raises(FmuError, match="an earlier call was rejected.*fit_min = 1.5"):
        session._call("fmi2ExitInitializationMode", session._fmu.exitInitializationMode)
    assert session.get(["valid"])["valid"] is False


def test_values_within_a_few_ulps_of_a_bound_are_clamped(session):
    """A controller's 1 + 1 ulp is an activation of 1, not an error."""
    one_up = math.nextafter(1.0, 2.0)
    session.start({"mode": 1}, {"a": one_up, "m": 0.0})
    assert session.get(["a"])["a"] == 1.0
    session.set({"a": -1e-16})          # 0.3 - 3 * 0.1 and the like
    assert session.get(["a"])["a"] == 0.0
    session.step(0.1)
    assert session.get(["valid"])["valid"] is True


def test_parameters_are_fixed_after_initialization(session):
    session.start(INVERSE)
    with pytest.raises(FmuValueError, match="M_max is fixed after initialization"):
        session.set({"M_max": 100.0})


@pytest.mark.parametrize("values, text", [
    ({"phi_min": 0.5, "phi_max": 0.4}, "phi_min = 0.5 rad must be below phi_max"),
    ({"phi0": 0.9}, "phi0 = 0.9 rad is outside the end stops"),
    ({"mode": 3, "A0": 0.5}, "leaves the end stops"),
])
def test_inconsistent_parameters_rejected_at_initialization(session, values, text):
    with pytest.raises(FmuError) as err:
        session.start(values)
    assert err.value.status == fmi2Error
    assert text in str(err.value)
    with pytest.raises(FmuError, match="not initialized"):
        session.step(0.1)


def test_error_messages_are_logged_without_debug_logging(session):
    session.start({})
    first = len(session.messages)
    with pytest.raises(FmuValueError):
        session.set({"m": -1.0})
    status, category, message = session.messages[first]
    assert status == fmi2Error and category == "logStatusError"
    assert message == "invalid value: m = -1.0 kg is out of range; allowed: [0, 1000] kg"


def test_step_time_mismatch_is_an_error(session):
    session.start(INVERSE)
    with pytest.raises(FmuError, match="does not match the FMU time"):
        session._call("fmi2DoStep", session._fmu.doStep, 5.0, 0.1)
    # The error sticks, as documented: the right time does not revive it.
    with pytest.raises(FmuError, match="error state since an earlier call was rejected"):
        session._call("fmi2DoStep", session._fmu.doStep, 0.0, 0.1)
    assert session.get(["valid"])["valid"] is False


# --- reset, state, instances ----------------------------------------------------

NAMES = ["fit", "a_req", "a_peak", "M_meas", "phi", "reps"]


def _run(session, params, steps, h=0.25):
    session.start(params)
    rows = []
    for _ in range(steps):
        session.step(h)
        rows.append(session.get(NAMES))
    return rows


@pytest.mark.parametrize("mode", [1, 2, 3])
def test_reset_reproduces_a_run_exactly(session, mode):
    params = {"mode": mode, "m": 20.0, "a": 0.6 if mode != 3 else 0.0}
    first = _run(session, params, 40)
    second = _run(session, params, 40)
    assert first == second


@pytest.mark.parametrize("mode", [1, 2, 3])
def test_get_set_state_round_trip(session, mode):
    params = {"mode": mode, "m": 20.0, "a": 0.6 if mode != 3 else 0.0}
    session.start(params)
    for _ in range(20):
        session.step(0.25)
    state = session.get_state()
    t_saved = session.time
    later = []
    for _ in range(20):
        session.step(0.25)
        later.append(session.get(NAMES))
    session.set_state(state)
    session.time = t_saved
    again = []
    for _ in range(20):
        session.step(0.25)
        again.append(session.get(NAMES))
    assert later == again
    # Serialized and restored through bytes, the same.
    data = session.serialize_state(state)
    assert isinstance(data, bytes) and len(data) > 100
    restored = session.deserialize_state(data)
    session.set_state(restored)
    session.time = t_saved
    session.step(5.0)  # one step where the original run took 20
    restored_row = session.get(NAMES)
    for name in NAMES:
        assert restored_row[name] == pytest.approx(later[-1][name], rel=1e-12), name
    session.free_state(state)


def test_restoring_a_state_recovers_from_an_error(session):
    """FMI 2.0, section 2.1.3: after fmi2Error a master may go back to a
    state saved earlier. A state saved while valid makes the instance valid
    again and the run goes on exactly as from the save; a state saved while
    invalid stays invalid (steps fail until fmi2Reset or a valid state)."""
    session.start(INVERSE)
    session.step(2.0)
    state = session.get_state()
    expected = session.get(NAMES + ["valid"])
    session.step(1.0)
    later = session.get(NAMES)
    with pytest.raises(FmuValueError):
        session.set({"m": -1.0})
    bad_state = session.get_state()
    with pytest.raises(FmuError, match="error state"):
        session.step(1.0)
    session.set_state(state)                 # recovery
    assert session.get(NAMES + ["valid"]) == expected
    session.time = 2.0
    session.step(1.0)
    assert session.get(NAMES) == later
    session.set_state(bad_state)             # saved while invalid: invalid again
    out = session.get(NAMES + ["valid"])
    assert out["valid"] is False and math.isnan(out["fit"]) and out["reps"] == -1
    with pytest.raises(FmuError, match="error state"):
        session.step(1.0)
    session.set_state(state)
    assert session.get(["valid"])["valid"] is True
    session.free_state(state)
    session.free_state(bad_state)


def test_every_real_output_is_nan_while_invalid(fmu_path, session):
    root, _ = model_description(fmu_path)
    reals = [sv.get("name") for sv in root.find("ModelVariables")
             if sv.get("causality") == "output" and sv[0].tag == "Real"]
    session.start(INVERSE)
    session.step(1.0)
    with pytest.raises(FmuValueError):
        session.set({"a": 1.5})
    out = session.get(reals)
    assert len(reals) >= 13 and all(math.isnan(out[n]) for n in reals), out


def test_unknown_value_reference_is_named_and_reads_nan(session):
    session.start(INVERSE)
    with pytest.raises(FmuError, match="valueReference 9999 is not a variable"):
        session._call("fmi2GetReal", session._fmu.getReal, [0, 9999])


def test_step_after_terminate_is_an_error(session):
    session.start(INVERSE)
    session._call("fmi2Terminate", session._fmu.terminate)
    with pytest.raises(FmuError, match="terminated"):
        session.step(1.0)


def test_negative_start_time_is_refused(session):
    """t_exhausted = -1 means "not exhausted": a run never starts before 0."""
    with pytest.raises(FmuError, match="startTime = -1.0 s is not allowed"):
        session.start(INVERSE, start_time=-1.0)


def test_corrupt_serialized_state_is_an_error(session):
    """Refused at fmi2DeSerializeFMUstate already, and the run goes on."""
    session.start(INVERSE)
    with pytest.raises(FmuError, match="not a serialized state of an nrm FMU"):
        session.deserialize_state(b"not a state")
    assert session.get(["valid"])["valid"] is True
    session.step(1.0)


def test_two_instances_are_independent(fmu_path, session):
    other = FmuSession(fmu_path, instance_name="second")
    try:
        session.start({"mode": 3, "m": 39.0})
        other.start({"mode": 3, "m": 40.0})
        for _ in range(10):
            session.step(4.8)
            other.step(4.8)
        mine = session.get(["reps", "t_exhausted"])
        theirs = other.get(["reps", "t_exhausted"])
        assert mine["reps"] == 10 and theirs["reps"] == 7
        # Interleaving did not disturb either: compare with lone runs.
        assert session.final({"mode": 3, "m": 40.0}, 48.0, ["t_exhausted"])["t_exhausted"] \
            == theirs["t_exhausted"]
    finally:
        other.close()


# --- process exit ------------------------------------------------------------------

def test_exit_codes_stay_right_over_many_runs(fmu_path, tmp_path):
    """Load the FMU once, use it, exit: every run must exit 0 (or the code asked)."""
    script = tmp_path / "use_fmu.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        from nrm.fmi.session import FmuSession
        s = FmuSession({str(fmu_path)!r})
        out = s.final({{"mode": 3, "m": 39.0}}, 48.0, ["reps"])
        assert out["reps"] == 10
        s2 = FmuSession({str(fmu_path)!r}, instance_name="held")
        s2.start({{"mode": 2}})
        s2.step(1.0)
        sys.exit(int(sys.argv[1]))
    """))
    codes = []
    for i in range(16):
        wanted = 3 if i % 4 == 3 else 0
        run = subprocess.run([sys.executable, str(script), str(wanted)],
                             capture_output=True, text=True, timeout=120)
        codes.append((run.returncode, wanted, run.stderr[-300:]))
    assert all(code == wanted for code, wanted, _ in codes), codes


def test_declared_bounds_are_exactly_the_accepted_values(fmu_path, session):
    """FMI bounds are inclusive: every declared min and max is accepted by a
    set call, and the next double beyond it is rejected (open bounds are
    declared as the nearest allowed double)."""
    root, _ = model_description(fmu_path)
    checked = 0
    for sv in root.find("ModelVariables"):
        typed = sv[0]
        if typed.tag != "Real" or sv.get("causality") not in ("parameter", "input"):
            continue
        for attr, outward in (("min", -math.inf), ("max", math.inf)):
            if typed.get(attr) is None:
                continue
            bound = float(typed.get(attr))
            session._call("fmi2Reset", session._fmu.reset)
            session._call("fmi2EnterInitializationMode", session._fmu.enterInitializationMode)
            session.set({sv.get("name"): bound})          # accepted
            # Past the clamp of 4 ulps of max(1, |bound|) at closed bounds.
            beyond = bound + math.copysign(8 * math.ulp(max(1.0, abs(bound))), outward)
            with pytest.raises(FmuValueError):
                session.set({sv.get("name"): beyond})
            checked += 1
    assert checked > 40
