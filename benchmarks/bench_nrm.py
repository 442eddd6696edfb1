"""Benchmark: iterative 10-RM, closed form and MVC fit, each against a plain
scipy reference computed in the same run.

Run: ``python benchmarks/bench_nrm.py [--repeat N]``. Prints, for each task,
the median time of ours and of the reference, their ratio and the
difference of the answers; the speed-up is the median of per-pair ratios,
ours and the reference timed alternately. Targets on a 2-core machine: iterative 10-RM
<= 25 ms and >= 15x faster than the reference, within 0.1 % of it; MVC fit
<= 20 ms.
"""

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, curve_fit, minimize_scalar

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrm.formulas.analytic import closed_form_nrm, mvc_moment  # noqa: E402
from nrm.experiments.mvc import initial_guess, emulate_mvc, fit_mvc  # noqa: E402
from nrm.experiments.repetition_maximum import simulated_nrm  # noqa: E402
from nrm.fmi.session import shared_session  # noqa: E402
from nrm.subject import PERSON2  # noqa: E402


def timed(fn):
    t0 = time.perf_counter()
    result = fn()
    return time.perf_counter() - t0, result


def compare(ours, reference, repeat, inner=1):
    """Time ``ours`` and ``reference`` alternately, so both see the same
    machine state (CPU frequency and load drift on a shared 2-core VM).

    Returns the median times [s], the median of the per-pair speed-ups
    and the last answers. ``inner`` repeats ``ours`` inside one timing for
    calls too short to time singly.
    """
    t_ours, t_ref, ratios = [], [], []
    a_ours = a_ref = None
    for _ in range(repeat):
        dt_o, a_ours = timed(lambda: [ours() for _ in range(inner)][-1])
        dt_o /= inner
        dt_r, a_ref = timed(reference)
        t_ours.append(dt_o)
        t_ref.append(dt_r)
        ratios.append(dt_r / dt_o)
    return (statistics.median(t_ours), statistics.median(t_ref),
            statistics.median(ratios), a_ours, a_ref)


# --- plain references ------------------------------------------------------------

def reference_iterative(subject, reps):
    """solve_ivp of eq. (17) (rtol 1e-9) and brentq on the load."""
    p = subject.fmu_parameters()
    scale = p["M_max"] * p["fl_bar"] * p["fv_bar"]
    Omega, t_end = p["Omega"], reps * 2 * math.pi / p["Omega"]
    eta = -p["Theta"] * p["A1"] * Omega ** 2 / scale
    fit_min, T_fat, T_rec = p["fit_min"], p["T_fat"], p["T_rec"]

    def peak_excess(m):
        lam = p["r_load"] * m * p["g"] / scale

        def F(t):
            return lam + eta * np.sin(Omega * t)

        def rhs(t, y):
            a = F(t) / y[0]
            return [(fit_min - y[0]) * a / T_fat + (1 - y[0]) * (1 - a) / T_rec]

        sol = solve_ivp(rhs, (0, t_end), [1.0], rtol=1e-9, atol=1e-12, dense_output=True)
        # Peaks lie near the flexed turning points, 3/4 into each repetition.
        best = -np.inf
        for k in range(reps):
            centre = (k + 0.75) * 2 * math.pi / Omega
            res = minimize_scalar(lambda t: -F(t) / sol.sol(t)[0],
                                  bounds=(centre - 0.5, min(centre + 0.5, t_end)),
                                  method="bounded", options={"xatol": 1e-8})
            best = max(best, -res.fun)
        return best - 1.0

    guess = closed_form_nrm(subject, reps).load_kg
    return brentq(peak_excess, 0.95 * guess, 1.1 * guess, xtol=1e-4)


def reference_closed_form(subject, reps):
    """Eq. (19) integrated (rtol 1e-10) and brentq for fit(t_m) = lambda + |eta|."""
    p = subject.fmu_parameters()
    scale = p["M_max"] * p["fl_bar"] * p["fv_bar"]
    t_m = reps * 2 * math.pi / p["Omega"]
    eta = p["Theta"] * p["A1"] * p["Omega"] ** 2 / scale
    f, T_fat = p["fit_min"], p["T_fat"]

    def mismatch(lam):
        sol = solve_ivp(lambda t, y: [(f - y[0]) * lam / (y[0] * T_fat)], (0, t_m), [1.0],
                        rtol=1e-10, atol=1e-12)
        return sol.y[0, -1] - (lam + eta)

    return brentq(mismatch, 1e-6, 1 - eta, xtol=1e-12) * scale / (p["r_load"] * p["g"])


def reference_fit(recording):
    """Plain scipy curve_fit (unbounded Levenberg-Marquardt) of eq. (13)."""
    p0 = initial_guess(recording.time, recording.moment)
    popt, _ = curve_fit(mvc_moment, recording.time, recording.moment, p0=p0)
    return popt


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=21, help="timed repetitions (odd)")
    args = parser.parse_args()
    session = shared_session()
    session.final(dict(PERSON2.fmu_parameters(), mode=3), 4.0, ["a_peak"])  # warm up

    rows = []
    rows.append(("iterative 10-RM via FMU", *compare(
        lambda: simulated_nrm(PERSON2, 10, session=session).load_kg,
        lambda: reference_iterative(PERSON2, 10), args.repeat),
        "kg", "solve_ivp(eq. 17, rtol 1e-9) + brentq"))
    # The session keeps the initialized FMU state of the last subject; a new
    # subject each call pays reset and initialization as well.
    fresh = iter(range(10 ** 6))
    rows.append(("  same, new subject each call", *compare(
        lambda: simulated_nrm(PERSON2.with_theta(119.82 + 1e-6 * next(fresh), 0.11, 0.58, 6.99),
                              10, session=session).load_kg,
        lambda: reference_iterative(PERSON2, 10), args.repeat),
        "kg", "solve_ivp(eq. 17, rtol 1e-9) + brentq"))
    rows.append(("closed-form 10-RM, eq. (21)", *compare(
        lambda: closed_form_nrm(PERSON2, 10).load_kg,
        lambda: reference_closed_form(PERSON2, 10), args.repeat, inner=50),
        "kg", "solve_ivp(eq. 19) + brentq"))

    recording = emulate_mvc(PERSON2, duration=20.0, rate=100.0, noise=2.0, seed=1,
                            session=session)
    assert recording.time.size == 2000
    t_o, t_r, ratio, ours, ref = compare(lambda: fit_mvc(recording).theta,
                                         lambda: reference_fit(recording), args.repeat)
    rows.append(("MVC fit, 2000 samples", t_o, t_r, ratio, ours[0], ref[0], "N.m (M_max)",
                 "curve_fit(eq. 13), unbounded"))
    theta_diff = np.max(np.abs(np.array(ours) / np.array(ref) - 1))

    print(f"{'task':<30}{'median':>11}{'reference':>12}{'speed-up':>10}  answer (ours vs reference)")
    for name, t_ours, t_ref, ratio, a_ours, a_ref, unit, what in rows:
        rel = a_ours / a_ref - 1
        print(f"{name:<30}{t_ours * 1e3:9.3f} ms{t_ref * 1e3:9.2f} ms{ratio:9.1f}x  "
              f"{a_ours:.4f} vs {a_ref:.4f} {unit} ({100 * rel:+.4f} %)  [{what}]")
    print(f"MVC fit: largest relative difference over theta vs curve_fit: {theta_diff:.2e}")


if __name__ == "__main__":
    main()
