import math
"""MVC emulation through the FMU and the fit of eq. (13)."""

import numpy as np
import pytest

from nrm.experiments.mvc import MvcRecording, emulate_mvc, fit_mvc
from nrm.subject import PERSON2
from reference import PERSON2 as THETA, mvc_eq13

TRUE = np.array([THETA["M_max"], THETA["T_s"], THETA["fit_min"], THETA["T_fat"]])
NAMES = ("M_max", "T_s", "fit_min", "T_fat")


@pytest.fixture(scope="module")
def clean(session):
    return emulate_mvc(PERSON2, duration=20.0, rate=100.0, session=session)


def test_emulated_recording_is_the_fmu_isometric_run(clean):
    assert clean.time.size == 2000
    assert clean.time[0] == pytest.approx(0.01) and clean.time[-1] == pytest.approx(20.0)
    # Close to eq. (13), but not equal: the FMU solves the lag exactly.
    rel = np.abs(clean.moment / mvc_eq13(clean.time, **THETA) - 1)
    assert rel[clean.time >= 1].max() < 0.01 and rel.max() > 1e-4


def test_noise_free_fit_bias_is_the_product_form_bias(clean):
    """Eq. (13) multiplies lag and fatigue; the exact lag response is
    M_max [fit_min (1 - e^-t/Ts) + (1 - fit_min)(e^-t/Tf - e^-t/Ts)/(1 - eps)],
    eps = T_s/T_fat. Matching its slow part with eq. (13) needs
    M_max' = M_max (1 + b), fit_min' = fit_min / (1 + b),
    b = (1 - fit_min) eps / (1 - eps) = 0.67 % for person 2; T_fat is unbiased
    and T_s absorbs the rest. Every estimate stays within 1 % of the truth."""
    fit = fit_mvc(clean)
    eps = THETA["T_s"] / THETA["T_fat"]
    b = (1 - THETA["fit_min"]) * eps / (1 - eps)
    bias = np.array(fit.theta) / TRUE - 1
    assert b == pytest.approx(0.0067, abs=1e-4)
    assert bias[0] == pytest.approx(b, abs=2e-4)
    assert bias[2] == pytest.approx(1 / (1 + b) - 1, abs=2e-4)
    assert abs(bias[3]) < 1e-4
    assert abs(bias[1]) < 0.01
    assert np.all(np.abs(bias) < 0.01)
    assert fit.warnings == []
    assert fit.residual_rms < 0.01  # N.m: eq. (13) describes the curve closely


def test_exact_lag_model_recovers_theta(clean):
    fit = fit_mvc(clean, model="exact-lag")
    np.testing.assert_allclose(fit.theta, TRUE, rtol=1e-6)
    assert fit.model == "exact-lag"


def _noisy(clean, sigma=2.0, seeds=20):
    """The recordings ``emulate_mvc(PERSON2, noise=sigma, seed=s)`` for s <
    ``seeds``: the noise-free emulation ``clean`` with the noise emulate_mvc
    adds (the FMU runs once)."""
    return [MvcRecording(clean.time, clean.moment + np.random.default_rng(seed).normal(
        0.0, sigma, clean.moment.size)) for seed in range(seeds)]


def _coverage(fits, truth=TRUE):
    inside = np.zeros(4, dtype=int)
    for fit in fits:
        for i, name in enumerate(NAMES):
            lo, hi = fit.ci95[name]
            inside[i] += lo <= truth[i] <= hi
    return inside


def test_confidence_intervals_cover_the_truth(session, clean):
    """20 noisy MVCs (SD 2 N.m, about 2 % of M_max).

    If the 95 % intervals are right, the count of intervals holding the
    truth is Binomial(20, 0.95): P(count <= 16) = 1.6 %, so >= 17 of 20 is a
    bar a correct method fails rarely, while intervals too narrow by a third
    (true coverage about 84 %) fail it more often than not.

    With the exact lag the truth is the model's own parameter: all four
    pass. With eq. (13) T_s and T_fat pass too, but the product-form bias of
    M_max and fit_min (0.8 N.m, 0.004: about 4 standard errors at this noise)
    puts the true values outside; the intervals do cover the bias-shifted
    values (the noise-free eq. 13 fit), which shows that the intervals
    themselves are right and the bias is the model's.
    The 20 recordings are made once (checked against emulate_mvc on the
    first) and fitted once by each model.
    """
    recordings = _noisy(clean)
    np.testing.assert_array_equal(
        recordings[0].moment, emulate_mvc(PERSON2, noise=2.0, seed=0, session=session).moment)
    exact = _coverage([fit_mvc(r, model="exact-lag") for r in recordings])
    assert np.all(exact >= 17), exact
    fits = [fit_mvc(r, model="eq13") for r in recordings]
    eq13 = _coverage(fits)
    assert eq13[1] >= 17 and eq13[3] >= 17, eq13
    assert eq13[0] <= 5 and eq13[2] <= 10, eq13
    shifted = np.array(fit_mvc(clean).theta)
    assert np.all(_coverage(fits, truth=shifted) >= 17)


def test_fit_at_a_bound_warns_about_linear_decline():
    # Persons 3 and 5 of the paper: an almost linear decline of the moment.
    t = np.linspace(0.01, 20, 2000)
    m = 150 * (1 - np.exp(-t / 0.1)) * (1 - 0.02 * t)
    fit = fit_mvc(MvcRecording(t, m))
    assert fit.fit_min == pytest.approx(0.05)
    assert any("fit_min ended at its lower bound 0.05" in w and "linearly" in w
               for w in fit.warnings)


def test_csv_round_trip_and_errors(tmp_path, clean):
    path = tmp_path / "mvc.csv"
    clean.to_csv(path)
    assert path.read_text().splitlines()[0] == "time_s,moment_Nm"
    back = MvcRecording.from_csv(path)
    np.testing.assert_array_equal(back.time, clean.time)
    np.testing.assert_array_equal(back.moment, clean.moment)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,M\n0,1\n")
    with pytest.raises(ValueError, match="header time_s,moment_Nm"):
        MvcRecording.from_csv(bad)
    bad.write_text("time_s,moment_Nm\n0.1,abc\n")
    with pytest.raises(ValueError, match="two numbers"):
        MvcRecording.from_csv(bad)
    with pytest.raises(ValueError, match="at least 8 samples"):
        MvcRecording([0.1, 0.2], [1.0, 2.0])
    with pytest.raises(ValueError, match="increase"):
        MvcRecording(np.r_[np.arange(1, 10), 5.0] * 0.1, np.ones(10))


@pytest.mark.parametrize("kwargs, text", [
    ({"duration": -1}, "duration = -1 is out of range; allowed: (0, inf) s"),
    ({"rate": 0}, "rate = 0 is out of range; allowed: (0, inf) Hz"),
    ({"noise": -0.5}, "noise = -0.5 is out of range; allowed: [0, inf) N.m"),
    ({"duration": 1.005, "rate": 100}, "whole number of samples"),
])
def test_emulation_argument_errors(session, kwargs, text):
    with pytest.raises(ValueError) as err:
        emulate_mvc(PERSON2, session=session, **kwargs)
    assert text in str(err.value)


def test_fit_model_argument():
    with pytest.raises(ValueError, match="model = 'exact' is unknown; allowed: eq13, exact-lag"):
        fit_mvc(MvcRecording(np.arange(1, 20) * 0.1, np.ones(19)), model="exact")


def test_fit_reports_a_covariance_matching_its_standard_errors():
    from nrm.experiments.mvc import PARAMETERS, emulate_mvc, fit_mvc
    from nrm.subject import PERSON2
    fit = fit_mvc(emulate_mvc(PERSON2, noise=1.0, seed=3))
    cov = np.array(fit.covariance)
    assert cov.shape == (4, 4)
    assert np.allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    for i, name in enumerate(PARAMETERS):
        assert math.isclose(math.sqrt(cov[i, i]), fit.stderr[name], rel_tol=1e-12)
