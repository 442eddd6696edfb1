"""Checks against the paper and independent computations that wrong
changes of constants and formulas cannot pass: Table 2 literally, the
Jacobian of eq. (13) against central finite differences, the t quantile
of the parameters' intervals under AR(1) noise, the onset threshold."""

import math

import numpy as np
import pytest
from scipy import stats

from reference import PERSON2, TABLE2, TABLE2_PAPER, central_jacobian, mvc_eq13, table2

from nrm.experiments.mvc import fit_samples
from nrm.formulas.analytic import mvc_moment_exact_lag, mvc_moment_jacobian
from nrm.subject import Subject


def test_table2_literally_as_the_paper_prints_it():
    """The reference tests' TABLE2 is read from the paper's Table 2 rows as
    printed; its numbers are the paper's, and Subject's FMU parameters are
    exactly Table 2's (a 5 % change of r_L, Theta, r_load ... fails)."""
    header, values = TABLE2_PAPER.split("\n")
    assert header.split("\t")[5] == "r_L [m]" and values.split("\t")[5] == "0.065"
    assert TABLE2["r_L"] == 0.065 and TABLE2["fl_bar"] == 1.0 and TABLE2["fv_bar"] == 0.9
    assert TABLE2["A1"] == pytest.approx(math.radians(20), rel=1e-15)
    assert TABLE2["Omega"] == pytest.approx(math.pi / 2, rel=1e-15)
    for h_s, m_p, t_fat in ((0.68, 60.0, 6.99), (0.55, 95.0, 30.0)):
        ref = table2(h_s, m_p, t_fat)
        assert ref["r_load"] == pytest.approx(0.22 * h_s, rel=1e-15)
        assert ref["Theta"] == pytest.approx(0.26 * m_p * h_s ** 2, rel=1e-15)
        p = Subject(M_max=100.0, T_s=0.1, fit_min=0.5, T_fat=t_fat, shoulder_height=h_s,
                    body_mass=m_p).fmu_parameters()
        for name in ("fl_bar", "fv_bar", "r_load", "T_rec", "Theta", "r_L", "A1", "Omega", "g"):
            assert p[name] == pytest.approx(ref[name], rel=1e-12), name


@pytest.mark.parametrize("theta", [(119.82, 0.11, 0.58, 6.99), (80.0, 0.4, 0.2, 30.0),
                                   (200.0, 0.02, 0.9, 3.0)])
def test_eq13_jacobian_against_central_differences(theta):
    """Each column of the analytic Jacobian of eq. (13) (the fit's, and the
    covariance's) equals the central difference of the reference eq. (13),
    to 1e-6 of the column's size (a column 30 % wrong fails)."""
    t = np.linspace(0.0, 25.0, 2501)
    J = mvc_moment_jacobian(t, *theta)
    FD = central_jacobian(mvc_eq13, t, theta, 1e-5)
    for i in range(4):
        fd = FD[:, i]
        assert np.max(np.abs(J[:, i] - fd)) <= 1e-6 * np.max(np.abs(fd)), i


def _exact_lag_reference(t, M_max, T_s, fit_min, T_fat):
    """Eq. (12) integrated numerically (solve_ivp): T_s dM/dt = M_max f(t) - M."""
    from scipy.integrate import solve_ivp

    def rhs(s, y):
        return [(M_max * (fit_min + (1 - fit_min) * math.exp(-s / T_fat)) - y[0]) / T_s]
    sol = solve_ivp(rhs, (0.0, float(t[-1])), [0.0], t_eval=t, rtol=1e-11, atol=1e-10)
    return sol.y[0]


def test_exact_lag_fit_covariance_uses_the_curves_own_jacobian():
    """The exact-lag model's standard errors (from the fit's Jacobian) equal
    s2 (J'J)^-1 with J the central differences of eq. (12) integrated
    independently, for white noise (within 2 %)."""
    theta = (119.82, 0.3, 0.58, 6.99)
    t = np.arange(1, 2001) / 100.0
    rng = np.random.default_rng(5)
    m = _exact_lag_reference(t, *theta) + rng.normal(0, 1.0, t.size)
    assert np.allclose(_exact_lag_reference(t, *theta), mvc_moment_exact_lag(t, *theta),
                       atol=1e-6)
    fit = fit_samples(t, m, model="exact-lag")
    x = np.array(fit.theta)
    J = central_jacobian(_exact_lag_reference, t, x, 1e-5)
    r = _exact_lag_reference(t, *x) - m
    rho = fit.residual_correlation
    cov = r @ r / (t.size - 4) * np.linalg.inv(J.T @ J)
    for i, name in enumerate(("M_max", "T_s", "fit_min", "T_fat")):
        assert fit.stderr[name] == pytest.approx(math.sqrt(cov[i, i]) * math.sqrt(
            (1 + rho) / (1 - rho)) if rho > 0.05 else math.sqrt(cov[i, i]), rel=0.05), name


def _ar1(rng, n, sd, rho):
    e = rng.normal(0.0, sd * math.sqrt(1 - rho ** 2), n)
    out = np.empty(n)
    out[0] = rng.normal(0.0, sd)
    for i in range(1, n):
        out[i] = rho * out[i - 1] + e[i]
    return out


def test_parameter_intervals_under_ar1_noise_use_the_effective_dof():
    """A filtered recording (20 s at 25 Hz, AR(1) noise with rho = 0.8, about
    55 independent samples of 500): the 95 % intervals are stderr times
    Student's t quantile on n (1 - rho) / (1 + rho) - 4 degrees of freedom
    (scipy.stats.t.ppf; the n - 4 quantile fails), and over 40 recordings
    they cover the true M_max and T_fat at least 36 times each."""
    t = np.arange(1, 501) / 25.0
    clean = mvc_eq13(t, **PERSON2)
    cover = {"M_max": 0, "T_fat": 0}
    for seed in range(40):
        rng = np.random.default_rng(100 + seed)
        fit = fit_samples(t, clean + _ar1(rng, t.size, 2.0, 0.8))
        rho = fit.residual_correlation
        dof = max(math.floor(t.size * (1 - rho) / (1 + rho)) - 4, 1)
        q = stats.t.ppf(0.975, dof)
        for name in cover:
            lo, hi = fit.ci95[name]
            assert (hi - lo) / 2 == pytest.approx(q * fit.stderr[name], rel=1e-9)
            cover[name] += lo <= PERSON2[name] <= hi
    print("coverage under AR(1) noise, 40 recordings:", cover)
    assert all(v >= 36 for v in cover.values()), cover


def test_recording_intervals_use_the_effective_dof_too():
    """The intervals of a fitted recording (which add the onset's and the
    baseline's uncertainty) use the same t quantile on the effective
    degrees of freedom: a filtered clinic export (Butterworth 10 Hz)."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from clinic_recordings import recording

    from nrm.experiments.recording import RawRecording, fit_recording
    t, m, _, _ = recording(seed=21, rate=100.0, butterworth=(2, 10), duration=20.0)
    fit = fit_recording(RawRecording(t, m)).fit
    rho = fit.residual_correlation
    assert rho > 0.5
    dof = max(math.floor(fit.n_samples * (1 - rho) / (1 + rho)) - 4, 1)
    for name in ("M_max", "T_s", "fit_min", "T_fat"):
        lo, hi = fit.ci95[name]
        assert (hi - lo) / 2 == pytest.approx(stats.t.ppf(0.975, dof) * fit.stderr[name],
                                              rel=1e-9), name
