"""The LumbarExtensor FMU's physics, checked through fmpy against references.

Reference numbers come from the paper (eq. 13, person 2) or from an
independent scipy integration in ``reference.py``, never from the model
code under test.
"""

import math

import numpy as np
import pytest

from reference import PERSON2, TABLE2, inverse_reference, mvc_eq13, true_peak

MVC = dict(mode=2, M_max=PERSON2["M_max"], T_s=PERSON2["T_s"],
           fit_min=PERSON2["fit_min"], T_fat=PERSON2["T_fat"],
           T_rec=10 * PERSON2["T_fat"])
INVERSE = dict(mode=3, M_max=PERSON2["M_max"], fit_min=PERSON2["fit_min"],
               T_fat=PERSON2["T_fat"], T_rec=TABLE2["T_rec"],
               Theta=TABLE2["Theta"], r_load=TABLE2["r_load"], r_L=TABLE2["r_L"],
               A0=0.0, A1=TABLE2["A1"], Omega=TABLE2["Omega"],
               fl_bar=1.0, fv_bar=0.9, g=9.81)


def test_isometric_mvc_matches_eq13_after_first_second(session):
    traj = session.simulate(MVC, 20.0, 0.01, ["M_meas", "fit", "phi", "omega"],
                            inputs={"a": 1.0})
    t = traj.time
    expected = mvc_eq13(t, **PERSON2)
    late = t >= 1.0
    rel = np.abs(traj["M_meas"][late] - expected[late]) / expected[late]
    # Eq. (13) writes the sensor lag as a product; the exact lag runs above
    # it (about 0.6 % at 1 s for person 2) and the gap closes with time.
    assert rel.max() < 0.01
    assert rel[0] == pytest.approx(0.006, abs=0.002)
    assert rel[-1] < 1e-3
    # The trunk is locked at phi0; the fitness follows eq. (6) with a = 1.
    assert np.all(traj["phi"] == 0.0) and np.all(traj["omega"] == 0.0)
    fit_exact = PERSON2["fit_min"] + (1 - PERSON2["fit_min"]) * np.exp(-t / PERSON2["T_fat"])
    np.testing.assert_allclose(traj["fit"], fit_exact, rtol=1e-12)


def test_isometric_steady_state_tends_to_fit_min_times_m_max(session):
    out = session.final(MVC, 200.0, ["M_meas", "fit"], inputs={"a": 1.0})
    assert out["fit"] == pytest.approx(PERSON2["fit_min"], rel=1e-9)
    assert out["M_meas"] == pytest.approx(PERSON2["M_max"] * PERSON2["fit_min"], rel=1e-9)


def test_recovery_at_rest_has_time_constant_t_rec(session):
    fatigue_end = 10.0
    traj = session.simulate(MVC, 110.0, 0.5, ["fit", "M_meas"],
                            input_function=lambda t: {"a": 1.0 if t < fatigue_end else 0.0})
    t, fit = traj.time, traj["fit"]
    i0 = int(np.searchsorted(t, fatigue_end))
    fit0 = fit[i0]
    assert fit0 == pytest.approx(0.58 + 0.42 * math.exp(-10 / 6.99), rel=1e-12)
    # With a = 0 eq. (6) reduces to dfit/dt = (1 - fit) / T_rec.
    expected = 1 - (1 - fit0) * np.exp(-(t[i0:] - fatigue_end) / MVC["T_rec"])
    np.testing.assert_allclose(fit[i0:], expected, rtol=1e-12)
    assert fit[-1] > 0.9 and np.all(np.diff(fit[i0:]) > 0)
    # No activation, no moment: the sensor reading decays to zero.
    assert abs(traj["M_meas"][-1]) < 1e-6


@pytest.mark.parametrize("load, completed, t_hit", [(39.0, 10, 43.0), (40.0, 7, 30.8)])
def test_inverse_person2_exhaustion(session, load, completed, t_hit):
    out = session.final(INVERSE, 48.0,
                        ["reps", "exhausted", "t_exhausted", "a_peak", "fit"],
                        inputs={"m": load})
    ref = inverse_reference(load, 48.0)
    assert out["exhausted"] is True
    assert out["reps"] == completed
    assert out["t_exhausted"] == pytest.approx(t_hit, abs=0.05)
    assert out["t_exhausted"] == pytest.approx(ref["t_exh"], abs=1e-4)
    # Past exhaustion the activation limit puts kinks into eq. (17) (twice a
    # repetition) that the fixed-step RK4 crosses at low order: 5e-6 there
    # (1.3e-6 seen), against 1e-7 before exhaustion (next test).
    assert out["fit"] == pytest.approx(ref["fit_end"], rel=5e-6)


def test_inverse_peak_matches_independent_integration(session):
    out = session.final(INVERSE, 40.0, ["a_peak", "fit", "reps", "exhausted"],
                        inputs={"m": 39.0})
    ref = inverse_reference(39.0, 40.0)
    assert out["a_peak"] == pytest.approx(true_peak(ref, 40.0), rel=1e-7)
    assert out["fit"] == pytest.approx(ref["fit_end"], rel=1e-7)
    assert out["exhausted"] is False and out["reps"] == 10


def test_communication_step_does_not_change_inverse_results(session):
    names = ["fit", "a_peak", "reps", "exhausted"]
    fine = session.simulate(INVERSE, 40.0, 0.001, names, inputs={"m": 39.5})
    coarse = session.simulate(INVERSE, 40.0, 0.5, names, inputs={"m": 39.5})
    one = session.final(INVERSE, 40.0, names, inputs={"m": 39.5})
    for name in ("fit", "a_peak"):
        assert coarse[name][-1] == pytest.approx(fine[name][-1], rel=1e-6)
        assert one[name] == pytest.approx(fine[name][-1], rel=1e-6)
    # Intermediate values agree too (coarse points are a subset of fine ones).
    np.testing.assert_allclose(coarse["fit"], fine["fit"][::500], rtol=1e-6)
    assert coarse["reps"][-1] == fine["reps"][-1] == one["reps"]


def test_peak_between_communication_points_is_caught(session):
    # Communication points at whole repetitions (every 4 s) never sample the
    # peak, which lies three quarters into each repetition.
    traj = session.simulate(INVERSE, 40.0, 4.0, ["a_req", "a_peak", "exhausted"],
                            inputs={"m": 39.5})
    ref = inverse_reference(39.5, 40.0)
    assert traj["a_req"].max() < 0.98
    assert traj["a_peak"][-1] == pytest.approx(true_peak(ref, 40.0), rel=1e-6)
    assert traj["a_peak"][-1] > 1.0 and bool(traj["exhausted"][-1])


def test_forward_simulation_reproduces_reference_motion(session):
    """Mode 1 driven by mode 3's activation follows phi_ref.

    The bound: mode 1 is an open-loop double integrator (with the constant
    f_fv there is no velocity feedback), so any moment error e integrates
    to an angle error e t^2 / (2 Theta). The activation reaches mode 1
    sampled every 1 ms and held over each step, and feeding the mean of the
    two end samples leaves a moment error of order
    M_max |d2a/dt2| h^2 / 12, about 1e-6 N.m; the FMU's own RK4 error is far
    smaller. Over three repetitions (12 s, Theta = 7.2 kg.m2) that bounds
    the drift well below 1e-3 rad (about 1e-6 rad seen); feeding the held
    start sample instead lags by half a step and drifts by about 7e-3 rad.
    0.01 rad leaves a margin while still catching any inconsistency between
    the modes (a 1 % moment error would drift by about 1 rad).
    """
    h, t_end = 0.001, 12.0
    inv = session.simulate(INVERSE, t_end, h, ["a_req", "phi", "omega"], inputs={"m": 38.0})
    a = inv["a_req"]
    assert a.max() < 1.0
    drive = 0.5 * (a[:-1] + a[1:])
    forward = dict(INVERSE, mode=1, phi0=0.0, omega0=TABLE2["A1"] * TABLE2["Omega"],
                   dt_max=h)
    fwd = session.simulate(forward, t_end, h, ["phi", "omega"], inputs={"m": 38.0, "a": drive[0]},
                           input_function=lambda t: {"a": drive[int(round(t / h))]})
    phi_ref = TABLE2["A1"] * np.sin(TABLE2["Omega"] * fwd.time)
    np.testing.assert_allclose(inv["phi"], phi_ref, atol=1e-12)
    assert np.max(np.abs(fwd["phi"] - phi_ref)) < 0.01


def test_dynamic_mode_respects_end_stops(session):
    # Full activation with no load: the trunk extends to the end stop and stays.
    params = dict(INVERSE, mode=1, phi_min=-0.3, phi_max=0.4)
    traj = session.simulate(params, 5.0, 0.01, ["phi", "omega", "M_m", "fit"],
                            inputs={"a": 1.0, "m": 0.0})
    assert traj["phi"].max() <= 0.4 + 1e-12
    assert traj["phi"][-1] == pytest.approx(0.4)
    assert traj["omega"][-1] == 0.0
    # A heavy load and no activation: it drops to the flexion stop.
    traj = session.simulate(params, 5.0, 0.01, ["phi", "omega"], inputs={"a": 0.0, "m": 50.0})
    assert traj["phi"].min() >= -0.3 - 1e-12
    assert traj["phi"][-1] == pytest.approx(-0.3)


def test_dynamic_mode_static_equilibrium_and_external_moment(session):
    # a fit M_max fv = r_load m g holds the trunk still at phi0 = 0.
    load = 20.0
    a = TABLE2["r_load"] * load * 9.81 / (PERSON2["M_max"] * 0.9)
    params = dict(INVERSE, mode=1, fit_min=0.999999, T_fat=1e5, T_rec=1e6)
    out = session.final(params, 2.0, ["phi", "omega"], inputs={"a": a, "m": load})
    assert abs(out["phi"]) < 1e-6
    # The same moment from the coupled device instead of the weight.
    out = session.final(params, 2.0, ["phi", "omega"],
                        inputs={"a": a, "m": 0.0, "M_ext": TABLE2["r_load"] * load * 9.81})
    assert abs(out["phi"]) < 1e-6
    # A positive M_ext flexes the trunk.
    out = session.final(params, 1.0, ["phi"], inputs={"a": a, "m": load, "M_ext": 5.0})
    assert out["phi"] < -0.01


def test_force_length_and_velocity_curves(session):
    # With both curves on, f_fl(0) = f_fv(0) = 1: the isometric MVC is unchanged.
    curves = dict(MVC, fl_curve=True, fv_curve=True)
    a = session.final(curves, 5.0, ["M_meas"], inputs={"a": 1.0})["M_meas"]
    b = session.final(MVC, 5.0, ["M_meas"], inputs={"a": 1.0})["M_meas"]
    assert a == pytest.approx(b, rel=1e-12)
    # Away from the optimum eq. (7) lowers the isometric moment.
    phi0 = 0.5
    c = session.final(dict(curves, phi0=phi0), 5.0, ["M_meas"], inputs={"a": 1.0})["M_meas"]
    x = ((0.12 + 0.065 * phi0) / 0.12 - 1) / 0.5
    assert c == pytest.approx(b * math.exp(-x * x), rel=1e-12)
    # Inverse mode with the curves needs more activation while extending.
    base = session.final(INVERSE, 2.0, ["f_fat"], inputs={"m": 30.0})
    with_fv = session.final(dict(INVERSE, fv_curve=True, fv_bar=1.0), 2.0, ["f_fat"],
                            inputs={"m": 30.0})
    omega = TABLE2["A1"] * TABLE2["Omega"] * math.cos(TABLE2["Omega"] * 2.0)
    fv = 0.5 + 2 / math.pi * math.atan(-2 * 0.065 * omega / 0.6 + 1)
    assert with_fv["f_fat"] / base["f_fat"] == pytest.approx(0.9 / fv, rel=1e-12)


def test_heavy_loads_and_long_runs_stay_finite(session):
    # Persons 3 and 5 (fit_min 0.05 < T_fat/T_rec): eq. (17) taken literally
    # past exhaustion drives fit to zero; the FMU limits the activation to 1.
    params = dict(INVERSE, fit_min=0.05, T_fat=37.4, T_rec=374.0, M_max=96.46)
    for load in (31.0, 60.0, 300.0):
        out = session.final(params, 400.0, ["fit", "a_req", "a_peak", "exhausted", "reps"],
                            inputs={"m": load})
        assert all(np.isfinite([out["fit"], out["a_req"], out["a_peak"]]))
        assert out["exhausted"] is True
        assert 0.05 <= out["fit"] < 1.0
    # No load and a large inertia: the extensors work only while they brake
    # the flexion (half of each repetition) and rest in the other half,
    # where the required moment is negative and a = 0 (recovery only).
    # Fitness and peak against solve_ivp; the limit at a = 0 puts two kinks
    # per repetition into eq. (17), which the fixed-step RK4 crosses at low
    # order (1e-6 relative seen).
    out = session.final(dict(INVERSE, Theta=50.0), 20.0, ["fit", "a_peak", "exhausted"],
                        inputs={"m": 0.0})
    ref = inverse_reference(0.0, 20.0, Theta=50.0)
    assert out["exhausted"] is False
    assert 0.8 < out["fit"] < 0.9
    assert out["fit"] == pytest.approx(ref["fit_end"], rel=1e-5)
    assert out["a_peak"] == pytest.approx(true_peak(ref, 20.0), rel=1e-5)


def test_dt_max_does_not_touch_mode_3(session):
    """dt_max limits mode 1's RK4 sub-steps; mode 3 runs on its own grid
    (16 steps per repetition, 20 per time constant): any dt_max gives the
    same numbers to the last bit."""
    names = ["fit", "a_peak", "t_exhausted", "reps", "M_meas"]
    runs = [session.final(dict(INVERSE, dt_max=dt), 48.0, names, inputs={"m": 39.0})
            for dt in (1e-4, 0.0625, 1.0)]
    assert runs[0] == runs[1] == runs[2]
    assert runs[0]["reps"] == 10


def test_reference_result_with_plain_fmpy_simulate(fmu_path, tmp_path):
    """A partner's route: fmpy.simulate_fmu on the FMU's defaults (mode 3,
    0-40 s) with the documented load m = 39.5 kg, against documentation/reference.csv shipped inside the FMU
    (an independent scipy integration). In a subprocess: simulate_fmu loads
    and unloads the FMU, which must not share a process with our session."""
    import subprocess
    import sys
    import textwrap
    script = tmp_path / "partner.py"
    script.write_text(textwrap.dedent(f"""
        import zipfile, io, sys
        import numpy as np
        from fmpy import simulate_fmu
        res = simulate_fmu({str(fmu_path)!r}, output_interval=0.5,
                           start_values={{"m": 39.5}},
                           output=["fit", "a_req", "a_peak", "phi"])
        ref = np.genfromtxt(io.BytesIO(zipfile.ZipFile({str(fmu_path)!r}).read(
            "documentation/reference.csv")), delimiter=",", names=True)
        assert len(res) == len(ref), (len(res), len(ref))
        np.testing.assert_allclose(res["time"], ref["time"], atol=1e-9)
        # 1e-7 until exhaustion (34.88 s); 5e-6 after it, where the
        # activation limit's kinks cost the fixed-step RK4 its order.
        early = ref["time"] < 34.8
        for name in ("fit", "a_req", "a_peak"):
            np.testing.assert_allclose(res[name][early], ref[name][early], rtol=1e-7,
                                       err_msg=name)
            np.testing.assert_allclose(res[name], ref[name], rtol=5e-6, err_msg=name)
        np.testing.assert_allclose(res["phi"], ref["phi"], atol=1e-10)
        print("ok")
    """))
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().endswith("ok")


@pytest.mark.parametrize("t_switch", [20.25, 20.1])
def test_inverse_mode_sensor_reading_and_load_change(session, t_switch):
    """M_meas in mode 3 is the lagged required moment, and a load changed in
    mid-run restarts the FMU's grid there: both against solve_ivp.

    Person 2's grid step is 0.25 s (4 s / 16; 20 per T_fat would be 0.35 s):
    20.25 s is a grid point, 20.1 s lies inside a grid step, where the FMU
    must first finish the old load's segment at 20.1 s."""
    from scipy.integrate import solve_ivp
    Theta, r_load, A1, Om = TABLE2["Theta"], TABLE2["r_load"], TABLE2["A1"], TABLE2["Omega"]
    T_s, g = 0.11, 9.81
    h_grid = 4.0 / max(16, math.ceil(4.0 * 20 / PERSON2["T_fat"]))
    on_grid = abs(t_switch / h_grid - round(t_switch / h_grid)) < 1e-9
    assert on_grid == (t_switch == 20.25)

    def load(t):
        return 30.0 if t < t_switch - 1e-9 else 39.0

    def rhs(t, y):
        fit, M = y
        u = Theta * (-A1 * Om ** 2 * np.sin(Om * t)) + r_load * load(t) * g
        a = min(max(u / (PERSON2["M_max"] * 0.9) / fit, 0.0), 1.0)
        return [(0.58 - fit) * a / 6.99 + (1 - fit) * (1 - a) / 69.9, (u - M) / T_s]

    sol = solve_ivp(rhs, (0, t_switch), [1.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12,
                    max_step=0.01, dense_output=True)
    sol2 = solve_ivp(rhs, (t_switch, 40.0), sol.y[:, -1], method="DOP853", rtol=1e-12,
                     atol=1e-12, max_step=0.01, dense_output=True)
    h = 0.05
    traj = session.simulate(dict(INVERSE, T_s=T_s), 40.0, h, ["fit", "M_meas"],
                            input_function=lambda t: {"m": load(t)})
    for t in (5.0, 20.0, t_switch, t_switch + 0.05, 20.3, 21.0, 30.0, 40.0):
        i = int(round(t / h))
        ref = sol.sol(t) if t <= t_switch else sol2.sol(t)
        assert traj["fit"][i] == pytest.approx(ref[0], rel=1e-7), t
        assert traj["M_meas"][i] == pytest.approx(ref[1], rel=1e-7, abs=1e-6), t


def test_curves_forward_consistency_and_peak(session):
    """With the force-length and force-velocity curves on, modes 1 and 3
    still agree, and mode 3's peak (found with the analytic d f_fat/dt)
    matches a 1 ms sampling of a_req.

    The curves make mode 1 a feedback system: where f_fl rises with phi a
    position error grows like exp(t/0.9 s), so the comparison covers one
    repetition (4 s) with a 1e-3 rad bound (8e-6 rad seen) and two (8 s)
    with 0.01 rad (5e-4 rad seen).
    """
    h, t_end = 0.001, 8.0
    curves = dict(INVERSE, fl_curve=True, fv_curve=True, fl_bar=1.0, fv_bar=1.0,
                  A0=0.1, phi0=0.1, omega0=TABLE2["A1"] * TABLE2["Omega"], l0=0.11)
    inv = session.simulate(curves, t_end, h, ["a_req", "a_peak", "phi"], inputs={"m": 33.0})
    a = inv["a_req"]
    assert inv["a_peak"][-1] >= a.max() - 1e-9
    assert inv["a_peak"][-1] == pytest.approx(a.max(), abs=2e-7)
    drive = 0.5 * (a[:-1] + a[1:])
    fwd = session.simulate(dict(curves, mode=1, dt_max=h), t_end, h, ["phi"],
                           inputs={"m": 33.0, "a": drive[0]},
                           input_function=lambda t: {"a": drive[int(round(t / h))]})
    error = np.abs(fwd["phi"] - inv["phi"])
    assert error[: int(4.0 / h) + 1].max() < 1e-3
    assert error.max() < 0.01


def test_exhaustion_at_the_start_is_caught(session):
    # lambda = 1.005: a(0) = 1.005, but a falls below 1 within the first grid
    # step (the trunk starts by extending, sin > 0), so only the step's start
    # shows the exhaustion.
    load = 1.005 * PERSON2["M_max"] * 0.9 / (TABLE2["r_load"] * 9.81)
    out = session.final(INVERSE, 0.25, ["a_req", "exhausted", "t_exhausted", "reps"],
                        inputs={"m": load})
    assert out["a_req"] < 1.0
    assert out["exhausted"] is True and out["t_exhausted"] == 0.0 and out["reps"] == 0


# --- a sensor slower than the fatigue: T_s >= T_fat -----------------------------

def _exact_lag(t, M_max, T_s, fit_min, T_fat):
    """Eq. (12) driven by eq. (6) at a = 1, solved in closed form [N.m]:
    dM/dt = (M_max fit(t) - M) / T_s, fit = fit_min + (1 - fit_min) e^(-t/T_fat),
    M(0) = 0. For T_s = T_fat the second term's limit t/T_s e^(-t/T_s)."""
    t = np.asarray(t, dtype=float)
    if T_s == T_fat:
        transient = t / T_s * np.exp(-t / T_s)
    else:
        transient = T_fat * (np.exp(-t / T_fat) - np.exp(-t / T_s)) / (T_fat - T_s)
    return M_max * (fit_min * (1 - np.exp(-t / T_s)) + (1 - fit_min) * transient)


SLOW_SENSOR = [(0.5, 0.3), (0.3, 0.3), (2.0, 0.25), (5.0, 0.05)]


@pytest.mark.parametrize("T_s, T_fat", SLOW_SENSOR)
def test_mode2_is_the_exact_lag_for_a_slow_sensor(session, T_s, T_fat):
    params = dict(MVC, T_s=T_s, T_fat=T_fat, T_rec=10 * T_fat)
    traj = session.simulate(params, 20.0, 0.01, ["M_meas", "fit"], inputs={"a": 1.0})
    expected = _exact_lag(traj.time, PERSON2["M_max"], T_s, PERSON2["fit_min"], T_fat)
    np.testing.assert_allclose(traj["M_meas"], expected, rtol=1e-10, atol=1e-10)
    # The solution is not eq. (13)'s product form: early on they differ a lot.
    early = traj.time <= 1.0
    assert np.max(np.abs(traj["M_meas"][early] - mvc_eq13(
        traj.time[early], PERSON2["M_max"], T_s, PERSON2["fit_min"], T_fat))) > 0.1


def _twin(M_max, T_s, fit_min, T_fat):
    """The other theta with the same exact-lag curve: the curve is
    A (1 - e^(-t/T_s)) + C (e^(-t/T_fat) - e^(-t/T_s)) with A = M_max fit_min,
    C = M_max (1 - fit_min) T_fat / (T_fat - T_s); exchanging T_s and T_fat
    and putting C' = -(A + C) gives the same function of t."""
    A = M_max * fit_min
    C = M_max * (1 - fit_min) * T_fat / (T_fat - T_s)
    C2 = -(A + C)
    M2 = A + C2 * (T_s - T_fat) / T_s
    return (M2, T_fat, A / M2, T_s)


@pytest.mark.parametrize("T_s, T_fat", [(0.5, 0.3), (0.5, 0.4)])
def test_exact_lag_fit_of_a_slow_sensor_gives_the_mirror_theta(session, T_s, T_fat):
    """With T_s > T_fat the exact-lag curve has a twin inside the fit's
    bounds, T_s and T_fat exchanged (fit_min' < 1 here): a recording cannot
    tell them apart. The fit reproduces the curve exactly and returns the
    twin with T_s < T_fat, the physiologically usual ordering."""
    from nrm.experiments.mvc import emulate_mvc, fit_mvc
    from nrm.subject import Subject
    subject = Subject(M_max=PERSON2["M_max"], T_fat=T_fat, fit_min=PERSON2["fit_min"],
                      T_s=T_s)
    fit = fit_mvc(emulate_mvc(subject, session=session), model="exact-lag")
    twin = _twin(PERSON2["M_max"], T_s, PERSON2["fit_min"], T_fat)
    assert twin[1] < twin[3]
    assert 0 < twin[2] < 1
    np.testing.assert_allclose(fit.theta, twin, rtol=1e-6)
    assert fit.residual_rms < 1e-6


def test_exact_lag_fit_warns_when_t_s_and_t_fat_are_ambiguous(session):
    from nrm.experiments.mvc import emulate_mvc, fit_mvc
    from nrm.subject import Subject
    subject = Subject(M_max=PERSON2["M_max"], T_fat=0.3, fit_min=PERSON2["fit_min"], T_s=0.5)
    fit = fit_mvc(emulate_mvc(subject, session=session), model="exact-lag")
    assert any("T_s" in w and "T_fat" in w for w in fit.warnings)


@pytest.mark.parametrize("T_s, T_fat", [(0.8, 0.3), (1.5, 0.25)])
def test_exact_lag_fit_recovers_a_slow_sensor_without_twin(session, T_s, T_fat):
    from nrm.experiments.mvc import emulate_mvc, fit_mvc
    from nrm.subject import Subject
    assert _twin(PERSON2["M_max"], T_s, PERSON2["fit_min"], T_fat)[2] > 1
    subject = Subject(M_max=PERSON2["M_max"], T_fat=T_fat, fit_min=PERSON2["fit_min"],
                      T_s=T_s)
    fit = fit_mvc(emulate_mvc(subject, session=session), model="exact-lag")
    np.testing.assert_allclose(fit.theta, (PERSON2["M_max"], T_s, PERSON2["fit_min"], T_fat),
                               rtol=1e-5)


# --- error states: what a master sees after a rejected call -------------------------

def _real_outputs(fmu_path):
    from fmu_archive import model_description
    root, _ = model_description(fmu_path)
    return [sv.get("name") for sv in root.find("ModelVariables")
            if sv.get("causality") == "output" and sv[0].tag == "Real"]


def _reject(session, how):
    from nrm.fmi.session import FmuError
    with pytest.raises(FmuError):
        if how == "input":
            session.set({"m": -1.0})
        elif how == "parameter":
            session.set({"M_max": 100.0})        # fixed after initialization
        elif how == "step-time":
            session._call("fmi2DoStep", session._fmu.doStep, session.time + 1.0, 0.5)
        elif how == "step-size":
            session._call("fmi2DoStep", session._fmu.doStep, session.time, -0.5)


@pytest.mark.parametrize("how", ["input", "parameter", "step-time", "step-size"])
@pytest.mark.parametrize("mode", [1, 2, 3])
def test_rejected_call_leaves_nan_and_invalid_until_reset(fmu_path, session, mode, how):
    """In every mode and for every kind of rejected call (bad input, a
    parameter after initialization, a wrong or negative step): valid turns
    false, every Real output reads NaN and reps -1, later steps fail, and so
    they stay after valid inputs are set; fmi2Reset gives exactly a fresh
    run."""
    from nrm.fmi.session import FmuError
    reals = _real_outputs(fmu_path)
    params = dict(INVERSE, mode=mode)
    inputs = {"m": 20.0, "a": 0.6 if mode != 3 else 0.0}     # mode 3 refuses a driven a
    session.start(params, inputs)
    session.step(1.0)
    good = session.get(reals)
    assert all(math.isfinite(good[n]) for n in reals)
    _reject(session, how)
    for _ in range(2):
        out = session.get(reals + ["valid", "reps"])
        assert out["valid"] is False
        assert all(math.isnan(out[n]) for n in reals), out
        assert out["reps"] == -1
        with pytest.raises(FmuError, match="error state"):
            session.step(0.5)
        with pytest.raises(FmuError, match="error state"):    # FMI 2.0: only reset or a
            session.set({"m": 10.0, "a": 0.5 if mode != 3 else 0.0})   # valid state revive it
    session.start(params, inputs)
    session.step(1.0)
    assert session.get(["valid"])["valid"] is True
    assert session.get(reals) == good
