"""The ActivationController FMU through fmpy, against references written again here.

References: the reference motion and the control law from the formulas,
eq. (6) in closed form or integrated numerically (scipy's DOP853) for the
activation held over each communication step, and the end of the set by
brentq on the numerical solution; none of it uses the FMU's code.
"""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Error
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from nrm.experiments.cosim import System
from nrm.experiments.virtual_test import CONNECTIONS
from fmu_archive import assert_fmpy_validates, model_description
from nrm.fmi.session import FmuError, FmuSession, FmuValueError

# The controller's defaults: person 2 of the paper, Table 2.
M_MAX, FIT_MIN, T_FAT, T_REC = 119.82, 0.58, 6.99, 69.9
THETA, FL, FV, G = 0.26 * 60 * 0.68 ** 2, 1.0, 0.9, 9.81
DEG = math.pi / 180
A1, OMEGA = 20 * DEG, math.pi / 2
R_LOAD = 0.22 * 0.68
PERIOD = 2 * math.pi / OMEGA
TOL = 5 * DEG
GAIN = M_MAX * FL * FV
REAL_OUTPUTS = ["a", "a_ff", "a_ff_peak", "phi_ref", "omega_ref", "alpha_ref", "fit_est",
                "t_over"]
STATUS = ["a", "a_ff", "fit_est", "reps", "set_over", "stop_cause", "t_over"]
CONTRACT = {
    "parameter": {"A0": ("rad", 0.0), "A1": ("rad", A1), "Omega": ("rad/s", OMEGA),
                  "M_max": ("N.m", M_MAX), "fit_min": ("1", FIT_MIN), "T_fat": ("s", T_FAT),
                  "T_rec": ("s", 0.0), "Theta": ("kg.m2", THETA), "fl_bar": ("1", 1.0),
                  "fv_bar": ("1", 0.9), "omega_n": ("rad/s", 6.0), "zeta": ("1", 1.0),
                  "stop": (None, 1), "rom_tolerance": ("rad", TOL)},
    "input": {"phi": ("rad", 0.0), "omega": ("rad/s", 0.0), "M_resist": ("N.m", 0.0)},
    "calculatedParameter": {"T_rec_eff": ("s", None)},     # T_rec = 0: 10 T_fat
    "output": {"a": "1", "a_ff": "1", "a_ff_peak": "1", "phi_ref": "rad",
               "omega_ref": "rad/s", "alpha_ref": "rad/s2", "fit_est": "1", "reps": None,
               "set_over": None, "stop_cause": None, "t_over": "s", "valid": None},
}
# The measured motion acts through fmi2DoStep only (no master's order
# changes the result); the load moment at once.
STATUS_DEPS = {"M_resist"}
DEPENDENCIES = {"a": {"M_resist"}, "a_ff": {"M_resist"},
                "a_ff_peak": {"M_resist"}, "phi_ref": set(), "omega_ref": set(),
                "alpha_ref": set(), "fit_est": set(), "reps": STATUS_DEPS,
                "set_over": STATUS_DEPS, "stop_cause": STATUS_DEPS, "t_over": STATUS_DEPS,
                "valid": set()}
FF = {"omega_n": 0.0}           # feed-forward only


@pytest.fixture(scope="module")
def ctrl(controller_path):
    s = FmuSession(controller_path, instance_name="controller-tests")
    yield s
    s.close()


def load(m):
    """The paper's load moment r_load m g [N.m]."""
    return R_LOAD * m * G


def F(t, M, A0=0.0, A1=A1, Omega=OMEGA):
    """a_ff times fit along the reference, eq. (16)."""
    return (THETA * (-A1 * Omega ** 2 * np.sin(Omega * t)) + M) / GAIN


def held_fit(fit0, a, t0, h):
    """Eq. (6) with a held over [t0, t0 + h], numerically (dense)."""
    return solve_ivp(lambda t, y: [(FIT_MIN - y[0]) * a / T_FAT + (1 - y[0]) * (1 - a) / T_REC],
                     (t0, t0 + h), [fit0], method="DOP853", rtol=1e-12, atol=1e-15,
                     dense_output=True).sol


def feed_forward_reference(M, h, t_end):
    """Feed-forward only, M_resist = M held: (times, a, a_ff, fit, t_over)."""
    n = int(round(t_end / h))
    fit, t_over = 1.0, None
    rows = []
    for k in range(n + 1):
        t = k * h
        a_ff = F(t, M) / fit
        if t_over is None and a_ff >= 1:
            t_over = t
        a = 0.0 if t_over is not None else min(max(a_ff, 0.0), 1.0)
        rows.append((t, a, a_ff, fit))
        if k == n:
            break
        sol = held_fit(fit, a, t, h)
        if t_over is None:
            ts = np.linspace(t, t + h, 401)
            g = F(ts, M) - sol(ts)[0]
            hit = np.nonzero(g >= 0)[0]
            if len(hit):
                i = hit[0]
                t_over = t if i == 0 else brentq(lambda x: F(x, M) - sol(x)[0],
                                                 ts[i - 1], ts[i], xtol=1e-14)
        fit = sol(t + h)[0]
    arr = np.array(rows)
    return arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], t_over


def run(ctrl, parameters, steps, inputs=None, start_time=0.0, names=STATUS):
    """Start (with ``inputs(0)`` set in initialization mode, as a master
    hands over connected values), then for each step size set
    ``inputs(t_local)`` (if given), read ``names`` and step. Returns a list
    of dicts (with ``time``), one per communication point including the last."""
    first = inputs(0.0) if inputs is not None else None
    ctrl.start(parameters, inputs=first, start_time=start_time)
    rows = []
    for i, h in enumerate(list(steps) + [None]):
        if inputs is not None and i > 0:
            ctrl.set(inputs(ctrl.time - start_time))
        row = ctrl.get(names)
        row["time"] = ctrl.time
        rows.append(row)
        if h is not None:
            ctrl.step(h)
    return rows


# --- model description ----------------------------------------------------------

def test_fmpy_validate_reports_no_problems(controller_path):
    assert_fmpy_validates(controller_path)


def test_variables_units_defaults_and_documentation(controller_path):
    root, names = model_description(controller_path)
    assert root.find("CoSimulation").get("modelIdentifier") == "ActivationController"
    assert "documentation/index.html" in names and "documentation/reference.csv" in names
    assert "resources/nrm_lumbar_physics.py" in names
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    by_name = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    for sv in by_name.values():
        assert sv.get("description"), sv.get("name")
        if sv[0].tag == "Real":
            assert sv[0].get("unit") in units, sv.get("name")
        else:
            assert "[1]" in sv.get("description"), sv.get("name")
    assert set(by_name) == {n for group in CONTRACT.values() for n in group}
    for causality, group in CONTRACT.items():
        for name, spec in group.items():
            sv = by_name[name]
            assert sv.get("causality") == causality, name
            unit = spec if causality == "output" else spec[0]
            if unit is not None:
                assert sv[0].get("unit") == unit, name
            if causality != "output" and spec[1] is not None:
                assert float(sv[0].get("start")) == spec[1], name


def test_dependencies_exactly_as_declared(controller_path):
    root, _ = model_description(controller_path)
    name_of = {str(i): sv.get("name")
               for i, sv in enumerate(root.find("ModelVariables"), start=1)}
    declared = {}
    for unknown in root.find("ModelStructure").find("Outputs"):
        deps = unknown.get("dependencies")
        assert deps is not None
        declared[name_of[unknown.get("index")]] = {name_of[d] for d in deps.split()}
    assert declared == DEPENDENCIES


# --- errors -------------------------------------------------------------------

@pytest.mark.parametrize("name, value, text", [
    ("stop", 3, "stop = 3 is unknown; allowed: 1 (saturation) or 2 (rom)"),
    ("stop", 0, "stop = 0 is unknown; allowed: 1 (saturation) or 2 (rom)"),
    ("Omega", 0.0, "Omega = 0.0 rad/s is out of range; allowed: [0.01, 50] rad/s"),
    ("fit_min", 1.0, "fit_min = 1.0 is out of range; allowed: (0, 1)"),
    ("M_max", -5.0, "M_max = -5.0 N.m is out of range; allowed: [1, 5000] N.m"),
    ("Theta", 0.001, "Theta = 0.001 kg.m2 is out of range; allowed: [0.01, 500] kg.m2"),
    ("omega_n", -1.0, "omega_n = -1.0 rad/s is out of range; allowed: [0, 1000] rad/s"),
    ("rom_tolerance", 3.5, "rom_tolerance = 3.5 rad is out of range; allowed: [0, 3.14159] rad"),
    ("T_fat", float("nan"), "T_fat = nan is not a finite number; allowed: [0.01, 100000] s"),
    ("M_resist", float("inf"), "M_resist = inf is not a finite number"),
    ("phi", -4.0, "phi = -4.0 rad is out of range; allowed: [-3.14159, 3.14159] rad"),
    ("omega", 1e3, "omega = 1000.0 rad/s is out of range; allowed: [-100, 100] rad/s"),
])
def test_bad_value_is_an_fmi2error_naming_it(ctrl, name, value, text):
    with pytest.raises(FmuValueError) as err:
        ctrl.start({name: value})
    assert err.value.status == fmi2Error
    assert text in str(err.value)
    ctrl.start({})
    assert ctrl.get(["valid"])["valid"] is True


def test_rejected_input_poisons_the_run(ctrl):
    ctrl.start({}, {"M_resist": load(39.0)})
    ctrl.step(0.5)
    with pytest.raises(FmuValueError) as err:
        ctrl.set({"M_resist": float("nan")})
    assert err.value.status == fmi2Error and "M_resist = nan" in str(err.value)
    out = ctrl.get(REAL_OUTPUTS + ["valid", "reps", "stop_cause"])
    assert out["valid"] is False
    assert all(math.isnan(out[n]) for n in REAL_OUTPUTS)
    assert out["reps"] == -1 and out["stop_cause"] == -1
    with pytest.raises(FmuError, match="error state since an earlier call was rejected"):
        ctrl.step(0.5)
    ctrl.start({})
    assert ctrl.get(["valid"])["valid"] is True


# --- reference and control law ----------------------------------------------------

@pytest.mark.parametrize("start_time", [0.0, 7.3])
def test_reference_motion_is_exact(ctrl, start_time):
    A0, A1_, Om = 0.05, 0.3, 1.2
    steps = [0.01] * 50 + [0.37, 1.0, 0.123] * 5
    rows = run(ctrl, {"A0": A0, "A1": A1_, "Omega": Om}, steps, start_time=start_time,
               names=["phi_ref", "omega_ref", "alpha_ref"])
    # The FMU counts its own local time from the start (sums of the steps),
    # the host's clock minus the start agrees to rounding.
    for row in rows:
        t = row["time"] - start_time
        assert row["phi_ref"] == pytest.approx(A0 + A1_ * math.sin(Om * t), abs=1e-13)
        assert row["omega_ref"] == pytest.approx(A1_ * Om * math.cos(Om * t), abs=1e-13)
        assert row["alpha_ref"] == pytest.approx(-A1_ * Om * Om * math.sin(Om * t), abs=1e-13)


def _predicted_command(t, h, phi, omega, M, a_held, fit0, fit1, wn=6.0, zeta=1.0,
                       theta=THETA, gain=GAIN):
    """The control law at t + h for the motion measured at t, carried to
    t + h by the nominal model with ``a_held`` (fitness ``fit0`` over the
    step): a_ff(t + h) + Theta (wn^2 e + 2 zeta wn e') / D (unclipped)."""
    alpha = (gain * fit0 * a_held - M) / theta
    phi_p = phi + omega * h + 0.5 * alpha * h * h
    omega_p = omega + alpha * h
    u = t + h
    pr, orr = A1 * math.sin(OMEGA * u), A1 * OMEGA * math.cos(OMEGA * u)
    ar = -A1 * OMEGA ** 2 * math.sin(OMEGA * u)
    a_ff = (theta * ar + M) / (gain * fit1)
    return a_ff, a_ff + theta * (wn * wn * (pr - phi_p) + 2 * zeta * wn * (orr - omega_p)) \
        / (gain * fit1)


def test_activation_is_the_control_law_on_the_motion_predicted_one_step(ctrl):
    """a at t + h is the control law for the phi, omega measured at t
    (held over the step), carried to t + h by the nominal model with the
    held a; setting phi or omega at a communication point does not change
    the outputs there (no feedthrough: every master gets the same a),
    setting M_resist does (a_ff at once)."""
    # stop = rom with an unlimited tolerance: no input below ends the set.
    params = {"omega_n": 4.0, "zeta": 0.7, "Theta": 6.5, "M_max": 150.0, "stop": 2,
              "rom_tolerance": math.pi}
    gain = 150.0 * FL * FV
    ctrl.start(params)
    for _ in range(13):
        ctrl.step(0.1)       # fit_est < 1 by now
    h = 0.1
    t = 1.3
    for phi, omega, M in [(0.0, 0.0, 0.0), (0.3, 0.1, 50.0), (0.1, 0.3, 60.0),
                          (0.5, 0.5, 10.0), (-0.4, -0.2, 80.0), (0.2, 0.2, -30.0)]:
        before = ctrl.get(["a", "a_ff", "fit_est"])
        ctrl.set({"phi": phi, "omega": omega})
        assert ctrl.get(["a", "a_ff", "fit_est"]) == before       # no feedthrough
        ctrl.set({"M_resist": M})
        held = ctrl.get(["a", "fit_est"])
        ctrl.step(h)
        out = ctrl.get(["a", "a_ff", "fit_est"])
        assert out["fit_est"] < 1.0
        a_ff, command = _predicted_command(t, h, phi, omega, M, held["a"], held["fit_est"],
                                           out["fit_est"], wn=4.0, zeta=0.7, theta=6.5,
                                           gain=gain)
        assert out["a_ff"] == pytest.approx(a_ff, rel=1e-13, abs=1e-15)
        assert out["a"] == pytest.approx(min(max(command, 0.0), 1.0), rel=1e-12, abs=1e-14)
        assert 0.0 <= out["a"] <= 1.0
        t += h


def test_before_the_first_step_a_follows_m_resist_only(ctrl):
    """Between fmi2ExitInitializationMode and the first fmi2DoStep, a
    depends on M_resist only, as declared: the PD term is frozen from the
    motion the initialization set (phi, omega set afterwards change a only
    from the next step on), M_resist acts at once."""
    params = {"omega_n": 4.0, "zeta": 0.7, "Theta": 6.5, "M_max": 150.0}
    ctrl.start(params, inputs={"M_resist": 30.0})
    first = ctrl.get(["a", "a_ff"])
    assert 0.0 < first["a"] < 1.0
    ctrl.set({"phi": -0.2, "omega": -0.3})
    assert ctrl.get(["a", "a_ff"]) == first                 # no feedthrough
    ctrl.set({"M_resist": 40.0})
    moved = ctrl.get(["a", "a_ff"])
    assert moved["a_ff"] > first["a_ff"] and moved["a"] > first["a"]
    # The frozen PD term is that of the initialization's motion (phi = omega
    # = 0 at t = 0, where the reference is at phi_ref = 0, omega_ref = A1 Omega).
    pd = 6.5 * (2 * 0.7 * 4.0 * A1 * OMEGA) / (150.0 * FL * FV)
    assert moved["a"] == pytest.approx(min(moved["a_ff"] + pd, 1.0), rel=1e-12)


def test_outputs_in_initialization_mode_are_those_of_the_start(ctrl):
    """In initialization mode the outputs are those the values set so far
    give at the start (so a master can exchange connected values there),
    and they follow each set; a rejected value makes them invalid."""
    params = {"omega_n": 4.0, "zeta": 0.7, "Theta": 6.5, "M_max": 150.0}
    ctrl.enter_initialization(params, inputs={"M_resist": 30.0})
    early = ctrl.get(["a", "a_ff", "valid"])
    ctrl.set({"M_resist": 40.0})
    later = ctrl.get(["a", "a_ff"])
    assert later["a_ff"] > early["a_ff"] and early["valid"] is True
    ctrl.exit_initialization()
    assert ctrl.get(["a", "a_ff"]) == later
    ctrl.enter_initialization(params, inputs={"M_resist": 30.0})
    assert ctrl.get(["a", "a_ff", "valid"]) == early
    with pytest.raises(ValueError, match="M_resist"):
        ctrl.set({"M_resist": float("nan")})
    out = ctrl.get(["a", "valid"])
    assert out["valid"] is False and math.isnan(out["a"])


def test_saturation_stop_when_the_unclipped_command_reaches_1(ctrl):
    """stop = saturation: the set is also over at a communication point
    where a_ff + a_fb (from the motion measured one step before, predicted)
    reaches 1, with a_ff itself below 1; a = 0 there."""
    ctrl.start({"Theta": 6.5})
    for _ in range(13):
        ctrl.step(0.1)
    t, h = 1.3, 0.1
    M = 50.0
    u = t + h
    pr, orr = A1 * math.sin(OMEGA * u), A1 * OMEGA * math.cos(OMEGA * u)
    ctrl.set({"M_resist": M})
    held = ctrl.get(["a", "fit_est"])
    state = ctrl.get_state()
    # fit_est at t + h for the held a (eq. 6, exact exponential).
    k = held["a"] / T_FAT + (1 - held["a"]) / T_REC
    f_inf = (held["a"] * FIT_MIN / T_FAT + (1 - held["a"]) / T_REC) / k
    fit1 = f_inf + (held["fit_est"] - f_inf) * math.exp(-k * h)
    # The measured omega on the reference, phi below it by just enough for a
    # predicted command of 0.999, then 1.001.
    base = dict(phi=pr, omega=orr)
    a_ff, c0 = _predicted_command(t, h, base["phi"], base["omega"], M, held["a"],
                                  held["fit_est"], fit1, theta=6.5)
    for target, over in [(0.999, False), (1.001, True)]:
        ctrl.set_state(state)
        ctrl.time = t
        dphi = (target - c0) * GAIN * fit1 / (6.5 * 36.0)
        ctrl.set({"phi": base["phi"] - dphi, "omega": base["omega"], "M_resist": M})
        ctrl.step(h)
        out = ctrl.get(STATUS)
        assert out["fit_est"] == pytest.approx(fit1, rel=1e-13)
        assert out["a_ff"] == pytest.approx(a_ff, rel=1e-12) and a_ff < 0.9
        assert out["set_over"] is over, target
        if over:
            assert out["stop_cause"] == 1 and out["a"] == 0.0
            assert out["t_over"] == pytest.approx(u, abs=1e-12)
        else:
            assert out["a"] == pytest.approx(target, rel=1e-9)
    ctrl.free_state(state)


# --- the nominal fitness ------------------------------------------------------------

def test_fit_est_is_eq6_in_closed_form_for_full_and_no_activation(ctrl):
    """The trunk far below the reference and sinking fast: a = 1 (fatigue to
    fit_min with T_fat); far above and rising: a = 0 (recovery to 1 with T_rec). Exact exponentials. The
    trunk measured above at 4.5 s switches the command at the next point, 5 s."""
    steps = [0.01] * 100 + [0.5] * 8 + [1.0] * 10 + [0.01] * 50
    t_switch = 5.0
    # stop = rom with an unlimited tolerance (saturation would end the set).
    rows = run(ctrl, {"stop": 2, "rom_tolerance": math.pi}, steps, names=["a", "fit_est"],
               inputs=lambda t: {"phi": -2.5, "omega": -50.0} if t < t_switch - 0.5 - 1e-9
               else {"phi": 3.0, "omega": 50.0})
    fit_switch = None
    for row in rows:
        t = row["time"]
        if t <= t_switch + 1e-9:
            expect = FIT_MIN + (1 - FIT_MIN) * math.exp(-t / T_FAT)
            if abs(t - t_switch) < 1e-9:
                fit_switch = row["fit_est"]
            else:
                assert row["a"] == 1.0
        else:
            assert row["a"] == 0.0
            expect = 1 - (1 - fit_switch) * math.exp(-(t - t_switch) / T_REC)
        assert row["fit_est"] == pytest.approx(expect, rel=1e-13), t
    assert fit_switch == pytest.approx(FIT_MIN + (1 - FIT_MIN) * math.exp(-5 / T_FAT),
                                       rel=1e-13)


def test_fit_est_integrates_eq6_with_the_held_output(ctrl):
    """Arbitrary measured motion: fit_est equals eq. (6) integrated
    numerically with each communicated a held over its step."""
    rng = np.random.default_rng(7)
    steps = list(rng.uniform(0.005, 0.4, 80))
    samples = iter(rng.uniform(-0.5, 0.5, (len(steps) + 1, 2)))
    rows = run(ctrl, {"stop": 2, "rom_tolerance": math.pi}, steps, names=["a", "fit_est"],
               inputs=lambda t: dict(zip(("phi", "omega"), next(samples)),
                                     M_resist=load(35.0)))
    a_values = [r["a"] for r in rows]
    assert 0.0 in a_values and 1.0 in a_values and len(set(a_values)) > 20
    fit, t = 1.0, 0.0
    for row, h, nxt in zip(rows, steps, rows[1:]):
        fit = held_fit(fit, row["a"], t, h)(t + h)[0]
        t += h
        assert nxt["fit_est"] == pytest.approx(fit, rel=1e-10)


# --- saturation ------------------------------------------------------------------

@pytest.mark.parametrize("m, h, t_end", [(39.5, 0.01, 40.0), (41.0, 0.25, 30.0),
                                         (39.0, 1.3, 52.0)])
def test_saturation_stop_at_the_first_time_a_ff_reaches_1(ctrl, m, h, t_end):
    """Feed-forward only with M_resist held: the set ends at the first root
    of a_ff(t) = 1, between communication points; a = 0 from then on."""
    times, a_ref, aff_ref, fit_ref, t_over = feed_forward_reference(load(m), h, t_end)
    assert t_over is not None
    n = len(times) - 1
    rows = run(ctrl, FF, [h] * n, inputs=lambda t: {"M_resist": load(m)})
    after = np.nonzero(times > t_over)[0][0]
    for i, row in enumerate(rows):
        assert row["fit_est"] == pytest.approx(fit_ref[i], rel=1e-10)
        assert row["a_ff"] == pytest.approx(aff_ref[i], rel=1e-10)
        if i < after:
            assert row["set_over"] is False and row["stop_cause"] == 0
            assert row["t_over"] == -1.0
            assert row["a"] == pytest.approx(min(aff_ref[i], 1.0), rel=1e-10)
        else:
            assert row["set_over"] is True and row["stop_cause"] == 1
            assert row["t_over"] == pytest.approx(t_over, abs=1e-9)
            assert row["a"] == 0.0
            assert row["reps"] == math.floor(t_over / PERIOD)
    if h == 1.3:
        # The peak lies between two communication points, both below 1.
        assert aff_ref[after - 1] < 1 and aff_ref[after] < 1


def test_a_ff_peak_between_communication_points(ctrl):
    """The running peak of a_ff includes the maxima inside a step: with a
    4 s step the samples sit where the sine is 0, the peak where it is -1."""
    M = load(30.0)
    rows = run(ctrl, FF, [4.0] * 3, inputs=lambda t: {"M_resist": M},
               names=["a_ff", "a_ff_peak", "fit_est"])
    samples = max(r["a_ff"] for r in rows)
    peak = rows[-1]["a_ff_peak"]
    assert peak > samples + 0.05
    # Independent: a held a on each step, maximize F/fit on a fine grid.
    fit, best = 1.0, 0.0
    for k in range(3):
        a = min(max(F(4.0 * k, M) / fit, 0.0), 1.0)
        sol = held_fit(fit, a, 4.0 * k, 4.0)
        ts = np.linspace(4.0 * k, 4.0 * (k + 1), 40001)
        best = max(best, np.max(F(ts, M) / sol(ts)[0]))
        fit = sol(4.0 * (k + 1))[0]
    assert peak == pytest.approx(best, rel=1e-8)
    # The current point counts at once, for the input set now.
    ctrl.set({"M_resist": 3 * M})
    out = ctrl.get(["a_ff", "a_ff_peak"])
    assert out["a_ff"] > peak and out["a_ff_peak"] == out["a_ff"]


def test_saturation_at_a_communication_point(ctrl):
    """a_ff >= 1 at the start, or after an input raises it: the set is over
    at that communication point, at once (a = 0 for the step that follows)."""
    ctrl.start(FF, {"M_resist": 1.001 * GAIN}, start_time=3.0)   # a_ff(0) = 1.001
    out = ctrl.get(STATUS)
    assert out["set_over"] is True and out["t_over"] == 3.0 and out["a"] == 0.0
    assert out["stop_cause"] == 1 and out["reps"] == 0
    ctrl.step(1.0)
    assert ctrl.get(["fit_est"])["fit_est"] == pytest.approx(1.0, abs=1e-15)   # a = 0 held
    ctrl.start(FF, {"M_resist": load(20.0)})
    for _ in range(20):
        ctrl.step(0.1)
    assert ctrl.get(["set_over"])["set_over"] is False
    fit = ctrl.get(["fit_est"])["fit_est"]
    ctrl.set({"M_resist": 0.98 * GAIN * fit})                    # alpha_ref(2 s) ~ 0
    assert ctrl.get(["a_ff"])["a_ff"] == pytest.approx(0.98, rel=1e-12)
    assert ctrl.get(["set_over"])["set_over"] is False
    ctrl.set({"M_resist": 1.001 * GAIN * fit})
    out = ctrl.get(STATUS)
    assert out["set_over"] is True and out["a"] == 0.0
    assert out["t_over"] == pytest.approx(2.0, abs=1e-12)
    ctrl.step(0.1)
    assert ctrl.get(["t_over"])["t_over"] == pytest.approx(2.0, abs=1e-12)


# --- range of motion -----------------------------------------------------------

def _trunk(scale_from=None, scale=1.0, sink_from=None, sink=0.0):
    """A trunk that follows phi_ref, then with a reduced amplitude or sunk."""
    def inputs(t):
        amplitude = A1 * (scale if scale_from is not None and t >= scale_from else 1.0)
        phi = amplitude * math.sin(OMEGA * t)
        if sink_from is not None and t >= sink_from:
            phi -= sink
        return {"phi": phi, "omega": amplitude * OMEGA * math.cos(OMEGA * t),
                "M_resist": load(60.0)}
    return inputs


def test_rom_counts_repetitions_and_ignores_saturation(ctrl):
    """A trunk on the reference under a load the nominal model cannot lift
    (a_ff > 1): with stop = rom the set goes on; reps = whole periods."""
    rows = run(ctrl, {"stop": 2}, [0.01] * 2000, inputs=_trunk(),
               names=STATUS + ["a_ff_peak"])
    assert rows[-1]["a_ff_peak"] > 1.0
    for row in rows:
        assert row["set_over"] is False and row["stop_cause"] == 0
        assert row["reps"] == math.floor(row["time"] / PERIOD + 1e-9)
    assert rows[-1]["reps"] == 5


def test_rom_stop_when_the_top_is_missed(ctrl):
    """From the third repetition the trunk reaches only 0.6 A1: the top of
    repetition 3 (at 2 T + T/4 = 9 s) is missed by more than the tolerance;
    the set ends at the first communication point at or after 9 s (t_over),
    seen from the next one on: the command of that step was already out."""
    h = 0.03
    rows = run(ctrl, {"stop": 2}, [h] * 500, inputs=_trunk(scale_from=8.0, scale=0.6))
    judged = next(i for i, r in enumerate(rows) if r["time"] >= 9.0 - 1e-9)
    for i, row in enumerate(rows):
        if i <= judged:
            assert row["set_over"] is False and row["a"] > 0.0
            assert row["reps"] == math.floor(row["time"] / PERIOD + 1e-9)
        else:
            assert row["set_over"] is True and row["stop_cause"] == 2
            assert row["t_over"] == pytest.approx(rows[judged]["time"], abs=1e-12)
            assert row["reps"] == 2 and row["a"] == 0.0


def test_rom_top_within_tolerance_is_reached(ctrl):
    """0.6 A1 misses the top by 8 deg; 0.8 A1 by 4 deg, inside 5 deg."""
    rows = run(ctrl, {"stop": 2}, [0.03] * 500, inputs=_trunk(scale_from=8.0, scale=0.8))
    assert rows[-1]["set_over"] is False and rows[-1]["reps"] == 3


def test_rom_stop_when_the_trunk_sinks(ctrl):
    """The trunk sinks 0.2 rad below the reference after the top of the
    fourth repetition (13 s): towards the bottom (15 s) it passes A0 - A1 -
    tolerance; the set ends at the first sample below (seen one step later)."""
    h = 0.02
    inputs = _trunk(sink_from=13.5, sink=0.2)
    rows = run(ctrl, {"stop": 2}, [h] * 1000, inputs=inputs)
    first = next(i for i in range(len(rows)) if inputs(i * h)["phi"] < -A1 - TOL)
    assert 13.0 < first * h < 15.0
    for i, row in enumerate(rows):
        assert row["set_over"] is (i > first), i
        if i > first:
            assert row["stop_cause"] == 2 and row["a"] == 0.0 and row["reps"] == 3
            assert row["t_over"] == pytest.approx(first * h, abs=1e-9)


def test_rom_stop_when_the_trunk_leaves_the_range_upwards(ctrl):
    """A load too light to control: the trunk rests on an extension stop
    beyond A0 + A1 + tolerance. No repetition is counted for it; the set
    ends at the first sample above the range (seen one step later)."""
    h = 0.02
    stuck = A1 + TOL + 0.05
    rows = run(ctrl, {"stop": 2}, [h] * 200,
               inputs=lambda t: {"phi": stuck, "omega": 0.0, "M_resist": 0.0})
    assert rows[0]["set_over"] is False
    assert rows[1]["set_over"] is True and rows[1]["stop_cause"] == 2
    assert rows[-1]["reps"] == 0 and rows[1]["t_over"] == 0.0


# --- after the end, start time, state ----------------------------------------------

def test_after_the_end_a_is_zero_and_fit_est_recovers(ctrl):
    h = 0.05
    rows = run(ctrl, FF, [h] * 500, inputs=lambda t: {"M_resist": load(48.0)})
    i0 = next(i for i, r in enumerate(rows) if r["set_over"])
    assert 0.0 < rows[i0]["t_over"] < 25.0
    t0, fit0 = rows[i0]["time"], rows[i0]["fit_est"]
    for row in rows[i0:]:
        assert row["a"] == 0.0 and row["set_over"] is True
        expect = 1 - (1 - fit0) * math.exp(-(row["time"] - t0) / T_REC)
        assert row["fit_est"] == pytest.approx(expect, rel=1e-12)
    assert rows[-1]["a_ff"] < rows[i0]["a_ff"] or rows[-1]["fit_est"] > fit0


def test_start_time_shifts_the_run(ctrl):
    steps = [0.1] * 400
    kw = dict(inputs=_trunk(scale_from=8.0, scale=0.6))
    names = STATUS + ["phi_ref", "omega_ref"]
    base = run(ctrl, {"stop": 2}, steps, names=names, **kw)
    shifted = run(ctrl, {"stop": 2}, steps, start_time=12.5, names=names, **kw)
    for b, s in zip(base, shifted):
        assert s["time"] == pytest.approx(b["time"] + 12.5, abs=1e-9)
        for name in ("a", "a_ff", "fit_est", "phi_ref", "omega_ref"):
            assert s[name] == pytest.approx(b[name], rel=1e-9, abs=1e-12), name
        assert (s["reps"], s["set_over"], s["stop_cause"]) == \
            (b["reps"], b["set_over"], b["stop_cause"])
        if b["set_over"]:
            assert s["t_over"] == pytest.approx(b["t_over"] + 12.5, abs=1e-9)
        else:
            assert s["t_over"] == -1.0
    assert base[-1]["set_over"] and base[-1]["stop_cause"] == 2
    # Saturation with a start time: t_over on the host's clock.
    M = {"M_resist": load(41.0)}
    a = run(ctrl, FF, [0.25] * 120, inputs=lambda t: M, names=["t_over"])[-1]["t_over"]
    b = run(ctrl, FF, [0.25] * 120, inputs=lambda t: M, start_time=100.0,
            names=["t_over"])[-1]["t_over"]
    assert a > 0 and b == pytest.approx(a + 100.0, abs=1e-9)


def test_state_round_trip(ctrl):
    ctrl.start({"stop": 2}, {"M_resist": load(40.0)})
    for _ in range(30):
        ctrl.step(0.1)
    state = ctrl.get_state()
    t = ctrl.time
    ctrl.step(1.0)
    expect = ctrl.get(STATUS)
    ctrl.set_state(state)
    ctrl.time = t
    ctrl.step(1.0)
    assert ctrl.get(STATUS) == expect
    data = ctrl.serialize_state(state)
    ctrl.free_state(state)
    ctrl.set_state(ctrl.deserialize_state(data))
    ctrl.time = t
    ctrl.step(1.0)
    assert ctrl.get(STATUS) == expect


# --- closed loop and reference result ---------------------------------------------

def test_closed_loop_with_the_trunk_and_the_trainer(fmu_path, trainer_path, controller_path,
                                                    session):
    """LumbarExtensor (mode 1, own load 0) + TrainerDevice (paper's load) +
    ActivationController, coupled by the project's master in the order of
    the declared feedthrough: the trunk follows the reference and the set
    ends by saturation close to where mode 3 predicts exhaustion."""
    m = 39.5
    connections = list(CONNECTIONS)    # the virtual test's closed loop
    with System({"trunk": fmu_path, "trainer": trainer_path, "controller": controller_path},
                connections, {"trunk": {"mode": 1}, "trainer": {"m_stack": m}}) as system:
        res = system.run(40.0, 0.01, [("trunk", "phi"), ("controller", "phi_ref"),
                                      ("controller", "set_over"), ("controller", "t_over"),
                                      ("controller", "reps"), ("trainer", "M_load")],
                         stop_when=lambda row: row[("controller", "set_over")])
    assert res.stopped_early
    err = np.abs(res["trunk", "phi"] - res["controller", "phi_ref"])
    assert err.max() < 2 * DEG
    t_exh = session.final({"mode": 3}, 40.0, ["t_exhausted"], inputs={"m": m})["t_exhausted"]
    assert abs(res["controller", "t_over"][-1] - t_exh) < 1.0
    assert res["controller", "reps"][-1] == math.floor(t_exh / PERIOD)


def test_reference_result_with_plain_simulate_fmu(controller_path, tmp_path):
    """documentation/reference.csv (tools/make_controller_reference.py)
    reproduced by fmpy.simulate_fmu: feed-forward only, M_resist held."""
    script = tmp_path / "partner.py"
    script.write_text(textwrap.dedent(f"""
        import io, zipfile
        import numpy as np
        from fmpy import simulate_fmu
        ref = np.genfromtxt(io.BytesIO(zipfile.ZipFile({str(controller_path)!r}).read(
            "documentation/reference.csv")), delimiter=",", names=True)
        names = ["phi_ref", "omega_ref", "a", "a_ff", "fit_est", "reps", "set_over",
                 "t_over"]
        res = simulate_fmu({str(controller_path)!r}, output_interval=0.01, output=names,
                           start_values={{"omega_n": 0.0, "M_resist": 0.1496 * 39.5 * 9.81}})
        res = res[::50]
        assert len(res) == len(ref), (len(res), len(ref))
        np.testing.assert_allclose(res["time"], ref["time"], atol=1e-9)
        for name in names:
            np.testing.assert_allclose(res[name].astype(float), ref[name], rtol=1e-9,
                                       atol=1e-12, err_msg=name)
        assert ref["set_over"][-1] == 1 and 34 < ref["t_over"][-1] < 35
        print("ok")
    """))
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().endswith("ok")


# --- the saturation stop follows the patient ---------------------------------------

def _closed_loop(paths, ctrl_params, trunk_scale, m=39.5, t_end=45.0):
    """The three FMUs in closed loop, the trunk starting on the reference,
    its T_fat and T_rec ``trunk_scale`` times the controller's nominal ones.
    Returns the run's result (stopped at the end of the set)."""
    fmu_path, trainer_path, controller_path = paths
    connections = list(CONNECTIONS)    # the virtual test's closed loop
    trunk = {"mode": 1, "phi0": 0.0, "omega0": A1 * OMEGA,
             "T_fat": trunk_scale * T_FAT, "T_rec": trunk_scale * T_REC}
    with System({"trunk": fmu_path, "trainer": trainer_path, "controller": controller_path},
                connections, {"trunk": trunk, "trainer": {"m_stack": m},
                              "controller": ctrl_params}) as system:
        return system.run(t_end, 0.01, [("controller", "a"), ("controller", "a_ff_peak"),
                                        ("controller", "set_over"), ("controller", "stop_cause"),
                                        ("controller", "t_over")],
                          stop_when=lambda row: row[("controller", "set_over")])


def test_saturation_stop_follows_the_measured_motion(fmu_path, trainer_path, controller_path):
    """A trunk fatiguing 3.3 times faster than the controller's nominal model
    (T_fat, T_rec 0.3 times the nominal): the feed-forward alone (nominal
    fitness) would let the set run on almost as long as for a matching
    trunk, while the PD feedback has driven the command to 1 long before.
    The set ends (cause saturation) at the first communication point where
    the unclipped command a_ff + a_fb reaches 1: the time the command first
    saturates, as seen in the same loop with stop = rom and an unlimited
    tolerance (which never ends the set)."""
    paths = (fmu_path, trainer_path, controller_path)
    match = _closed_loop(paths, {}, 1.0)
    fast = _closed_loop(paths, {}, 0.3)
    free = _closed_loop(paths, {"stop": 2, "rom_tolerance": math.pi}, 0.3, t_end=25.0)
    t_match, t_fast = match["controller", "t_over"][-1], fast["controller", "t_over"][-1]
    assert match.stopped_early and fast.stopped_early
    assert match["controller", "stop_cause"][-1] == 1 and fast["controller", "stop_cause"][-1] == 1
    saturated = np.nonzero(free["controller", "a"] >= 1.0)[0]
    assert len(saturated) and not free["controller", "set_over"][-1]
    t_sat = free.time[saturated[0]]
    print(f"\nmatching trunk: set over at {t_match:.3f} s; 0.3x: {t_fast:.3f} s, "
          f"command first saturated at {t_sat:.3f} s")
    assert t_fast < t_match - 10.0
    assert t_fast == pytest.approx(t_sat, abs=0.011)
    # The feed-forward alone had not reached 1 yet.
    assert fast["controller", "a_ff_peak"][-1] < 1.0


def test_rom_rejects_steps_longer_than_a_quarter_period(ctrl):
    """stop = rom samples the range at the communication points: a step
    longer than T/4 (1 s here) could credit one sample to several
    repetition windows (a sample at a top at 9 s after one at 1 s would
    count the tops of repetitions 2 and 3). It is rejected with fmi2Error;
    T/4 itself, and any step with stop = saturation, are allowed."""
    ctrl.start({"stop": 2}, {"phi": A1, "M_resist": load(20.0)})
    ctrl.step(PERIOD / 4)                                   # to the first top, 1 s
    ctrl.set({"phi": A1})
    assert ctrl.get(["reps", "set_over"]) == {"reps": 0, "set_over": False}
    with pytest.raises(FmuError) as err:
        ctrl.step(8.0)
    assert err.value.status == fmi2Error
    assert ("communication step 8.0 s is longer than a quarter period of the reference "
            "(1 s) allowed with stop = rom") in str(err.value)
    assert ctrl.get(["valid"])["valid"] is False
    ctrl.start({"stop": 2}, {"phi": A1})
    for _ in range(4):
        ctrl.step(1.0)
    assert ctrl.get(["valid"])["valid"] is True
    ctrl.start({"stop": 1, "omega_n": 0.0})
    ctrl.step(8.0)
    assert ctrl.get(["valid"])["valid"] is True
