"""The virtual N-RM test: LumbarExtensor, TrainerDevice and ActivationController
coupled by nrm's fixed-step master (nrm.experiments.virtual_test), all
through the FMUs built from the working tree."""

import math
import time

import numpy as np
import pytest

from nrm.experiments.cosim import Connection, System
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.experiments.virtual_test import (
    CONTROLLER, TRUNK, VirtualBench, virtual_nrm, virtual_test,
)
from nrm.frontends.paper import TABLE1, subject_for_row
from nrm.subject import PERSON2

#: The issue's hand trial: a cam whose arm shrinks by 20 %/rad, 20 N Coulomb
#: and 50 N.s/m viscous friction, and the stack's inertia.
HAND_TRIAL = {"cam_slope": -0.2, "F_coulomb": 20.0, "c_visc": 50.0, "stack_inertia": True}
OUT = [(TRUNK, "phi"), (TRUNK, "omega"), (TRUNK, "fit"), (CONTROLLER, "a")]


@pytest.fixture(scope="module")
def bench(native_fmu_path, native_trainer_path, native_controller_path):
    """The bench on the native FMUs, nrm's default kind (held equal to the
    Python FMUs by tests/test_native_fmu.py and test_native_trainer_controller.py)."""
    b = VirtualBench({"trunk": native_fmu_path, "trainer": native_trainer_path,
                      "controller": native_controller_path})
    yield b
    b.close()


@pytest.fixture(scope="module")
def alone(native_fmu_path, native_controller_path):
    """LumbarExtensor with its own load m and the same controller, whose
    M_resist is the trunk's own load moment M_load = r_load_eff m g."""
    s = System({TRUNK: native_fmu_path, CONTROLLER: native_controller_path}, [
        Connection((TRUNK, "phi"), (CONTROLLER, "phi")),
        Connection((TRUNK, "omega"), (CONTROLLER, "omega")),
        Connection((TRUNK, "M_load"), (CONTROLLER, "M_resist")),
        Connection((CONTROLLER, "a"), (TRUNK, "a"))])
    yield s
    s.close()


def run_alone(alone, bench, load, h, stop_time, theta_device=0.0):
    p = bench.parameters(PERSON2, load)
    trunk = dict(p[TRUNK], m=load, Theta_device=theta_device)
    ctl = dict(p[CONTROLLER], Theta=PERSON2.parameter("Theta") + theta_device)
    alone.parameters = {TRUNK: trunk, CONTROLLER: ctl}
    return alone.run(stop_time, h, OUT)


def run_coupled(bench, load, h, stop_time, trainer=None):
    bench.system.parameters = bench.parameters(PERSON2, load, trainer=trainer)
    return bench.system.run(stop_time, h, OUT)


def on_grid(result, grid):
    idx = np.searchsorted(result.time, grid - 1e-9)
    assert np.allclose(result.time[idx], grid, atol=1e-9)
    return {k: v[idx] for k, v in result.values.items()}


def deviation(a, b, grid):
    """max |phi| [rad] and max |fit| differences of two runs on ``grid``."""
    x, y = on_grid(a, grid), on_grid(b, grid)
    return (float(np.max(np.abs(x[(TRUNK, "phi")] - y[(TRUNK, "phi")]))),
            float(np.max(np.abs(x[(TRUNK, "fit")] - y[(TRUNK, "fit")]))))


# --- coupling checks ----------------------------------------------------------------

def test_the_master_hands_the_initial_motion_over_in_initialization_mode(bench):
    """FMI 2.0 practice: connected values are exchanged in initialization
    mode. The trunk reports its start (phi0, omega0) there already, System.start
    hands it to the controller before fmi2ExitInitializationMode, and the
    controller freezes the PD term of that motion for the first step: the trunk
    starts on the reference (phi0 = A0, omega0 = A1 Omega), so the PD term is 0
    and a = a_ff; phi, omega set afterwards do not change a before the step."""
    params = bench.parameters(PERSON2, 20.0)
    trunk = bench.system.sessions[TRUNK]
    trunk.enter_initialization(params[TRUNK])
    start = trunk.get(["phi", "omega"])
    trunk.exit_initialization()
    assert start == {"phi": params[TRUNK]["phi0"], "omega": params[TRUNK]["omega0"]}
    assert start["omega"] != 0.0
    bench.system.parameters = params
    bench.system.start()
    ctl = bench.system.sessions[CONTROLLER]
    first = ctl.get(["phi", "omega", "a", "a_ff"])
    assert (first["phi"], first["omega"]) == (start["phi"], start["omega"])
    assert 0.0 < first["a"] < 1.0
    assert first["a"] == pytest.approx(first["a_ff"], rel=1e-12)
    ctl.set({"phi": start["phi"] - 0.2, "omega": -0.3})
    assert ctl.get(["a", "a_ff"]) == {"a": first["a"], "a_ff": first["a_ff"]}


def test_ideal_trainer_gives_the_own_load_motion(bench, alone):
    """Person 2, 39 kg, 8 s (two repetitions). The ideal trainer's M_load
    is r0 m_stack g bit for bit and constant, so holding it over a step
    adds nothing: at the same coupling step the coupled system (trunk m =
    0, M_ext = trainer.M_load, controller M_resist = trainer.M_load) and the
    stand-alone trunk with its own load m under the same controller give
    identical phi, omega, fit and a (measured difference 0 at 5 and 20 ms;
    tolerance 1e-12).

    What does depend on the step is the master's zero-order hold of the
    controller's output. Against the stand-alone run at 1 ms the coupled
    run converges in first order (measured max |phi| / |fit| deviations on
    a 0.1 s grid over 24 s: 2 ms 2.1e-5 rad / 1.3e-7, 5 ms 8.3e-5 / 5.2e-7,
    10 ms 1.8e-4 / 1.2e-6, 20 ms 3.8e-4 / 2.6e-6, 50 ms 9.2e-4 / 7.4e-6;
    the maxima fall into the first 8 s, which the test runs);
    asserted: deviation <= 0.025 rad/s * h in phi and 2e-4 /s * h in fit,
    and shrinking with h, at least 3x from 20 to 5 ms.
    """
    load, stop = 39.0, 8.0
    grid = np.arange(0.0, stop + 1e-9, 0.1)
    for h in (0.005, 0.02):
        a, b = run_coupled(bench, load, h, stop), run_alone(alone, bench, load, h, stop)
        for key in OUT:
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-12, err_msg=str(key))
    reference = run_alone(alone, bench, load, 0.001, stop)
    devs = {}
    for h in (0.005, 0.01, 0.02):
        devs[h] = deviation(run_coupled(bench, load, h, stop), reference, grid)
        assert devs[h][0] <= 0.025 * h and devs[h][1] <= 2e-4 * h, (h, devs[h])
    assert devs[0.005][0] < devs[0.02][0] / 3 and devs[0.005][1] < devs[0.02][1] / 3, devs
    print(f"\ncoupled vs stand-alone at 1 ms (phi rad, fit): {devs}")


def test_stack_inertia_through_M_load_converges_to_Theta_device(bench, alone):
    """The one trainer term a step can delay: the stack's inertia. With
    stack_inertia the trainer adds m_stack r0^2 alpha to M_load from the
    trunk's alpha at the communication point (one step late); the
    stand-alone trunk carries the same 0.873 kg.m2 exactly in Theta_device
    (and the controller's nominal Theta with it). The difference is the
    coupling error, first order in the step: measured max |phi| / |fit|
    deviation over 24 s at the same step: 1 ms 4.4e-7 rad / 5.9e-7, 2 ms
    8.8e-7 / 1.2e-6, 5 ms 2.2e-6 / 2.9e-6, 20 ms 8.5e-6 / 1.2e-5, 50 ms
    2.0e-5 / 2.9e-5 (the maxima fall into the first 8 s, which the test
    runs).
    Asserted: <= 6e-4 /s * h in phi and 8e-4 /s * h in fit, and 3x
    smaller at 5 ms than at 20 ms."""
    load, stop = 39.0, 8.0
    grid = np.arange(0.0, stop + 1e-9, 0.1)
    theta_stack = load * PERSON2.parameter("r_load") ** 2
    devs = {}
    for h in (0.002, 0.005, 0.02):
        a = run_coupled(bench, load, h, stop, {"stack_inertia": True})
        b = run_alone(alone, bench, load, h, stop, theta_device=theta_stack)
        devs[h] = deviation(a, b, grid)
        assert devs[h][0] <= 6e-4 * h and devs[h][1] <= 8e-4 * h, (h, devs[h])
    assert devs[0.005][0] < devs[0.02][0] / 3 and devs[0.005][1] < devs[0.02][1] / 3, devs
    print(f"\ninertia through M_load vs Theta_device (phi rad, fit): {devs}")


@pytest.mark.parametrize("load, trainer", [(48.0, None), (42.0, HAND_TRIAL)],
                         ids=["ideal-48kg", "hand-trial-42kg"])
def test_same_answer_at_1_5_and_20_ms(bench, load, trainer):
    """Person 2, saturation criterion: the repetitions are the same and the
    end of the set agrees within 0.02 s at coupling steps of 1, 5 and 20
    ms (ideal trainer: within 1 ms). Measured: ideal trainer at 48 kg 2
    repetitions, ending at 10.78004 s (spread 1.3e-5 s: the criterion
    depends on the trunk only through the fitness); the hand-trial
    trainer at 42 kg 3 repetitions, ending at 15.000 s at all three steps,
    at 39 kg 4 ending 19.061 / 19.065 / 19.060 s at 1 / 5 / 20 ms (the
    stack's Coulomb friction changes sign at the bottom turning point,
    M_load and with it a_ff jump there, and the jump is seen at a
    communication point, so the end time can move by a step)."""
    results = {h: virtual_test(PERSON2, load, trainer=trainer, step=h, max_reps=30,
                               bench=bench) for h in (0.001, 0.005, 0.02)}
    reps = {h: r.reps for h, r in results.items()}
    ends = {h: r.t_end for h, r in results.items()}
    assert len(set(reps.values())) == 1, reps
    spread = 0.001 if trainer is None else 0.02
    assert max(ends.values()) - min(ends.values()) <= spread, ends
    assert all(r.cause == "saturation" for r in results.values())
    print(f"\n{load} kg {trainer}: reps {reps}, t_end {ends}")


# --- the virtual N-RM against the inversion --------------------------------------------

def test_virtual_nrm_agrees_with_the_inversion_for_table1(bench, session):
    """The nine Table 1 subjects of `nrm paper` (m_P = 60 kg, h_S calibrated to
    the published m~), ideal trainer, stop = saturation, N = 10: the virtual
    N-RM agrees with the inversion-based iterative N-RM (simulated_nrm) to
    well within the issue's 3 %.

    Measured gaps with both searches at 0.001 kg (midpoints of the final
    brackets, 10 ms and 50 ms steps alike): persons 1-9 +0.0006, +0.0007,
    -0.0003 (+0.0007 at 50 ms), +0.0005, +0.0001 (+0.0008), -0.0005
    (-0.0010), +0.0011 (-0.0015), +0.0004, +0.0001 (-0.0015) %: at the
    searches' resolution. Both criteria evaluate eq. (16)/(18) along
    phi_ref; the closed loop enters through fit_est, which integrates
    the commanded activation (feed-forward plus a small PD correction)
    instead of a_req, and through the controller's second saturation
    condition (the unclipped command a_ff + a_fb reaching 1), which with
    the matching nominal model ends no set before a_ff does. Printed gaps
    of this run (50 ms, 0.05 kg) with that condition: persons 1-9 +0.000,
    +0.000, +0.000, +0.000, +0.000, -0.061, +0.000, -0.097, -0.085 %.

    Run here at a 50 ms step with a 0.05 kg tolerance, starting from the
    inversion's answer: 2-3 sets per subject, about 8 s for all nine. The
    virtual N-RM lies in [inversion - 0.01 kg, inversion + 0.05 kg]
    (asserted: within 3 % and within 0.06 kg)."""
    t0 = time.perf_counter()
    gaps = {}
    for row in TABLE1:
        subject = subject_for_row(row)
        inv = simulated_nrm(subject, 10, session=session)
        v = virtual_nrm(subject, 10, step=0.05, tolerance=0.05, start_kg=inv.load_kg,
                        bench=bench)
        assert v.feasible and v.bracket[1] - v.bracket[0] <= 0.05
        gaps[row[0]] = v.load_kg / inv.load_kg - 1.0
        assert abs(gaps[row[0]]) < 0.03, (row[0], v.load_kg, inv.load_kg)
        assert abs(v.load_kg - inv.load_kg) <= 0.06, (row[0], v.load_kg, inv.load_kg)
    elapsed = time.perf_counter() - t0
    print(f"\ngaps [%]: {', '.join(f'{p}: {100 * g:+.3f}' for p, g in gaps.items())}; "
          f"{elapsed:.1f} s")


def test_virtual_nrm_search_uses_the_continuous_end_time(bench):
    """Person 3 of Table 1 on a trainer with 20 N Coulomb friction, the
    search started from the ideal trainer's (inversion) 10-RM, 31.0 kg,
    about 3 % too heavy: the search steers by an activation excess that
    is continuous in the load (measured a_ff_peak - 1 where the set reached
    N, else estimated from the exact end time of the set, see
    saturation_excess) and needs 7 sets for the 10-RM, 30.06 kg. Measured
    with the failing sets' excess replaced by the missing repetitions times
    0.05: 9 sets; by a constant: 18. The bracket's ends are decided by the
    repetitions reached."""
    subject = subject_for_row(TABLE1[2])
    v = virtual_nrm(subject, 10, trainer={"F_coulomb": 20.0}, step=0.05, tolerance=0.02,
                    bench=bench)
    assert v.start_kg == pytest.approx(31.0, abs=0.1)
    assert v.load_kg == pytest.approx(30.06, abs=0.05)
    assert v.evaluations <= 8, v.trials
    by_load = {t.load_kg: t.reps for t in v.trials}
    assert by_load[v.bracket[0]] >= 10 and by_load[v.bracket[1]] < 10
    assert v.bracket[1] - v.bracket[0] <= 0.02


# --- the therapist's criterion ---------------------------------------------------------

def test_rom_criterion_moves_the_nrm_up(bench):
    """Person 2, N = 10, 50 ms, 0.05 kg: the therapist's criterion (the trunk misses
    the range by more than 5 deg) ends the set later than saturation, so its
    N-RM is heavier. Measured (20 ms, 0.02 kg): saturation 39.16 kg, rom
    40.94-40.97 kg (+4.6 %; with 2 deg tolerance 40.52 kg, +3.5 %; 1 deg
    40.18, 10 deg 41.13); Table 1's nine subjects +2.8 to +9.4 %. At 50 ms
    the rom N-RM moves by less than 0.02 kg.

    Why: at the rom N-RM the motion needs more than the muscle has (a_ff
    peaks at 1.047) and the activation sits at 1 for about 7 s of the set,
    but the fatigued muscle can still hold the load statically (r m g /
    (M_max f_fv fit) stays at or below 0.95): the trunk overshoots the
    bottom (to about -24 deg), lags and catches up, and still reaches the
    range within the tolerance. Asserted: rom N-RM 1-10 % above the
    saturation N-RM, a smaller tolerance gives a lighter N-RM, and at the
    rom N-RM a_ff > 1, static need < 1, the trunk below -A1 but within the
    tolerance."""
    sat = virtual_nrm(PERSON2, 10, step=0.05, tolerance=0.05, bench=bench)
    rom = virtual_nrm(PERSON2, 10, stop="rom", step=0.05, tolerance=0.05, bench=bench)
    rom2 = virtual_nrm(PERSON2, 10, stop="rom", rom_tolerance_deg=2.0, step=0.05,
                       tolerance=0.05, bench=bench)
    shift = rom.load_kg / sat.load_kg - 1.0
    assert 0.01 < shift < 0.10, (sat.load_kg, rom.load_kg)
    assert sat.load_kg < rom2.load_kg < rom.load_kg, (sat.load_kg, rom2.load_kg, rom.load_kg)
    r = virtual_test(PERSON2, rom.load_kg, stop="rom", step=0.05, max_reps=10, bench=bench)
    assert r.reps == 10 and r.cause == "max_reps"
    p = PERSON2.fmu_parameters()
    static = p["r_load"] * rom.load_kg * p["g"] / (p["M_max"] * p["fv_bar"]
                                                   * r.trajectories.fit)
    lowest = float(np.min(r.trajectories.phi))
    assert r.a_ff_peak > 1.01
    assert np.max(static) < 1.0
    assert -p["A1"] - math.radians(5.0) < lowest < -p["A1"] - math.radians(1.0)
    print(f"\nsaturation {sat.load_kg:.3f} kg ({sat.evaluations} sets), rom {rom.load_kg:.3f} kg "
          f"({rom.evaluations} sets, {100 * shift:+.2f} %), rom 2 deg {rom2.load_kg:.3f} kg; "
          f"a_ff_peak {r.a_ff_peak:.4f}, static need <= {np.max(static):.3f}, "
          f"lowest {math.degrees(lowest):.2f} deg")


# --- trainer effects -------------------------------------------------------------------

@pytest.mark.parametrize("factor", [0.5, 1.5])
def test_a_mismatched_nominal_model_lifts_the_set_at_the_documented_step(bench, factor):
    """The documented safe corner (ActivationController documentation, the
    step when the nominal model is uncertain): with the controller's nominal
    M_max half or 1.5 times the trunk's, h = 0.02 s still lifts person 2's
    four repetitions at 20 kg with the rom criterion (at 0.1 s both fail)."""
    m_max = PERSON2.parameter("M_max")
    assert m_max == 119.82                      # Table 1, person 2
    r = virtual_test(PERSON2, 20.0, stop="rom", max_reps=4, step=0.02,
                     controller={"M_max": factor * m_max}, bench=bench)
    assert (r.reps, r.cause) == (4, "max_reps")


def test_trainer_effects_lower_the_repetitions(bench):
    """Person 2 at 39 kg (their 10-RM), saturation criterion, 20 ms. The
    issue's hand trial took the set from 10 repetitions to 4 (cam arm -20
    %/rad, 20 N Coulomb, 50 N.s/m viscous, stack inertia) and the stack's
    reflected inertia alone (0.87 kg.m2) to 8. Measured here: ideal 10
    (ends 42.98 s); stack inertia 8 (34.95 s); hand trial 4 (19.06 s);
    Coulomb 20 N alone 6 (27.12 s); the cam alone 6 (26.68 s); viscous 50
    N.s/m alone 10 (43.00 s: the stack stands still at the bottom turning
    point, where the activation peaks); a cam whose arm grows by 20 %/rad
    instead lowers the moment at the bottom: 30 and more (max_reps). The
    inertia in the trunk's Theta_device instead of the trainer gives the
    same 8 repetitions, ending within 0.01 s."""
    reps, ends = {}, {}
    cases = {"ideal": None, "inertia": {"stack_inertia": True}, "hand": HAND_TRIAL,
             "coulomb": {"F_coulomb": 20.0}, "cam": {"cam_slope": -0.2},
             "viscous": {"c_visc": 50.0}, "cam+": {"cam_slope": 0.2}}
    for name, trainer in cases.items():
        r = virtual_test(PERSON2, 39.0, trainer=trainer, step=0.02, max_reps=20, bench=bench)
        reps[name], ends[name] = r.reps, r.t_end
    assert reps["ideal"] == 10
    assert 7 <= reps["inertia"] <= 9
    assert 3 <= reps["hand"] <= 5
    for name in ("coulomb", "cam"):
        assert reps[name] < reps["ideal"], name
    assert reps["hand"] < min(reps["coulomb"], reps["cam"], reps["inertia"])
    assert reps["viscous"] == reps["ideal"]
    assert reps["cam+"] > reps["ideal"]
    trunk = virtual_test(PERSON2, 39.0, trainer={"stack_inertia": True}, inertia="trunk",
                         step=0.02, max_reps=20, bench=bench)
    assert trunk.theta_device == pytest.approx(39.0 * PERSON2.parameter("r_load") ** 2)
    assert trunk.reps == reps["inertia"] and abs(trunk.t_end - ends["inertia"]) < 0.01
    print(f"\nreps at 39 kg: {reps}\nend times [s]: "
          f"{ {k: round(v, 3) for k, v in ends.items()} }")


def test_bad_arguments_are_clear_errors(bench):
    with pytest.raises(ValueError, match="step"):
        virtual_test(PERSON2, 39.0, step=0.0, bench=bench)
    with pytest.raises(ValueError, match="m_stack is the load"):
        virtual_test(PERSON2, 39.0, trainer={"m_stack": 30.0}, bench=bench)
    with pytest.raises(ValueError, match="no parameter 'friction'; allowed: r0"):
        virtual_test(PERSON2, 39.0, trainer={"friction": 3.0}, bench=bench)
    with pytest.raises(ValueError, match="stop"):
        virtual_nrm(PERSON2, 10, stop="therapist", bench=bench)
    with pytest.raises(ValueError, match="constant arm"):
        virtual_test(PERSON2, 39.0, trainer={"cam_slope": 0.1}, inertia="trunk", bench=bench)


def test_sigterm_cleans_up_and_says_so(fmu_path, trainer_path, controller_path, tmp_path):
    """A plain ``timeout`` (SIGTERM) mid-run: one line, exit 143, and no
    extraction folder left in the temporary folder. On the Python FMUs,
    whose set of 50 repetitions at 10 ms is sure to be still running when
    the signal comes."""
    import os
    import signal
    import subprocess
    import sys
    import time
    env = dict(os.environ, TMPDIR=str(tmp_path), NRM_FMU_DIR=str(fmu_path.parent),
               NRM_FMU=str(fmu_path), NRM_FMU_KIND="python")
    proc = subprocess.Popen(
        [sys.executable, "-m", "nrm.frontends.cli", "virtual-test", "--m-max", "119.82",
         "--t-fat", "6.99", "--fit-min", "0.58", "--shoulder-height", "0.68",
         "--body-mass", "60", "--load", "5", "--max-reps", "50", "--step", "0.01"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0     # wait until the FMUs are extracted
    while not any(tmp_path.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)                         # and the set is running
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["nrm: terminated"], err
    assert list(tmp_path.iterdir()) == []
