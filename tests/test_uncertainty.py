"""N-RM intervals propagated from the MVC fit (nrm.experiments.uncertainty).

Coverage is checked over seeds of noisy recordings emulated by the real
FMU (isometric mode), fitted with ``model="exact-lag"``: that model is what
the FMU produces, so the fit is unbiased and the test tests the interval,
not the paper's eq. (13) product form (whose ~0.7 % bias in M_max and
fit_min for person 2 is several standard errors at this noise level and
would make any statistical interval under-cover). Noise 2 N.m is the
README's example (about 2 % of M_max, a typical dynamometer's noise).
"""

import json
import math

import numpy as np
import pytest
from scipy.stats import binom, norm

from nrm.experiments.mvc import (
    BOUNDS, PARAMETERS, MvcRecording, emulate_mvc, fit_mvc, is_correlation_note,
)
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.experiments.uncertainty import (
    linearised_interval, monte_carlo_interval, nrm_intervals, theta_draws,
)
from nrm.formulas.analytic import closed_form_nrm
from nrm.frontends.cli import main
from nrm.prediction import predict
from nrm.subject import PERSON2

NOISE = 2.0
REPS = 10


def _noisy(clean, seed):
    """``clean`` (a noise-free emulation of PERSON2) with the sensor noise
    that ``emulate_mvc(PERSON2, noise=NOISE, seed=seed)`` adds: the same
    recording without running the FMU again."""
    noise = np.random.default_rng(seed).normal(0.0, NOISE, clean.moment.size)
    return MvcRecording(clean.time, clean.moment + noise)


def _fitted(seed, session, model="exact-lag", clean=None):
    rec = (emulate_mvc(PERSON2, noise=NOISE, seed=seed, session=session) if clean is None
           else _noisy(clean, seed))
    fit = fit_mvc(rec, model=model)
    return PERSON2.with_theta(*fit.theta), fit


def _band(n, level=0.95, tail=0.0005):
    """Counts k of n that a correct level-coverage interval gives with
    probability 1 - 2 tail (binomial, two-sided)."""
    return int(binom.ppf(tail, n, level)), int(binom.isf(tail, n, level))


def test_coverage_over_seeds(session):
    """The 95 % intervals contain the true N-RM (from the true theta) in a
    share consistent with 95 %: closed form (Monte Carlo, 4000 draws per
    recording) over 300 recordings, simulation (linearisation, 8 FMU
    searches per recording) over the first 150. Acceptance: the central
    99.9 % of Binomial(n, 0.95): 271..296 of 300 and 132..149 of 150. An
    interval of 90 % true coverage passes the first at most half the time,
    one of 68 % (one SD instead of 1.96) never. The FMU emulates the
    noise-free MVC once; each seed adds its noise as emulate_mvc does
    (checked on seed 0)."""
    clean = emulate_mvc(PERSON2, session=session)
    np.testing.assert_array_equal(
        _noisy(clean, 0).moment, emulate_mvc(PERSON2, noise=NOISE, seed=0, session=session).moment)
    true_cf = closed_form_nrm(PERSON2, REPS).load_kg
    true_sim = simulated_nrm(PERSON2, REPS, tolerance=1e-5, session=session).load_kg
    n_cf, n_sim = 300, 150
    hits_cf = hits_sim = 0
    for seed in range(n_cf):
        subject, fit = _fitted(seed, session, clean=clean)
        cf = monte_carlo_interval(subject, REPS, fit, "closed-form")
        hits_cf += cf.low_kg <= true_cf <= cf.high_kg
        if seed < n_sim:
            sim = linearised_interval(subject, REPS, fit, "simulate", session=session)
            hits_sim += sim.low_kg <= true_sim <= sim.high_kg
    assert _band(n_cf) == (271, 296) and _band(n_sim) == (132, 149)
    print(f"coverage: closed form {hits_cf}/{n_cf}, simulation {hits_sim}/{n_sim}")
    lo, hi = _band(n_cf)
    assert lo <= hits_cf <= hi, f"closed form: {hits_cf} of {n_cf} intervals cover"
    lo, hi = _band(n_sim)
    assert lo <= hits_sim <= hi, f"simulation: {hits_sim} of {n_sim} intervals cover"


@pytest.fixture(scope="module")
def fitted(session):
    return _fitted(3, session)


def test_linearisation_matches_monte_carlo_closed_form(fitted):
    """20000 draws: the Monte Carlo SD has a relative SE of 0.5 %, its 2.5 /
    97.5 % quantiles about 0.06 SD; eq. (21) is smooth over one SE of theta,
    so the linearisation must agree to a few per cent."""
    subject, fit = fitted
    mc = monte_carlo_interval(subject, REPS, fit, "closed-form", draws=20000, seed=7)
    lin = linearised_interval(subject, REPS, fit, "closed-form")
    assert mc.rejected == 0.0 and mc.draws == 20000
    assert lin.estimate_kg == mc.estimate_kg == closed_form_nrm(subject, REPS).load_kg
    assert lin.stdev_kg == pytest.approx(mc.stdev_kg, rel=0.03)
    assert lin.low_kg == pytest.approx(mc.low_kg, abs=0.2 * mc.stdev_kg)
    assert lin.high_kg == pytest.approx(mc.high_kg, abs=0.2 * mc.stdev_kg)
    # The interval is wide enough to matter, and the linearised one is
    # estimate +- 1.96 sd.
    assert lin.high_kg - lin.estimate_kg == pytest.approx(norm.ppf(0.975) * lin.stdev_kg)


def test_linearisation_matches_monte_carlo_simulated(fitted, session):
    """400 FMU searches: MC SD to 3.5 % (relative SE), quantiles to about
    0.13 SD; bounds of 12 % and 0.4 SD."""
    subject, fit = fitted
    mc = monte_carlo_interval(subject, REPS, fit, "simulate", draws=400, seed=11,
                              session=session, tolerance=1e-3)
    lin = linearised_interval(subject, REPS, fit, "simulate", session=session)
    assert lin.estimate_kg == pytest.approx(mc.estimate_kg, abs=2e-3)
    assert lin.stdev_kg == pytest.approx(mc.stdev_kg, rel=0.12)
    assert lin.low_kg == pytest.approx(mc.low_kg, abs=0.4 * mc.stdev_kg)
    assert lin.high_kg == pytest.approx(mc.high_kg, abs=0.4 * mc.stdev_kg)


def test_gradient_against_an_independent_difference(fitted):
    """The linearisation's dN-RM/dM_max by eq. (21) against a plain central
    difference with a much smaller step; T_s does not enter eq. (21)."""
    subject, fit = fitted
    lin = linearised_interval(subject, REPS, fit, "closed-form")
    h = 1e-4
    up = closed_form_nrm(subject.with_theta(subject.M_max + h, subject.T_s, subject.fit_min,
                                            subject.T_fat), REPS).load_kg
    down = closed_form_nrm(subject.with_theta(subject.M_max - h, subject.T_s,
                                              subject.fit_min, subject.T_fat), REPS).load_kg
    assert lin.gradient[0] == pytest.approx((up - down) / (2 * h), rel=1e-3)
    assert lin.gradient[1] == 0.0


def test_draws_stay_in_the_box_and_follow_the_covariance(fitted):
    subject, fit = fitted
    cov = np.array(fit.covariance)
    samples, rejected = theta_draws(fit.theta, cov, 20000, seed=1)
    assert samples.shape == (20000, 4) and rejected == 0.0
    sd = np.sqrt(np.diag(cov))
    got = np.cov(samples.T)
    got_sd = np.sqrt(np.diag(got))
    assert np.allclose(got_sd, sd, rtol=0.02, atol=0.0)       # SE of an SD: 0.5 %
    assert np.allclose(got / np.outer(got_sd, got_sd), cov / np.outer(sd, sd), atol=0.03)
    assert np.all(np.abs(samples.mean(axis=0) - fit.theta) < 0.05 * sd)


def _linear_decline():
    t = np.arange(1, 2001) / 100.0
    rng = np.random.default_rng(5)
    m = 120.0 * (1 - np.exp(-t / 0.11)) * (1 - 0.025 * t) + rng.normal(0, 2.0, t.size)
    return MvcRecording(t, m)


def test_fit_at_a_bound_rejects_draws_and_says_so(session):
    """A linearly declining MVC sends fit_min to its lower bound 0.05 (the
    paper's persons 3 and 5): about half the normal draws fall below it and
    are rejected; the Monte Carlo says so, and every kept draw is inside."""
    fit = fit_mvc(_linear_decline())
    assert fit.fit_min == pytest.approx(BOUNDS["fit_min"][0], abs=1e-6)
    subject = PERSON2.with_theta(*fit.theta)
    samples, rejected = theta_draws(fit.theta, fit.covariance, 1000, seed=2)
    lo, hi = zip(*(BOUNDS[k] for k in PARAMETERS))
    assert np.all(samples >= lo) and np.all(samples <= hi)
    assert 0.3 < rejected < 0.7
    mc = monte_carlo_interval(subject, 5, fit, "closed-form")
    assert any("outside the allowed range of theta" in w for w in mc.warnings)
    lin = linearised_interval(subject, 5, fit, "closed-form")
    assert any("fit_min lies within one standard error of its lower bound" in w
               for w in lin.warnings)


def test_fit_at_a_bound_gives_no_interval(session):
    """The same linear decline: the truncated Monte Carlo puts the lower end
    barely below the estimate (0.3 %, while the paper's model error is 25 %),
    because the bound cuts off the lower half of fit_min's distribution and
    fit_min may well be lower still. So the prediction gives no
    interval and no lower bound there, says why, and the CLI marks it
    unreliable."""
    fit = fit_mvc(_linear_decline())
    subject = PERSON2.with_theta(*fit.theta)
    mc = monte_carlo_interval(subject, 5, fit, "closed-form")
    assert 0 < mc.estimate_kg - mc.low_kg < 0.005 * mc.estimate_kg
    u = nrm_intervals(subject, 5, fit, session=session)
    assert u.closed_form is None and u.simulated is None and u.conservative_kg is None
    assert u.valid is False
    assert len(u.warnings) == 1 and "fit_min at its lower bound" in u.warnings[0]
    p = predict(subject, 5, fit=fit, session=session)
    assert p.closed_form_kg_ci is None and p.conservative_kg is None
    assert p.as_dict()["intervals_valid"] is False
    assert p.closed_form_kg == pytest.approx(mc.estimate_kg)


def test_cli_at_a_bound_prints_no_bound(capsys, tmp_path):
    csv = tmp_path / "linear.csv"
    _linear_decline().to_csv(csv)
    argv = ["predict", "--mvc", str(csv), "--shoulder-height", "0.68", "--body-mass", "60",
            "--reps", "5"]
    assert main(argv + ["--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["reliable"] is False and data["intervals_valid"] is False
    assert data["closed_form_kg_ci"] is None and data["conservative_kg"] is None
    assert any("no interval and no lower bound: fit_min at its lower bound" in w
               for w in data["warnings"])
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert not any(line.startswith(("lower 95 % bound", "95 % interval"))
                   for line in out.splitlines())
    assert "UNRELIABLE" in out


def test_linearisation_steps_near_a_bound(fitted):
    """fit_min a hundredth of a standard error above its lower bound: the
    derivative is one-sided with a full SE upwards (not a step of the
    distance to the bound), and equals the plain one-sided difference of
    eq. (21) over one SE, computed here."""
    import dataclasses
    subject, fit = fitted
    se = fit.stderr["fit_min"]
    near = BOUNDS["fit_min"][0] + 0.01 * se
    assert near - BOUNDS["fit_min"][0] > 1e-6 * (BOUNDS["fit_min"][1] - BOUNDS["fit_min"][0])
    moved = dataclasses.replace(fit, fit_min=near)
    s = subject.with_theta(subject.M_max, subject.T_s, near, subject.T_fat)
    lin = linearised_interval(s, REPS, moved, "closed-form")
    assert lin.steps[2] == (0.0, pytest.approx(se, rel=1e-12))
    assert lin.steps[0] == (fit.stderr["M_max"], fit.stderr["M_max"])
    up = closed_form_nrm(s.with_theta(s.M_max, s.T_s, near + se, s.T_fat), REPS).load_kg
    f0 = closed_form_nrm(s, REPS).load_kg
    assert lin.gradient[2] == pytest.approx((up - f0) / se, rel=1e-9)
    assert any("fit_min lies within one standard error of its lower bound" in w
               for w in lin.warnings)


def test_predict_with_fit_carries_intervals(fitted, session):
    subject, fit = fitted
    p = predict(subject, REPS, fit=fit, session=session)
    assert p.closed_form_kg_ci[0] < p.closed_form_kg < p.closed_form_kg_ci[1]
    assert p.simulated_kg_ci[0] < p.simulated_kg < p.simulated_kg_ci[1]
    assert p.conservative_kg == min(p.closed_form_kg_ci[0], p.simulated_kg_ci[0])
    d = p.as_dict()
    assert d["closed_form_kg_ci"] == p.closed_form_kg_ci
    assert d["intervals"]["simulated"]["approach"] == "linearisation"
    only = predict(subject, REPS, method="closed-form", fit=fit, session=session)
    assert only.simulated_kg_ci is None and only.conservative_kg == only.closed_form_kg_ci[0]
    only = predict(subject, REPS, method="simulate", fit=fit, session=session)
    assert only.closed_form_kg_ci is None and only.conservative_kg == only.simulated_kg_ci[0]
    plain = predict(subject, REPS, session=session).as_dict()
    assert plain["closed_form_kg_ci"] is None and plain["conservative_kg"] is None


def test_bad_input(fitted):
    subject, fit = fitted
    with pytest.raises(ValueError, match="is not the fit's estimate"):
        monte_carlo_interval(PERSON2, REPS, fit)
    with pytest.raises(ValueError, match="draws = 5 is out of range; allowed: whole numbers >= 10"):
        monte_carlo_interval(subject, REPS, fit, draws=5)
    with pytest.raises(ValueError, match="method = 'guess' is unknown"):
        linearised_interval(subject, REPS, fit, "guess")
    with pytest.raises(ValueError, match="level = 1.5 is out of range"):
        linearised_interval(subject, REPS, fit, level=1.5)
    with pytest.raises(ValueError, match=r"level = 1 is out of range; allowed: \[0.5, 1\)"):
        linearised_interval(subject, REPS, fit, "closed-form", level=1)
    with pytest.raises(ValueError, match="level = True is not a number"):
        linearised_interval(subject, REPS, fit, "closed-form", level=True)
    a = linearised_interval(subject, REPS, fit, "closed-form", level=np.float32(0.9))
    b = linearised_interval(subject, REPS, fit, "closed-form", level=0.9)
    assert a.level == pytest.approx(0.9) and a.high_kg == pytest.approx(b.high_kg, rel=1e-6)
    with pytest.raises(ValueError, match="reps"):
        nrm_intervals(subject, 0, fit)


def test_cli_predict_mvc_json_and_text(capsys, tmp_path):
    csv = tmp_path / "mvc.csv"
    emulate_mvc(PERSON2, noise=NOISE, seed=4).to_csv(csv)
    argv = ["predict", "--mvc", str(csv), "--shoulder-height", "0.68", "--body-mass", "60",
            "--reps", "10"]
    assert main(argv + ["--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key, est in (("closed_form_kg_ci", "closed_form_kg"), ("simulated_kg_ci", "simulated_kg")):
        ci = data[key]
        assert isinstance(ci, list) and len(ci) == 2
        assert ci[0] < data[est] < ci[1]
    assert data["conservative_kg"] == pytest.approx(min(data["closed_form_kg_ci"][0],
                                                        data["simulated_kg_ci"][0]))
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"95 % interval, closed form  {data['closed_form_kg_ci'][0]:.2f} - " in out
    assert "95 % interval, simulation" in out
    assert f"lower 95 % bound (fit uncertainty only)  {data['conservative_kg']:.2f} kg" in out
    assert "conservative" not in out
    # The model's error is stated beside it, in the text and the JSON.
    assert "25 % on average (median 17 %)" in out and "not a safety margin" in out
    assert "25 % on average (median 17 %)" in data["conservative_note"]
    assert data["conservative_note"].startswith(
        "conservative_kg is the lower 95 % bound (fit uncertainty only)")
    # Without --mvc there is no interval.
    assert main(["predict", "--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58",
                 "--shoulder-height", "0.68", "--body-mass", "60", "--reps", "10",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["closed_form_kg_ci"] is None and data["simulated_kg_ci"] is None


def test_singular_fit_predicts_without_interval(fitted, session):
    """A fit whose Jacobian was singular reports an infinite covariance
    (nrm.experiments.mvc): the prediction stands, without intervals, and
    says why."""
    import dataclasses
    subject, fit = fitted
    singular = dataclasses.replace(fit, covariance=tuple((math.inf,) * 4 for _ in range(4)))
    p = predict(subject, REPS, fit=singular, session=session)
    assert p.closed_form_kg == predict(subject, REPS, session=session).closed_form_kg
    assert p.closed_form_kg_ci is None and p.simulated_kg_ci is None
    assert p.conservative_kg is None
    assert any(w.startswith("no interval: fit.covariance is not finite") for w in p.warnings)


# --- serially correlated (filtered) noise -----------------------------------------

def _ar1_noise(rng, n, sd, rho):
    """Stationary AR(1) noise of marginal SD ``sd`` [N.m] (a first-order
    low-pass filtered white noise, sampled), generated here sample by sample."""
    e = rng.normal(0.0, sd * math.sqrt(1 - rho ** 2), n)
    out = np.empty(n)
    out[0] = rng.normal(0.0, sd)
    for i in range(1, n):
        out[i] = rho * out[i - 1] + e[i]
    return out


def test_coverage_with_correlated_noise(session):
    """Filtered dynamometer noise: SD 2 N.m, lag-1 correlation 0.95 (AR(1)),
    200 recordings of person 2 (one noise-free FMU emulation plus noise per
    seed), closed-form 10-RM intervals by Monte Carlo. Acceptance: the
    central 99.9 % of Binomial(200, 0.95), 179..198. With the covariance of
    independent noise the intervals covered about 40 % (16 of 40)."""
    clean = emulate_mvc(PERSON2, session=session)
    true_cf = closed_form_nrm(PERSON2, REPS).load_kg
    n, hits, warned = 200, 0, 0
    for seed in range(n):
        noise = _ar1_noise(np.random.default_rng(seed), clean.time.size, NOISE, 0.95)
        fit = fit_mvc(MvcRecording(clean.time, clean.moment + noise), model="exact-lag")
        warned += any(is_correlation_note(w) for w in fit.warnings)
        cf = monte_carlo_interval(PERSON2.with_theta(*fit.theta), REPS, fit, "closed-form",
                                  draws=2000)
        hits += cf.low_kg <= true_cf <= cf.high_kg
    print(f"coverage with AR(1) noise, rho 0.95: {hits}/{n}")
    lo, hi = _band(n)
    assert (lo, hi) == (179, 198)
    assert lo <= hits <= hi, f"{hits} of {n} intervals cover"
    assert warned == n


def test_serial_covariance_against_the_dense_sandwich():
    """The recursive filters of nrm.experiments.mvc.serial_covariance against
    the sandwich built with the full n x n AR(1) correlation matrix, two
    recordings stacked (no correlation between them)."""
    from nrm.experiments.mvc import serial_covariance
    rng = np.random.default_rng(3)
    n1, n2 = 150, 120
    jac = rng.normal(size=(n1 + n2, 4)).cumsum(axis=0)
    resid = np.r_[_ar1_noise(rng, n1, 1.0, 0.8), _ar1_noise(rng, n2, 1.0, 0.8)]
    cov, rho = serial_covariance(jac, resid, n1 + n2 - 4, starts=(0, n1))
    num = resid[1:n1] @ resid[:n1 - 1] + resid[n1 + 1:] @ resid[n1:-1]
    assert rho == pytest.approx(num / (resid @ resid), rel=1e-12)
    idx = np.arange(n1 + n2)
    same = (idx[:, None] < n1) == (idx[None, :] < n1)
    R = np.where(same, rho ** np.abs(idx[:, None] - idx[None, :]), 0.0)
    A = np.linalg.inv(jac.T @ jac)
    s2 = resid @ resid / (n1 + n2 - 4)
    assert np.allclose(cov, s2 * A @ jac.T @ R @ jac @ A, rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("n", [1, 7, 32, 33, 1000, 1025, 4097])
def test_the_ar1_filter_is_the_sample_by_sample_recursion(n):
    """nrm.experiments.mvc.ar1_filter (blocks, and blocks of blocks) against
    y[i] = x[i] + rho y[i-1] written out, for rho over the range that
    residual_autocorrelation gives (0..0.999), four slowly varying columns
    as a Jacobian has."""
    from nrm.experiments.mvc import ar1_filter
    rng = np.random.default_rng(n)
    x = rng.normal(size=(n, 4)).cumsum(axis=0)
    for rho in (0.0, 0.3, 0.95, 0.999):
        want = x.copy()
        for i in range(1, n):
            want[i] += rho * want[i - 1]
        got = ar1_filter(x, rho)
        assert got.shape == x.shape
        scale = np.maximum(np.abs(want), np.abs(want).max(axis=0))
        assert np.all(np.abs(got - want) <= 1e-12 * scale), (rho, np.max(np.abs(got - want) / scale))


def test_independent_noise_keeps_the_plain_covariance(session):
    """White noise: the residuals' correlation is near 0, no warning, and the
    standard errors stay within 10 % of sqrt(s2 (J'J)^-1) computed here from
    the paper's eq. (13) by central differences."""
    from tests.reference import central_jacobian, mvc_eq13
    rec = emulate_mvc(PERSON2, noise=NOISE, seed=12, session=session)
    fit = fit_mvc(rec)
    assert fit.residual_correlation < 0.1
    assert not any("correlated" in w for w in fit.warnings)
    theta = np.array(fit.theta)
    J = central_jacobian(mvc_eq13, rec.time, theta, 1e-6)
    r = mvc_eq13(rec.time, *theta) - rec.moment
    plain = np.sqrt(np.diag(r @ r / (r.size - 4) * np.linalg.inv(J.T @ J)))
    got = np.array([fit.stderr[k] for k in PARAMETERS])
    assert np.all(got >= plain * (1 - 1e-6)) and np.all(got <= 1.1 * plain)


def test_joint_fit_correlates_within_each_trial_only(session):
    """Two trials stacked for a joint fit (nrm.experiments.mvc.fit_samples,
    as nrm.experiments.trials does): the residuals' lag-1 autocorrelation
    is taken within each trial, not across the seam, and the covariance
    is widened for it as for one recording."""
    from nrm.experiments.mvc import fit_samples
    from tests.reference import central_jacobian, mvc_eq13
    clean = emulate_mvc(PERSON2, session=session)
    rng = np.random.default_rng(21)
    n = clean.time.size
    t = np.r_[clean.time, clean.time]
    m = np.r_[clean.moment, clean.moment] + np.r_[_ar1_noise(rng, n, NOISE, 0.9),
                                                  _ar1_noise(rng, n, NOISE, 0.9)]
    fit = fit_samples(t, m)
    r = mvc_eq13(t, *fit.theta) - m
    within = (r[1:n] @ r[:n - 1] + r[n + 1:] @ r[n:-1]) / (r @ r)
    assert fit.residual_correlation == pytest.approx(within, rel=1e-6)
    assert 0.8 < fit.residual_correlation < 0.95
    assert any(is_correlation_note(w) for w in fit.warnings)
    # About (1 + rho) / (1 - rho) = 19 times the variance of independent noise.
    theta = np.array(fit.theta)
    J = central_jacobian(mvc_eq13, t, theta, 1e-6)
    plain = r @ r / (t.size - 4) * np.linalg.inv(J.T @ J)
    ratio = fit.stderr["M_max"] ** 2 / plain[0, 0]
    rho = fit.residual_correlation
    assert 0.5 * (1 + rho) / (1 - rho) < ratio < 1.2 * (1 + rho) / (1 - rho)


def test_baseline_error_with_filtered_noise(session):
    """A recording with 2 s of baseline at +30 N.m before the contraction and
    AR(1) noise (SD 2 N.m, rho 0.9): over 150 seeds the removed baseline's
    spread matches the standard error the detection reports (within 25 %;
    the plain sd / sqrt(n) would be sqrt(19) = 4.4 times too small)."""
    from nrm.experiments.recording import RawRecording, detect_contraction
    clean = emulate_mvc(PERSON2, session=session)
    pre = 200
    t = np.arange(1, pre + clean.time.size + 1) / 100.0
    m0 = np.r_[np.zeros(pre), clean.moment] + 30.0
    levels, ses = [], []
    for seed in range(150):
        noise = _ar1_noise(np.random.default_rng(1000 + seed), t.size, NOISE, 0.9)
        d = detect_contraction(RawRecording.of(MvcRecording(t, m0 + noise)))
        levels.append(d.baseline)
        ses.append(d.baseline_sd)
    spread = float(np.std(levels, ddof=1))
    assert np.mean(ses) == pytest.approx(spread, rel=0.25), (np.mean(ses), spread)
