"""Speed benchmark: iterative 10-RM for new subjects, the closed form over a
million subjects, and the start-up of ``nrm predict`` / ``nrm --help``.

Run: ``python benchmarks/bench_speed.py [--quick]``. Every figure is the
median of repeated measurements with a plain reference measured in the same
run, alternately, so that the ratio holds on a busy machine:

* iterative 10-RM, a new subject every call (reset and initialization
  included): ``simulated_nrm`` against the search algorithm of the previous
  release (kept below, through the same FMU) and against solve_ivp + brentq;
  answers compared (they must agree to 0.01 kg). Target <= 1.5 ms median on
  the subjects of ``bench_nrm.py`` (the paper's person 2, a new one per call).
* closed form, eq. (21), over 10^6 random subjects vectorised with numpy
  against a Python loop of the scalar closed form. Target >= 10^6 subjects/s.
* ``nrm predict`` (closed form, no --mvc) and ``nrm --help``: wall time of
  the installed console script, median of >= 10 runs, against
  ``python -c pass``; also the CPU time of each (less sensitive to other
  load than the wall time). Targets 0.5 s and 0.3 s wall.
"""

import argparse
import math
import os
import random
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_nrm import reference_iterative  # noqa: E402
from nrm.experiments.repetition_maximum import MAX_LOAD, simulated_nrm  # noqa: E402
from nrm.fmi.session import shared_session  # noqa: E402
from nrm.formulas.analytic import closed_form_nrm, closed_form_nrm_array  # noqa: E402
from nrm.frontends.paper import TABLE1, subject_for_row  # noqa: E402
from nrm.subject import PERSON2, Subject  # noqa: E402


# --- the previous release's N-RM search, as the reference ------------------------

def previous_search(subject, reps, session, tolerance=0.01):
    """The iterative N-RM as the previous release searched it: closed-form
    start, proportional second trial, secant extrapolation, then one
    regula falsi step and a straddle of 0.45 tolerance."""
    params = dict(subject.fmu_parameters(), mode=3)
    t_end = reps * subject.repetition_time
    count = [0]
    with session.lock:
        initial = session.initial_state(params, {"m": 0.0})

        def excess(m):
            count[0] += 1
            session.restore(initial, 0.0)
            session.set({"m": m})
            session.step(t_end)
            return session.get(["a_peak"])["a_peak"] - 1.0

        m0 = min(max(closed_form_nrm(subject, reps).load_kg, 0.0), MAX_LOAD)
        g0 = excess(m0)
        if m0 == 0.0 and g0 > 0:
            return 0.0, count[0]
        lo = hi = None
        if g0 <= 0:
            lo = (m0, g0)
        else:
            hi = (m0, g0)
        m1 = m0 / (1.0 + g0) if m0 > 0 else 1.0
        if abs(m1 - m0) < tolerance:
            m1 = m0 + (-tolerance if g0 > 0 else tolerance)
        prev = (m0, g0)
        m = min(max(m1, 0.0), MAX_LOAD)
        while lo is None or hi is None:
            g = excess(m)
            if g <= 0:
                lo = (m, g) if lo is None or m > lo[0] else lo
            else:
                hi = (m, g) if hi is None or m < hi[0] else hi
            if hi is not None and lo is None and m <= 0.0:
                return 0.0, count[0]
            if lo is not None and hi is None and m >= MAX_LOAD:
                return MAX_LOAD, count[0]
            if lo is None or hi is None:
                slope = (g - prev[1]) / (m - prev[0]) if m != prev[0] else 0.0
                step = -g / slope if slope > 0 else (m - prev[0]) * 2.0
                limit = 2.0 * max(abs(m - prev[0]), tolerance)
                step = max(-limit, min(limit, step))
                if abs(step) < tolerance:
                    step = math.copysign(tolerance, -g if g != 0 else 1.0)
                prev = (m, g)
                m = min(max(m + step, 0.0), MAX_LOAD)
        refine = True
        while hi[0] - lo[0] > tolerance:
            (a, ga), (b, gb) = lo, hi
            r = a - ga * (b - a) / (gb - ga)
            trials = [r] if refine else [r - 0.45 * tolerance, r + 0.45 * tolerance]
            refine = not refine
            for m in trials:
                if not lo[0] < m < hi[0]:
                    continue
                g = excess(m)
                if g <= 0:
                    lo = (m, g)
                else:
                    hi = (m, g)
        return lo[0], count[0]


# --- helpers ------------------------------------------------------------------------

def fresh(subject, i):
    """The same person as a new subject (a new FMU initialization)."""
    return subject.with_theta(subject.M_max * (1.0 + 1e-9 * i), subject.T_s,
                              subject.fit_min, subject.T_fat)


def random_subjects(n, seed=1):
    """Random subjects over Table 1's parameter ranges."""
    rng = random.Random(seed)
    return [Subject(M_max=rng.uniform(42.69, 285.06), T_fat=rng.uniform(1.77, 37.40),
                    fit_min=rng.uniform(0.05, 0.70), shoulder_height=rng.uniform(0.55, 0.75),
                    body_mass=rng.uniform(50.0, 100.0)) for _ in range(n)]


def compare_nrm(subjects, repeat, session):
    """Ours and the previous search alternately on new subjects.

    Returns the median times [s], the median of the per-pair ratios, the
    mean FMU runs of each, the largest difference of the answers [kg] and
    the median CPU time of ours [s] (thread time: what other load does not
    add).
    """
    t_new, t_old, ratios, runs_new, runs_old, diff = [], [], [], [], [], 0.0
    c_new = []
    k = 0
    for _ in range(repeat):
        for subject in subjects:
            k += 2
            a, b = fresh(subject, k), fresh(subject, k + 1)
            c0 = time.thread_time()
            t0 = time.perf_counter()
            ours = simulated_nrm(a, 10, session=session)
            t1 = time.perf_counter()
            c_new.append(time.thread_time() - c0)
            old, n_old = previous_search(b, 10, session)
            t2 = time.perf_counter()
            t_new.append(t1 - t0)
            t_old.append(t2 - t1)
            ratios.append((t2 - t1) / (t1 - t0))
            runs_new.append(ours.evaluations)
            runs_old.append(n_old)
            diff = max(diff, abs(ours.load_kg - old))
    return (statistics.median(t_new), statistics.median(t_old), statistics.median(ratios),
            statistics.mean(runs_new), statistics.mean(runs_old), diff,
            statistics.median(c_new))


def _child_run(cmd):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def compare_commands(commands, reference, repeat):
    """Wall and CPU medians of each command and of ``reference``, run in turn."""
    walls = {name: [] for name in commands}
    cpus = {name: [] for name in commands}
    walls["ref"], cpus["ref"] = [], []
    for _ in range(repeat):
        for name, cmd in list(commands.items()) + [("ref", reference)]:
            w, c = _child_run(cmd)
            walls[name].append(w)
            cpus[name].append(c)
    return ({k: statistics.median(v) for k, v in walls.items()},
            {k: statistics.median(v) for k, v in cpus.items()})


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args()
    repeat = 3 if args.quick else 15
    session = shared_session()
    simulated_nrm(PERSON2, 10, session=session)            # warm up

    print("iterative 10-RM through the FMU, a new subject every call "
          "(vs the previous release's search, same FMU, alternately)")
    print(f"{'subjects':<30}{'ours':>10}{'(CPU)':>10}{'previous':>11}{'speed-up':>10}"
          f"{'runs':>12}{'max |diff|':>12}")
    sets = [("person 2 (bench_nrm.py's)", [PERSON2] * 4, repeat * 5),
            ("Table 1, persons 1-9", [subject_for_row(r) for r in TABLE1], repeat),
            ("40 random, Table 1 ranges", random_subjects(40), max(1, repeat // 3))]
    for name, subjects, rep in sets:
        t_n, t_o, ratio, r_n, r_o, diff, c_n = compare_nrm(subjects, rep, session)
        print(f"{name:<30}{t_n * 1e3:7.3f} ms{c_n * 1e3:7.3f} ms{t_o * 1e3:8.3f} ms"
              f"{ratio:9.2f}x{r_n:6.2f} vs{r_o:5.2f}{diff:10.4f} kg")

    # Against an independent scipy search (slow: a few subjects).
    t_ours, t_ref, worst = [], [], 0.0
    for i, row in enumerate((TABLE1[1], TABLE1[3], TABLE1[6])):
        subject = subject_for_row(row)
        t0 = time.perf_counter()
        ours = simulated_nrm(fresh(subject, -1 - i), 10, session=session)
        t1 = time.perf_counter()
        ref = reference_iterative(subject, 10)
        t2 = time.perf_counter()
        t_ours.append(t1 - t0)
        t_ref.append(t2 - t1)
        worst = max(worst, abs(ours.load_kg - ref))
    print(f"  vs solve_ivp(eq. 17) + brentq, persons 2, 4, 7: ours "
          f"{statistics.median(t_ours) * 1e3:.3f} ms, reference "
          f"{statistics.median(t_ref) * 1e3:.1f} ms "
          f"({statistics.median(t_ref) / statistics.median(t_ours):.0f}x); "
          f"largest |difference| {worst:.4f} kg (tolerance 0.01)")

    # --- closed form over a million subjects -----------------------------------
    n = 10 ** 6
    rng = np.random.default_rng(7)
    M, T = rng.uniform(42.69, 285.06, n), rng.uniform(1.77, 37.40, n)
    f, h, mP = rng.uniform(0.05, 0.70, n), rng.uniform(0.55, 0.75, n), rng.uniform(50, 100, n)
    Theta, r_load = 0.26 * mP * h ** 2, 0.22 * h
    closed_form_nrm_array(M[:10], T[:10], f[:10], Theta[:10], r_load[:10])   # warm up
    n_loop = 5000 if args.quick else 20000
    t_vec, t_loop, ratios = [], [], []
    for _ in range(3 if args.quick else 7):
        t0 = time.perf_counter()
        vec = closed_form_nrm_array(M, T, f, Theta, r_load)
        t1 = time.perf_counter()
        loop = [closed_form_nrm(Subject(M[i], T[i], f[i], shoulder_height=h[i],
                                        body_mass=mP[i]), 10).load_kg for i in range(n_loop)]
        t2 = time.perf_counter()
        t_vec.append(n / (t1 - t0))
        t_loop.append(n_loop / (t2 - t1))
        ratios.append((n / (t1 - t0)) / (n_loop / (t2 - t1)))
    rel = np.max(np.abs(vec[:n_loop] - loop) / np.maximum(np.abs(loop), 1e-12))
    print(f"\nclosed form eq. (21), 10^6 subjects vectorised: {statistics.median(t_vec):.3g} "
          f"subjects/s; Python loop of the scalar form {statistics.median(t_loop):.3g} "
          f"subjects/s; speed-up {statistics.median(ratios):.0f}x; largest relative "
          f"difference {rel:.1e}")

    # --- command start-up --------------------------------------------------------
    exe = Path(sys.executable).parent / "nrm"
    nrm = str(exe) if exe.exists() else shutil.which("nrm")
    if nrm is None:
        print("\nnrm console script not found: install the package (pip install -e .)")
        return
    env_cache = os.environ.get("NRM_CACHE_DIR")
    predict = [nrm, "predict", "--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58",
               "--shoulder-height", "0.68", "--body-mass", "60", "--reps", "10",
               "--method", "closed-form"]
    walls, cpus = compare_commands({"predict": predict, "help": [nrm, "--help"]},
                                   [sys.executable, "-c", "pass"], 10 if args.quick else 21)
    print(f"\nstart-up (median of {10 if args.quick else 21} runs each, in turn; "
          f"NRM_CACHE_DIR={'set' if env_cache else 'unset'})")
    for name, label, target in (("predict", "nrm predict (closed form)", 0.5),
                                ("help", "nrm --help", 0.3)):
        print(f"{label:<28}{walls[name]:7.3f} s wall ({walls[name] / walls['ref']:4.1f}x "
              f"python -c pass {walls['ref']:.3f} s), CPU {cpus[name]:.3f} s "
              f"({cpus[name] / cpus['ref']:4.1f}x {cpus['ref']:.3f} s); target {target} s")


if __name__ == "__main__":
    main()
