"""The closed-form partial derivatives the MVC fit and its covariance use,
against an independent reference: central differences of the curves
written out here in 60-digit decimal arithmetic (step 1e-25 relative, so
the reference's own error is far below the tolerances). No FMU is run.

The exact-lag curve's partials (``mvc_moment_exact_lag_jacobian``) are
what least_squares steps along and what the fit's covariance (and so every
confidence interval) is made of; a wrong column still lets a fit converge,
so the recovery and coverage tests do not notice it.
"""

from decimal import Decimal, getcontext

import numpy as np
import pytest

from nrm.experiments.mvc import BOUNDS
from nrm.formulas.analytic import (
    EXACT_LAG_NEAR_EQUAL, mvc_moment_exact_lag_jacobian, mvc_moment_jacobian,
)

getcontext().prec = 60
STEP = Decimal("1e-25")
LO, HI = (np.array(b, dtype=float) for b in zip(*BOUNDS.values()))
TIMES = np.concatenate([[0.0], np.linspace(0.001, 30.0, 25), [120.0]])


def _exact_lag(t, M_max, T_s, fit_min, T_fat):
    """M_max [fit_min (1 - e^(-t/T_s)) + (1 - fit_min) (e^(-t/T_fat) - e^(-t/T_s))
    / (1 - T_s/T_fat)] (eq. 12 solved), with its limit t/T_s e^(-t/T_s) at T_s = T_fat."""
    e_s, e_f = (-t / T_s).exp(), (-t / T_fat).exp()
    transfer = t / T_s * e_s if T_s == T_fat else (e_f - e_s) / (1 - T_s / T_fat)
    return M_max * (fit_min * (1 - e_s) + (1 - fit_min) * transfer)


def _eq13(t, M_max, T_s, fit_min, T_fat):
    """Eq. (13): M_max (1 - e^(-t/T_s)) (fit_min + (1 - fit_min) e^(-t/T_fat))."""
    return M_max * (1 - (-t / T_s).exp()) * (fit_min + (1 - fit_min) * (-t / T_fat).exp())


def _reference(curve, t, theta):
    out = np.empty((t.size, 4))
    for i in range(4):
        h = Decimal(float(theta[i])) * STEP
        for k, tk in enumerate(t):
            up = [Decimal(float(x)) for x in theta]
            down = list(up)
            up[i] += h
            down[i] -= h
            out[k, i] = float((curve(Decimal(float(tk)), *up) - curve(Decimal(float(tk)), *down))
                              / (2 * h))
    return out


def _relative_error(jac, ref):
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-300)     # per parameter
    return float((np.abs(jac - ref).max(axis=0) / scale).max())


def _thetas():
    rng = np.random.default_rng(20261225)
    out = [LO + (HI - LO) * rng.random(4) for _ in range(12)]
    for _ in range(12):               # log-uniform, one parameter at a bound
        theta = np.exp(np.log(LO) + (np.log(HI) - np.log(LO)) * rng.random(4))
        j = rng.integers(4)
        theta[j] = LO[j] if rng.random() < 0.5 else HI[j]
        out.append(theta)
    out += [np.array([100.0, LO[1], 0.5, LO[3]]), np.array([100.0, LO[1], 0.5, HI[3]]),
            np.array([HI[0], HI[1], HI[2], LO[3]])]
    return out


@pytest.mark.parametrize("theta", _thetas(), ids=lambda th: "-".join(f"{x:.3g}" for x in th))
def test_exact_lag_partials_match_an_independent_reference(theta):
    ref = _reference(_exact_lag, TIMES, theta)
    assert _relative_error(mvc_moment_exact_lag_jacobian(TIMES, *theta), ref) < 1e-7
    ref = _reference(_eq13, TIMES, theta)
    assert _relative_error(mvc_moment_jacobian(TIMES, *theta), ref) < 1e-7


@pytest.mark.parametrize("rel", [1e-2, 1e-3, 2 * EXACT_LAG_NEAR_EQUAL])
@pytest.mark.parametrize("T_fat", [0.2, 1.0, 2.0])
def test_exact_lag_partials_close_to_t_s_equal_t_fat(rel, T_fat):
    """Just outside the band where central differences take over, the closed
    forms cancel the most (about 1e-16 / rel^2)."""
    theta = np.array([100.0, T_fat * (1.0 - rel), 0.3, T_fat])
    ref = _reference(_exact_lag, TIMES, theta)
    assert _relative_error(mvc_moment_exact_lag_jacobian(TIMES, *theta), ref) < 1e-6


@pytest.mark.parametrize("rel", [0.5 * EXACT_LAG_NEAR_EQUAL, 1e-6, 0.0])
def test_exact_lag_partials_at_t_s_equal_t_fat(rel):
    """Inside the band (central differences of the double-precision curve,
    whose own cancellation limits them): a coarser bound."""
    theta = np.array([100.0, 1.0 - rel, 0.3, 1.0])
    ref = _reference(_exact_lag, TIMES, theta)
    assert _relative_error(mvc_moment_exact_lag_jacobian(TIMES, *theta), ref) < 1e-2
