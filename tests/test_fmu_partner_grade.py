"""What device engineers' co-simulation tools need from the LumbarExtensor FMU.

Start times, accuracy over the whole allowed parameter box, coupling
outputs (alpha, M_stop, F_m), the device inertia, the subject from h_S and
m_P, repetitions and failure in the dynamic mode, the exhaustion sentinel
and messages that print the rejected value exactly. References are the
paper's equations written again with scipy (``reference.py``).
"""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from nrm.fmi.session import FmuError, FmuValueError
from reference import PERSON2, TABLE2, dynamic_reference, inverse_reference, true_peak

INVERSE = dict(mode=3, M_max=PERSON2["M_max"], fit_min=PERSON2["fit_min"],
               T_fat=PERSON2["T_fat"], T_rec=TABLE2["T_rec"],
               Theta=TABLE2["Theta"], r_load=TABLE2["r_load"], r_L=TABLE2["r_L"],
               A0=0.0, A1=TABLE2["A1"], Omega=TABLE2["Omega"],
               fl_bar=1.0, fv_bar=0.9, g=9.81)
NAMES = ["phi", "omega", "fit", "M_meas", "a_req", "a_peak", "reps", "exhausted"]


# --- start time ---------------------------------------------------------------

@pytest.mark.parametrize("mode, inputs", [(1, {"a": 0.55, "m": 39.0}),
                                          (2, {"a": 1.0}),
                                          (3, {"m": 39.0})])
def test_nonzero_start_time_gives_the_shifted_run(session, mode, inputs):
    params = dict(INVERSE, mode=mode)
    rows = {}
    for t0 in (0.0, 5.0):
        session.start(params, inputs, start_time=t0)
        out = []
        for _ in range(24):
            session.step(2.0)
            out.append(session.get(NAMES + ["t_exhausted"]))
        rows[t0] = out
    for a, b in zip(rows[0.0], rows[5.0]):
        for name in NAMES:
            assert b[name] == pytest.approx(a[name], rel=1e-12, abs=1e-12), name
        if a["exhausted"]:
            assert b["t_exhausted"] == pytest.approx(a["t_exhausted"] + 5.0, abs=1e-9)
        else:
            assert a["t_exhausted"] == b["t_exhausted"] == -1.0
    assert rows[0.0][-1]["exhausted"] == (mode == 3)


def test_simulate_fmu_with_start_time_in_every_mode(fmu_path, tmp_path):
    """fmpy's own simulate_fmu(start_time=5) used to fail on the first step."""
    script = tmp_path / "start.py"
    script.write_text(textwrap.dedent(f"""
        from fmpy import simulate_fmu
        for mode, start in ((1, {{"a": 0.5, "m": 20.0}}), (2, {{"a": 1.0}}), (3, {{"m": 39.0}})):
            r = simulate_fmu({str(fmu_path)!r}, start_time=5.0, stop_time=53.0,
                             output_interval=0.5, start_values=dict(start, mode=mode),
                             output=["fit", "reps", "t_exhausted"])
            assert r["time"][0] == 5.0 and r["time"][-1] == 53.0
            print(mode, r["fit"][-1], r["reps"][-1], r["t_exhausted"][-1])
    """))
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = {int(l.split()[0]): l.split()[1:] for l in run.stdout.splitlines()}
    assert set(lines) == {1, 2, 3}
    assert int(lines[3][1]) == 10
    assert float(lines[3][2]) == pytest.approx(5.0 + 42.983, abs=1e-3)


# --- accuracy over the allowed box --------------------------------------------

@pytest.mark.parametrize("case, t_end", [
    (dict(T_s=1e-3), 1.0),                 # RK4 of the lag blew up below ~3.6 ms
    (dict(T_s=1e-6), 1.0),                 # the smallest allowed
    (dict(T_s=100.0), 1.0),                # the largest
    (dict(T_fat=0.01, T_rec=0.1), 1.0),    # fastest fatigue allowed
    (dict(fv_curve=True, fv_bar=1.0, Theta=0.05), 0.1),   # stiff force-velocity damping
    (dict(fl_curve=True, fl_bar=1.0, l0=0.10, Theta=0.5), 0.5),
])
def test_dynamic_mode_accurate_across_the_box(session, case, t_end):
    """Mode 1 against solve_ivp, in one step and in 1 ms steps alike."""
    a, m = 0.5, 35.0
    params = dict(INVERSE, mode=1, phi_min=-math.pi, phi_max=math.pi, **case)
    ref = dynamic_reference(t_end, a, m=m, **{k: v for k, v in params.items()
                                               if k in ("T_s", "T_fat", "T_rec", "Theta",
                                                        "fl_curve", "fv_curve", "fl_bar",
                                                        "fv_bar", "l0", "M_max", "fit_min",
                                                        "r_load")})
    assert abs(ref[0]) < 3.0                # the end stops are not reached
    for h in (t_end, 0.001):
        traj = session.simulate(params, t_end, h, ["phi", "omega", "fit", "M_meas"],
                                inputs={"a": a, "m": m})
        got = [traj[n][-1] for n in ("phi", "omega", "fit", "M_meas")]
        assert got[0] == pytest.approx(ref[0], abs=1e-6), ("phi", h)
        assert got[1] == pytest.approx(ref[1], abs=1e-6), ("omega", h)
        assert got[2] == pytest.approx(ref[2], rel=1e-9), ("fit", h)
        assert got[3] == pytest.approx(ref[3], rel=1e-6, abs=1e-6), ("M_meas", h)


@pytest.mark.parametrize("Omega, T_fat, load", [(0.05, 0.3, 30.0), (math.pi / 2, 0.05, 35.0),
                                                 (4.0, 6.99, 35.0)])
def test_inverse_mode_accurate_for_fast_fatigue_and_slow_exercise(session, Omega, T_fat, load):
    """Mode 3's grid adapts to T_fat: with Omega = 0.05 rad/s and T_fat = 0.3 s
    the fixed 16 steps per repetition gave a fitness 22x off. (Where the
    required moment changes sign, light loads in fast motions, the limit
    of the activation at 0 puts kinks into eq. (17) and RK4 loses its order:
    1e-5 at 20 kg and Omega = 4 rad/s; documented in the FMU.)"""
    T_rec = 10 * T_fat
    t_end = 0.9 * 2 * math.pi / Omega
    params = dict(INVERSE, Omega=Omega, T_fat=T_fat, T_rec=T_rec)
    out = session.final(params, t_end, ["fit", "a_peak"], inputs={"m": load})
    ref = inverse_reference(load, t_end, T_fat=T_fat, T_rec=T_rec, Omega=Omega)
    assert out["fit"] == pytest.approx(ref["fit_end"], rel=1e-6)
    assert out["a_peak"] == pytest.approx(true_peak(ref, t_end), rel=1e-6)


def test_mode1_refuses_parameters_it_cannot_integrate(session):
    stiff = dict(INVERSE, mode=1, fv_curve=True, fv_a2=-100.0, Theta=0.01, v_m=0.01)
    with pytest.raises(FmuError, match="mode 1 would need RK4 sub-steps"):
        session.start(stiff, {"a": 0.5})


# --- coupling outputs and the device ---------------------------------------------

def test_alpha_force_and_stop_reaction(session):
    # Free motion: alpha is domega/dt, F_m = M_m / r_L, no stop reaction.
    params = dict(INVERSE, mode=1, phi_min=-0.3, phi_max=0.3)
    traj = session.simulate(params, 3.0, 0.001, ["omega", "alpha", "M_m", "F_m", "M_stop", "phi"],
                            inputs={"a": 0.5, "m": 30.0})
    free = np.abs(traj["phi"]) < 0.29
    dw = np.gradient(traj["omega"], traj.time)
    inner = free & (np.arange(len(free)) > 0) & (np.arange(len(free)) < len(free) - 1)
    np.testing.assert_allclose(traj["alpha"][inner], dw[inner], rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(traj["F_m"], traj["M_m"] / 0.065, rtol=1e-12)
    assert np.all(traj["M_stop"][free] == 0.0)
    # At the stop the reaction balances the net moment: alpha = 0.
    pinned = np.abs(traj["phi"]) >= 0.3
    assert pinned.any()
    M_load = TABLE2["r_load"] * 30.0 * 9.81
    i = np.flatnonzero(pinned)[-1]
    assert traj["alpha"][i] == 0.0
    assert traj["M_stop"][i] == pytest.approx(-(traj["M_m"][i] - M_load), rel=1e-12)
    # Inverse mode: alpha is the reference's.
    traj = session.simulate(INVERSE, 4.0, 0.5, ["alpha"], inputs={"m": 30.0})
    np.testing.assert_allclose(traj["alpha"], -TABLE2["A1"] * TABLE2["Omega"] ** 2
                               * np.sin(TABLE2["Omega"] * traj.time), atol=1e-12)
    # Isometric: the lock holds the muscle moment.
    out = session.final(dict(INVERSE, mode=2), 2.0, ["M_m", "M_stop"], inputs={"a": 1.0})
    assert out["M_stop"] == -out["M_m"]


def test_device_inertia_adds_to_the_body(session):
    base = session.final(dict(INVERSE, Theta=TABLE2["Theta"] + 0.87), 48.0,
                         ["reps", "t_exhausted", "fit"], inputs={"m": 39.0})
    with_device = session.final(dict(INVERSE, Theta_device=0.87), 48.0,
                                ["reps", "t_exhausted", "fit", "Theta_total"],
                                inputs={"m": 39.0})
    assert with_device["Theta_total"] == pytest.approx(TABLE2["Theta"] + 0.87, rel=1e-15)
    for name in ("reps", "t_exhausted", "fit"):
        assert with_device[name] == pytest.approx(base[name], rel=1e-12)
    assert with_device["reps"] < 10      # 10 repetitions for the body alone


def test_subject_from_shoulder_height_and_body_mass(session):
    """Theta and r_load left 0 follow Table 2 from h_S and m_P; set, they win."""
    h_S, m_P = 0.62, 81.0
    derived = dict(INVERSE, Theta=0.0, r_load=0.0, h_S=h_S, m_P=m_P)
    explicit = dict(INVERSE, Theta=0.26 * m_P * h_S ** 2, r_load=0.22 * h_S)
    a = session.final(derived, 40.0, ["fit", "a_peak", "Theta_total", "r_load_eff"],
                      inputs={"m": 35.0})
    b = session.final(explicit, 40.0, ["fit", "a_peak"], inputs={"m": 35.0})
    assert a["Theta_total"] == pytest.approx(0.26 * m_P * h_S ** 2, rel=1e-15)
    assert a["r_load_eff"] == pytest.approx(0.22 * h_S, rel=1e-15)
    assert a["fit"] == pytest.approx(b["fit"], rel=1e-14)
    assert a["a_peak"] == pytest.approx(b["a_peak"], rel=1e-14)
    # An explicit Theta wins over h_S and m_P.
    c = session.final(dict(explicit, h_S=0.4, m_P=150.0), 40.0, ["Theta_total", "r_load_eff"],
                      inputs={"m": 35.0})
    assert c["Theta_total"] == pytest.approx(0.26 * m_P * h_S ** 2, rel=1e-15)
    assert c["r_load_eff"] == pytest.approx(0.22 * h_S, rel=1e-15)


def test_defaults_do_not_add_a_hidden_load(session):
    """A master that couples a trainer through M_ext gets no extra own load."""
    session.start({"mode": 1})
    assert session.get(["m", "M_load"]) == {"m": 0.0, "M_load": 0.0}


# --- repetitions and failure in the dynamic mode ----------------------------------

def _drive_mode1_with_mode3(session, load, t_end, h=0.001):
    inv = session.simulate(INVERSE, t_end, h, ["a_req"], inputs={"m": load})
    a = np.clip(inv["a_req"], 0.0, 1.0)
    drive = 0.5 * (a[:-1] + a[1:])
    forward = dict(INVERSE, mode=1, omega0=TABLE2["A1"] * TABLE2["Omega"], dt_max=h)
    return session.simulate(forward, t_end, h, ["phi", "reps", "exhausted", "t_exhausted"],
                            inputs={"m": load, "a": drive[0]},
                            input_function=lambda t: {"a": drive[min(int(round(t / h)),
                                                                     len(drive) - 1)]})


def test_dynamic_mode_counts_repetitions(session):
    fwd = _drive_mode1_with_mode3(session, 30.0, 18.0)
    period = 2 * math.pi / TABLE2["Omega"]
    expected = np.floor(fwd.time / period + 1e-6)
    # Counted when phi rises through A0 after top and bottom: at each whole
    # period, give or take one sample around the crossing.
    mismatch = np.flatnonzero(fwd["reps"] != expected)
    assert fwd["reps"][-1] == 4
    assert all(abs(fwd.time[i] / period - round(fwd.time[i] / period)) < 0.002 for i in mismatch)
    assert not fwd["exhausted"].any() and np.all(fwd["t_exhausted"] == -1.0)


def test_dynamic_mode_failure_is_full_activation_that_does_not_lift(session):
    params = dict(INVERSE, mode=1, fail_time=0.5)
    # Far too heavy: the trunk sinks at a = 1 from the start.
    traj = session.simulate(params, 2.0, 0.01, ["exhausted", "t_exhausted", "phi"],
                            inputs={"a": 1.0, "m": 80.0})
    i = int(np.argmax(traj["exhausted"]))
    assert traj["exhausted"][-1] and traj.time[i] == pytest.approx(0.5, abs=0.02)
    assert traj["t_exhausted"][-1] == pytest.approx(0.0, abs=0.02)
    # Light: a = 1 lifts the trunk to the extension stop: no failure there.
    traj = session.simulate(params, 3.0, 0.01, ["exhausted", "phi"], inputs={"a": 1.0, "m": 5.0})
    assert traj["phi"][-1] == pytest.approx(0.7) and not traj["exhausted"].any()


def test_inverse_not_exhausted_sentinel(session):
    out = session.final(INVERSE, 8.0, ["exhausted", "t_exhausted"], inputs={"m": 20.0})
    assert out == {"exhausted": False, "t_exhausted": -1.0}


# --- eq. (7) and (8) agree on what extension does ------------------------------

def test_extension_shortens_the_extensors(session):
    """l = l0 - r_L phi: with l0 above l_opt the muscle gets closer to its
    optimum on extension (phi > 0), so the isometric moment there is larger."""
    mvc = dict(INVERSE, mode=2, fl_curve=True, l0=0.13, l_opt=0.12)
    up = session.final(dict(mvc, phi0=0.3), 1.0, ["M_m"], inputs={"a": 1.0})["M_m"]
    down = session.final(dict(mvc, phi0=-0.3), 1.0, ["M_m"], inputs={"a": 1.0})["M_m"]
    x_up = ((0.13 - 0.065 * 0.3) / 0.12 - 1) / 0.5
    x_down = ((0.13 + 0.065 * 0.3) / 0.12 - 1) / 0.5
    assert up / down == pytest.approx(math.exp(-x_up ** 2) / math.exp(-x_down ** 2), rel=1e-12)
    assert up > down


# --- messages -------------------------------------------------------------------

@pytest.mark.parametrize("name, value, text", [
    ("a", 1.0 + 1e-12, "a = 1.000000000001 is out of range; allowed: [0, 1]"),
    ("fit_min", float("nan"), "fit_min = nan is not a finite number; allowed: (0, 1)"),
    ("M_max", float("nan"), "M_max = nan is not a finite number; allowed: [1, 5000] N.m"),
    ("T_s", 0.0001234567891, None),
])
def test_messages_print_the_rejected_value_exactly(session, name, value, text):
    if text is None:               # allowed: accepted exactly as given
        session.start({name: value})
        assert session.get([name])[name] == value
        return
    with pytest.raises(FmuValueError) as err:
        session.start({name: value})
    assert str(err.value).endswith(text)


def test_large_start_time_keeps_full_accuracy(session):
    """Epoch-like clocks: local time is accumulated, not t - t_start."""
    out0 = session.final(INVERSE, 48.0, ["phi", "a_req", "fit"], inputs={"m": 39.0})
    t0 = 1.7e9
    session.start(INVERSE, {"m": 39.0}, start_time=t0)
    for _ in range(4800):
        session.step(0.01)
    out = session.get(["phi", "a_req", "fit", "t_exhausted"])
    assert out["phi"] == pytest.approx(out0["phi"], abs=1e-9)
    assert out["a_req"] == pytest.approx(out0["a_req"], rel=1e-9)
    assert out["t_exhausted"] == pytest.approx(t0 + 42.9826, abs=1e-3)


def test_mode1_initial_outputs_show_the_initial_acceleration(session):
    params = dict(INVERSE, mode=1)
    session.start(params, {"a": 0.0, "m": 39.0})
    out = session.get(["alpha", "M_stop"])
    assert out["alpha"] == pytest.approx(-TABLE2["r_load"] * 39.0 * 9.81 / TABLE2["Theta"],
                                         rel=1e-12)
    # At an end stop that the net moment pushes into, the stop holds it.
    session.start(dict(params, phi0=-0.7), {"a": 0.0, "m": 39.0})
    out = session.get(["alpha", "M_stop"])
    assert out["alpha"] == 0.0
    assert out["M_stop"] == pytest.approx(TABLE2["r_load"] * 39.0 * 9.81, rel=1e-12)


@pytest.mark.parametrize("mode, extra", [(1, dict(omega0=9.5)), (3, dict(Omega=30.0, A1=0.35)),
                                         (2, dict(fv_a0=-1.0))])
def test_force_velocity_factor_never_negative(session, mode, extra):
    """A muscle pulls, it never pushes: f_fv <= 0 where a mode meets it is refused."""
    params = dict(INVERSE, mode=mode, fv_curve=True, fv_bar=1.0, **extra)
    with pytest.raises(FmuError, match="force-velocity factor of eq. \\(8\\)"):
        session.start(params, {"a": 0.5 if mode != 3 else 0.0})


def test_reference_motion_touching_the_stop_is_accepted(session):
    """A0 + A1 = 0.15 + 0.55 rounds to 0.7000000000000001: still at the stop."""
    session.start(dict(INVERSE, A0=0.15, A1=0.55, phi_max=0.7), {"m": 10.0})
    session.step(1.0)
    assert session.get(["valid"])["valid"] is True


def test_failure_time_is_when_the_failed_effort_began(session):
    params = dict(INVERSE, mode=1, fail_time=0.5, dt_max=0.1)
    out = session.final(params, 2.0, ["exhausted", "t_exhausted"], inputs={"a": 1.0, "m": 80.0})
    assert out["exhausted"] and out["t_exhausted"] == 0.0


def test_dynamic_mode_accurate_moving_fast_through_a_narrow_force_length_curve(session):
    """The review's corner: eps = 0.03, omega0 = 40 rad/s, Theta = 0.3, M_max = 3000."""
    case = dict(fl_curve=True, fl_bar=1.0, epsilon=0.03, Theta=0.3, M_max=3000.0)
    params = dict(INVERSE, mode=1, phi_min=-math.pi, phi_max=math.pi, omega0=40.0, **case)
    t_end = 0.05
    ref = dynamic_reference(t_end, 0.5, m=35.0, omega0=40.0, **{k: case[k] for k in case})
    # Seen: 2e-9 rad and 6e-8 rad/s; without the sub-step limit from the pace
    # through the curve, 7e-8 rad and 1.9e-6 rad/s.
    for h in (t_end, 0.001):
        traj = session.simulate(params, t_end, h, ["phi", "omega"], inputs={"a": 0.5, "m": 35.0})
        assert traj["phi"][-1] == pytest.approx(ref[0], abs=2e-8), h
        assert traj["omega"][-1] == pytest.approx(ref[1], abs=3e-7), h
