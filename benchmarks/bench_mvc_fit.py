"""Benchmark: the exact-lag MVC fit and the closed form's Monte Carlo interval.

Run: ``python benchmarks/bench_mvc_fit.py [--repeat N]``. On a noisy 20 s,
100 Hz exact-lag curve of person 2 (SD 2 N.m, no FMU needed), timed
alternately in the same run:

* ``fit_mvc(..., model="exact-lag")`` (the curve's Jacobian in closed form,
  :func:`nrm.formulas.analytic.mvc_moment_exact_lag_jacobian`) against the
  plain reference: the same bounded least squares from the same start with
  scipy's 2-point finite-difference Jacobian;
* the closed form's Monte Carlo interval (4000 draws, eq. 21 on all draws
  at once) against eq. (21) called once per draw on the same draws.

Prints the medians, the ratios and how far the answers differ (theta
relative, the interval's ends in kg); they must agree to about 1e-8.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrm.experiments import uncertainty  # noqa: E402
from nrm.experiments.mvc import BOUNDS, MvcRecording, fit_mvc, initial_guess  # noqa: E402
from nrm.formulas.analytic import mvc_moment_exact_lag  # noqa: E402
from nrm.subject import PERSON2  # noqa: E402


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def finite_difference_fit(t, m):
    """One bounded solve from the fit's own start, 2-point Jacobian (the reference)."""
    lo, hi = (np.array(b, dtype=float) for b in zip(*BOUNDS.values()))
    return least_squares(lambda x: mvc_moment_exact_lag(t, *x) - m, initial_guess(t, m),
                         jac="2-point", bounds=(lo, hi), method="trf", x_scale="jac",
                         xtol=1e-12, ftol=1e-12, gtol=1e-12).x


def closed_form_solve(t, m):
    """The same single solve with the closed-form Jacobian."""
    from nrm.formulas.analytic import mvc_moment_exact_lag_jacobian
    lo, hi = (np.array(b, dtype=float) for b in zip(*BOUNDS.values()))
    return least_squares(lambda x: mvc_moment_exact_lag(t, *x) - m, initial_guess(t, m),
                         jac=lambda x: mvc_moment_exact_lag_jacobian(t, *x),
                         bounds=(lo, hi), method="trf", x_scale="jac",
                         xtol=1e-12, ftol=1e-12, gtol=1e-12).x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    theta = (PERSON2.M_max, PERSON2.T_s, PERSON2.fit_min, PERSON2.T_fat)
    t = np.arange(1, 2001) / 100.0
    m = mvc_moment_exact_lag(t, *theta) + np.random.default_rng(1).normal(0.0, 2.0, t.size)
    fit = fit_mvc(MvcRecording(t, m), model="exact-lag")
    subject = PERSON2.with_theta(*fit.theta)
    f = uncertainty._nrm_function(subject, 10, "closed-form", "fit_min", None, 0.01)
    draws, _ = uncertainty.theta_draws(fit.theta, uncertainty.covariance_of(fit),
                                       uncertainty.CLOSED_FORM_DRAWS)
    times = {k: [] for k in ("fit", "solve", "solve_fd", "mc", "mc_loop")}
    for _ in range(args.repeat):
        dt, _ = timed(lambda: fit_mvc(MvcRecording(t, m), model="exact-lag"))
        times["fit"].append(dt)
        dt, x_cf = timed(lambda: closed_form_solve(t, m))
        times["solve"].append(dt)
        dt, x_fd = timed(lambda: finite_difference_fit(t, m))
        times["solve_fd"].append(dt)
        dt, vec = timed(lambda: f.many(draws))
        times["mc"].append(dt)
        dt, loop = timed(lambda: np.array([f(row) for row in draws]))
        times["mc_loop"].append(dt)
    med = {k: statistics.median(v) for k, v in times.items()}
    q = [0.025, 0.975]
    print(f"exact-lag fit_mvc (all starts)    median {1e3 * med['fit']:8.1f} ms")
    print(f"one solve, closed-form Jacobian   median {1e3 * med['solve']:8.1f} ms  "
          f"(x{med['solve_fd'] / med['solve']:.1f} faster than 2-point differences, "
          f"{1e3 * med['solve_fd']:.1f} ms; theta differs by "
          f"{np.max(np.abs(x_cf / x_fd - 1)):.1e} relative)")
    print(f"Monte Carlo, 4000 draws at once   median {1e3 * med['mc']:8.2f} ms  "
          f"(x{med['mc_loop'] / med['mc']:.0f} faster than per draw, "
          f"{1e3 * med['mc_loop']:.1f} ms; interval ends differ by "
          f"{np.max(np.abs(np.quantile(vec, q) - np.quantile(loop, q))):.1e} kg)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
