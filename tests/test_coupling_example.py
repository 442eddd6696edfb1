"""The device engineer's coupling example, examples/couple_trainer_fmpy.py.

The example couples LumbarExtensor (mode 1, own load m = 0) through plain
fmpy calls with a weight-stack trainer (M_ext) and a PD + feed-forward
activation controller. Each test runs it as a subprocess against the FMU
built from the working tree, as a partner would run it: the native FMU,
nrm's default kind (held equal to the Python FMU by tests/test_native_fmu.py),
and the Python FMU as well where what is checked is the FMU's own behaviour
(its messages, its extraction folder).
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from spawned import spawned

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "couple_trainer_fmpy.py"

# Person 2 of the paper with h_S = 0.68 m, m_P = 60 kg and Table 2, written
# again here (the FMU's defaults) for the independent references below.
H_S, M_P = 0.68, 60.0
THETA, R_LOAD = 0.26 * M_P * H_S ** 2, 0.22 * H_S
M_MAX, FIT_MIN, T_FAT, T_REC, FV, G = 119.82, 0.58, 6.99, 69.9, 0.9, 9.81
PHI_MIN = -0.7


@pytest.fixture(params=["native", "python"])
def either_fmu(request):
    """The LumbarExtensor FMU of each kind built from the working tree."""
    return request.getfixturevalue("native_fmu_path" if request.param == "native"
                                   else "fmu_path")

# The trainer of the coupling-step study: 47 kg on a cam with friction.
TRAINER = ["--load", "47", "--friction", "15", "--viscous", "5", "--cam-slope", "0.3"]


def run_example(native_fmu_path, tmp_path, *args):
    """Run the example; returns (summary dict, trajectory as a structured array)."""
    return run_examples(native_fmu_path, tmp_path, args)[0]


def run_examples(native_fmu_path, tmp_path, *arg_lists):
    """Run the example once per list of arguments, each in its own process
    and all at once; returns their (summary, trajectory) in that order."""
    return start_examples(native_fmu_path, tmp_path, *arg_lists)()


def start_examples(native_fmu_path, tmp_path, *arg_lists):
    """:func:`run_examples` started: ``results()`` waits for them."""
    first = len(list(tmp_path.glob("run*.stdout")))     # made at once, unlike the CSVs
    runs = []
    for i, args in enumerate(arg_lists):
        out = tmp_path / f"run{first + i}.csv"
        cmd = [sys.executable, str(EXAMPLE), "--fmu", str(native_fmu_path), "--json", "-o",
               str(out), *map(str, args)]
        stdout, stderr = (tmp_path / f"run{first + i}.{s}" for s in ("stdout", "stderr"))
        with open(stdout, "w") as o, open(stderr, "w") as e:   # files: no pipe to fill
            runs.append((cmd, out, stdout, stderr,
                         spawned(subprocess.Popen(cmd, stdout=o, stderr=e, text=True,
                                                  cwd=tmp_path))))

    def results():
        done = []
        for cmd, out, stdout, stderr, proc in runs:
            proc.wait(timeout=600)
            assert proc.returncode == 0, f"{' '.join(cmd[1:])}\n{stderr.read_text()[-3000:]}"
            done.append((json.loads(stdout.read_text()),
                         np.genfromtxt(out, delimiter=",", names=True)))
        return done
    return results


def at(traj, grid):
    """Rows of ``traj`` at the times ``grid`` (which must be sample times)."""
    idx = np.searchsorted(traj["time"], grid - 1e-9)
    assert np.allclose(traj["time"][idx], grid, atol=1e-9)
    return traj[idx]


# --- ideal trainer = the FMU's own load ------------------------------------------

@pytest.mark.parametrize("load", [39.0, 47.0])
def test_ideal_trainer_through_M_ext_equals_the_own_load(native_fmu_path, tmp_path, load):
    """No friction, constant arm r0 = r_load_eff, no stack inertia: M_ext =
    r_load_eff m g, so the loop with the load in M_ext (FMU m = 0) and the
    loop with the load in the FMU's input m (M_ext = 0) must give the same
    motion. The only difference is where the product r m g is rounded
    (r (m g) in the script, (r m) g in the FMU): one ulp of the moment,
    1e-14 N.m. The closed loop is stable, so that does not grow; measured
    differences are 0 at 39 kg and below 1e-14 at 47 kg. 1e-9 leaves room
    for another platform's libm and still catches any real difference (a
    wrong sign, arm or unit of M_ext changes phi by more than 0.1 rad).

    At 39 kg (the paper's 10-RM of person 2) the closed loop is also the
    paper's constant-load case: its activation is mode 3's a_req (eqs.
    16-18) within 4.1e-4, phi within 1.1e-4 rad and the fitness within
    7e-7, and the activation first reaches 1 at 42.980 s, where mode 3
    reports exhaustion (42.983 s; 10 repetitions). The deviations are
    the 5 ms sampling of the controller, tolerances 1e-3, 3e-4 rad, 2e-6.
    """
    common = ["--ideal", "--load", load, "--stop-time", 60]
    pending = start_examples(native_fmu_path, tmp_path, common, [*common, "--load-via", "m"])
    if load == 39.0:
        # The paper's constant-load case: mode 3 of the same FMU, plain
        # fmpy (here while the example runs).
        from fmpy import simulate_fmu
        inv = simulate_fmu(str(native_fmu_path), start_values={"mode": 3, "m": load},
                           stop_time=60.0, output_interval=0.005,
                           output=["a_req", "fit", "phi", "t_exhausted", "reps"])
    (via_mext, a), (via_m, b) = pending()
    assert np.all(a["m"] == 0.0) and np.all(a["M_ext"] > 0.0)
    assert np.all(b["m"] == load) and np.all(b["M_ext"] == 0.0)
    np.testing.assert_allclose(a["M_ext"], R_LOAD * load * G, rtol=1e-12)
    for name in ("phi", "omega", "alpha", "fit", "a", "M_m", "M_stop"):
        np.testing.assert_allclose(a[name], b[name], rtol=1e-9, atol=1e-9, err_msg=name)
    for name in ("reps", "exhausted"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    for name in ("reps", "exhausted", "t_exhausted", "fit", "t_saturated"):
        assert via_mext[name] == pytest.approx(via_m[name], rel=1e-9, abs=1e-9), name
    if load == 47.0:
        assert via_mext["exhausted"] and via_mext["reps"] == 3
        return

    t_exh = inv["t_exhausted"][-1]
    assert t_exh == pytest.approx(42.983, abs=1e-3) and inv["reps"][-1] == 10
    before = a["time"] < t_exh
    assert len(inv) == len(a)
    assert np.max(np.abs(a["a"] - inv["a_req"])[before]) < 1e-3
    assert np.max(np.abs(a["phi"] - inv["phi"])[before]) < 3e-4
    assert np.max(np.abs(a["fit"] - inv["fit"])[before]) < 2e-6
    assert t_exh - 0.005 <= via_mext["t_saturated"] <= t_exh


# --- coupling step ---------------------------------------------------------------

STEPS_MS = (1, 5, 20, 50)


@pytest.mark.parametrize("inertia, safe_ms, unsafe_ms", [("theta", 150, 200),
                                                          ("mext", 100, 150)])
def test_coupling_step_study(native_fmu_path, tmp_path, inertia, safe_ms, unsafe_ms):
    """The same closed loop (47 kg on a cam, k_cam = 0.3/rad, F_c = 15 N,
    c = 5 N.s/m; the trunk fails in the 5th repetition) at coupling steps
    of 1, 5, 20 and 50 ms over 24 s gives the same 4 repetitions and
    failure. Differences to the 1 ms run (max over the run, on a 0.1 s
    grid; 0.3 s for 150 ms, 0.2 s for 200 ms), the tracking error before
    fatigue saturates the activation (t < 10 s) and how often the
    activation reverses its direction from one step to the next:

    =======  =========  ===========  =========  ======  ===========  ======
    inertia  step [ms]  |dphi| rad   |dfit|     t_exh   track [rad]  flips
    =======  =========  ===========  =========  ======  ===========  ======
    theta       1       0            0          16.855  2.0e-5       0.00
    theta       5       1.46e-3      1.05e-5    16.855  1.0e-4       0.00
    theta      20       6.97e-3      4.99e-5    16.850  3.9e-4       0.01
    theta      50       1.82e-2      1.28e-4    16.850  9.2e-4       0.03
    theta     100       3.77e-2      2.57e-4    16.850  1.6e-3       0.07
    theta     150       5.78e-2      3.59e-4    16.860  2.2e-3       0.14
    theta     200       1.22e-1      2.44e-3    17.200  1.2e-1       0.90
    mext        5       1.08e-3      7.95e-6    16.855  7.7e-5       0.00
    mext       20       5.16e-3      3.77e-5    16.860  3.0e-4       0.01
    mext       50       1.34e-2      9.67e-5    16.850  6.8e-4       0.03
    mext      100       2.76e-2      1.94e-4    16.850  1.1e-3       0.07
    mext      150       3.86e-2      1.77e-3    16.890  4.4e-2       0.98
    =======  =========  ===========  =========  ======  ===========  ======

    First order in the step (the inputs are held over a step: explicit
    co-simulation; the FMU itself is exact or RK4 inside the step): dphi/h
    is 0.29, 0.35, 0.36 rad/s at 5, 20, 50 ms (theta). Tolerances at
    <= 50 ms: phi 0.025 rad (1.4 deg, well inside the 5 deg rep_tolerance
    that decides whether a repetition counts), fitness 2e-4 (0.05 % of the
    fatigue range 1 - fit_min), t_exhausted two steps (the table's t_exh
    predate issue 15's failure criterion, which flags 16.23 s at 1 ms).

    Largest safe step: with the stack inertia in Theta_device ("theta")
    150 ms, still on the first-order trend; 200 ms is not: the sampled PD
    loop is unstable for wn h > 1 (wn = 6 rad/s: 167 ms), a limit cycle
    held only by the clipping of a to [0, 1] (the repetitions even stay
    4, so counting them is no safety check). With the stack inertia through
    M_ext from alpha, one step late ("mext"): 100 ms safe, 150 ms not (the
    limit lies between 120 and 125 ms). The limit is the master's
    controller and coupling, not the FMU's integration.
    """
    steps = STEPS_MS + (safe_ms, unsafe_ms)
    runs = dict(zip(steps, run_examples(native_fmu_path, tmp_path, *(
        [*TRAINER, "--inertia", inertia, "--stop-time", 24, "--step", ms / 1000]
        for ms in steps))))
    ref_summary, ref = runs[1]
    assert ref_summary["reps"] == 4 and ref_summary["exhausted"]

    def differences(ms, grid_step):
        grid = np.round(np.arange(0.0, 24.0 + 1e-9, grid_step), 9)
        x, y = at(runs[ms][1], grid), at(ref, grid)
        return (np.max(np.abs(x["phi"] - y["phi"])), np.max(np.abs(x["fit"] - y["fit"])))

    errors = {}
    for ms in STEPS_MS:
        summary, _ = runs[ms]
        assert summary["reps"] == ref_summary["reps"], ms
        assert summary["exhausted"] == ref_summary["exhausted"], ms
        # Since the failure criterion asks that the trunk cannot coast to
        # the top (issue 15) it reads the acceleration, which the held
        # inputs disturb: the failure moves by up to two steps (50 ms:
        # 16.30 and 16.25 s against 16.23 s at 1 ms).
        assert summary["t_exhausted"] == pytest.approx(
            ref_summary["t_exhausted"], abs=max(0.02, 2 * ms / 1000)), ms
        errors[ms] = differences(ms, 0.1)
        assert errors[ms][0] <= 0.025, (ms, errors[ms])
        assert errors[ms][1] <= 2e-4, (ms, errors[ms])
    # Shrinks with the step, at least about in proportion (first order).
    for small, big in zip(STEPS_MS[1:], STEPS_MS[2:]):
        for k in (0, 1):
            assert errors[small][k] < errors[big][k] * (small / big) * 1.5, (small, big, errors)

    def tracking(ms):
        """Tracking error before fatigue saturates the activation (t < 10 s)
        and how often the activation reverses its direction from step to step."""
        traj = runs[ms][1]
        early = traj[traj["time"] < 10.0]
        da = np.diff(early["a"])
        return (np.max(np.abs(early["phi"] - early["phi_ref"])),
                np.mean(np.sign(da[1:]) != np.sign(da[:-1])))

    # The largest safe step: same result, on the first-order trend.
    summary, _ = runs[safe_ms]
    assert (summary["reps"], summary["exhausted"]) == (4, True)
    # The failure criterion's acceleration at the largest safe step: 150 ms
    # flags 16.65 s against 16.23 s (three steps).
    assert summary["t_exhausted"] == pytest.approx(ref_summary["t_exhausted"],
                                                   abs=3 * safe_ms / 1000)
    phi_err = differences(safe_ms, 0.3)[0]
    assert phi_err < 1.3 * errors[50][0] * safe_ms / 50, (phi_err, errors[50])
    track, flips = tracking(safe_ms)
    assert track < 0.005 and flips < 0.2, (track, flips)
    # The first unsafe one: a limit cycle.
    track, flips = tracking(unsafe_ms)
    assert track > 0.04 and flips > 0.5, (track, flips)


# --- open loop -------------------------------------------------------------------

def _open_loop_reference(a, load, t_end=10.0):
    """Time at which the trunk, from rest at phi = 0 with a held constant,
    reaches the flexion stop: eqs. (6), (9), (10) with scipy."""
    def rhs(t, y):
        phi, omega, fit = y
        M_m = M_MAX * a * fit * 1.0 * FV
        return [omega, (M_m - R_LOAD * load * G) / THETA,
                (FIT_MIN - fit) * a / T_FAT + (1 - fit) * (1 - a) / T_REC]

    def at_stop(t, y):
        return y[0] - PHI_MIN
    at_stop.terminal, at_stop.direction = True, -1
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 1.0], method="DOP853", rtol=1e-12,
                    atol=1e-12, events=at_stop)
    return float(sol.t_events[0][0])


@pytest.mark.parametrize("a, t_expected", [(0.53, 2.552), (0.55, 4.365)])
def test_open_loop_drifts_to_the_flexion_stop(native_fmu_path, tmp_path, a, t_expected):
    """Constant activation, 39 kg own load, from rest at phi = 0: the trunk
    reaches the flexion end stop (-0.7 rad) after 2.552 s at a = 0.53 and
    4.365 s at a = 0.55. The balance at the start is a = 0.5307; 0.55 first
    lifts the trunk, but fatigue lowers M_m and it comes down. With
    constant f_fl the muscle moment has no stiffness in phi: no constant
    activation holds the trunk, so the model needs closed-loop control (the
    other tests' controller tracks to 1e-4 rad). The stop then holds the
    trunk: omega = alpha = 0, M_stop = M_load - M_m > 0 (it extends).
    """
    t_ref = _open_loop_reference(a, 39.0)
    assert t_ref == pytest.approx(t_expected, abs=1e-3) and t_ref < 5.0
    h = 0.001
    summary, traj = run_example(native_fmu_path, tmp_path, "--ideal", "--load-via", "m", "--load", 39,
                                "--open-loop", a, "--param", "omega0=0", "--stop-time", 6,
                                "--step", h)
    assert traj["phi"][0] == 0.0 and traj["omega"][0] == 0.0 and np.all(traj["a"] == a)
    i = int(np.argmax(traj["phi"] <= PHI_MIN))
    assert traj["phi"][i] == PHI_MIN
    assert t_ref - 1e-9 <= traj["time"][i] <= t_ref + h + 1e-9, (traj["time"][i], t_ref)
    held = traj[i:]
    assert np.all(held["phi"] == PHI_MIN) and np.all(held["omega"] == 0.0)
    assert np.all(held["alpha"] == 0.0)
    np.testing.assert_allclose(held["M_stop"], R_LOAD * 39.0 * G - held["M_m"], rtol=1e-9)
    assert np.all(held["M_stop"] > 0.0)
    # Full activation is never reached, so mode 1 does not call it a failure.
    assert not summary["exhausted"] and summary["t_exhausted"] == -1.0


# --- the master stops on a rejected call ------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--param", "fit_min=1.5"], "fit_min = 1.5 is out of range; allowed: (0, 1)"),
    (["--open-loop", "1.25"], "a = 1.25 is out of range; allowed: [0, 1]"),
])
def test_example_stops_with_the_fmu_message(either_fmu, tmp_path, args, message):
    """A rejected set call (fmi2Error, fmpy raises) stops the master at that
    call with the FMU's message, before any step or output."""
    run = subprocess.run([sys.executable, str(EXAMPLE), "--fmu", str(either_fmu), *args],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 1
    first = run.stderr.splitlines()[0]
    assert first.startswith("error: setting ") and "failed with status 3" in first, first
    assert first.endswith(message), first
    assert run.stdout == ""


def test_example_leaves_no_extraction_folder(either_fmu, tmp_path):
    """The pattern partners copy must clean up after itself, also on errors."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    example = Path(__file__).resolve().parents[1] / "examples" / "couple_trainer_fmpy.py"
    for extra in ([], ["--param", "fit_min=1.5"]):
        tmp = tmp_path / ("ok" if not extra else "bad")
        tmp.mkdir()
        env = dict(os.environ, TMPDIR=str(tmp))
        subprocess.run([sys.executable, str(example), "--fmu", str(either_fmu),
                        "--stop-time", "2"] + extra, env=env, capture_output=True,
                       text=True, timeout=120)
        assert list(tmp.iterdir()) == [], (extra, list(tmp.iterdir()))
