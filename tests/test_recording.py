"""Real MVC recordings: reading device exports, detecting the contraction,
plausibility and model-adequacy warnings, repeated trials.

The contraction comes from the FMU's isometric mode (``emulate_mvc``); what
a device adds (a baseline before, its offset and drift, noise, the onset
delay, the release at the end, another clock, units, file formats) is added
here, written independently of the code under test.
"""

import numpy as np
import pytest

from nrm.experiments.mvc import MvcRecording, emulate_mvc, fit_mvc
from nrm.experiments.detection import detect_contraction
from nrm.experiments.recording import fit_recording
from nrm.experiments.recording_files import RawRecording, read_recording
from nrm.experiments.units import MOMENT_UNITS
from nrm.experiments.trials import fit_trials
from nrm.subject import PERSON2

RATE = 100.0          # device sampling rate [Hz]
FINE = 5              # the FMU runs 5 times finer, so the onset falls between samples
FT_LBF = 0.3048 * 4.4482216152605   # N.m per ft.lbf (international foot and pound-force)


@pytest.fixture(scope="module")
def contraction(session):
    """Noise-free 20 s contraction of person 2 at 500 Hz from the FMU."""
    return emulate_mvc(PERSON2, duration=20.0, rate=RATE * FINE, session=session)


@pytest.fixture(scope="module")
def other_person(session):
    return emulate_mvc(PERSON2.with_theta(100.0, 0.11, 0.5, 9.0), duration=20.0,
                       rate=RATE * FINE, session=session)


@pytest.fixture(scope="module")
def reference(session):
    """The noise-free eq. (13) fit of the contraction at the device's rate (the
    product form's bias included: what a perfect detection gives)."""
    return fit_mvc(emulate_mvc(PERSON2, duration=20.0, rate=RATE, session=session))


def device(c, shift=2, pre=2.0, post=3.0, start=100.0, offset=30.0, drift=0.0, noise=2.0,
           seed=1, tau_release=0.11):
    """A device's recording of contraction ``c``: ``pre`` s of baseline, the
    onset ``shift`` fine steps after a device sample, the release after the
    contraction (the moment decays with time constant ``tau_release``),
    ``post`` s of baseline (negative: the recording ends that much before
    the release), the clock starting at ``start`` s, a baseline ``offset``
    [N.m] and ``drift`` [N.m/s], Gaussian noise SD ``noise`` [N.m].

    Returns the RawRecording, the true onset and the true release [s]."""
    dtf = 1.0 / (RATE * FINE)
    tc, mc = np.r_[0.0, c.time], np.r_[0.0, c.moment]
    duration = tc[-1]
    onset = start + pre + shift * dtf
    n = int(round((pre + duration + post) * RATE))
    t = start + np.arange(n) / RATE
    s = t - onset
    y = np.interp(s, tc, mc, left=0.0)
    after = s > duration
    y[after] = mc[-1] * np.exp(-(s[after] - duration) / tau_release)
    m = y + offset + drift * (t - t[0]) + np.random.default_rng(seed).normal(0.0, noise, n)
    return RawRecording(t, m), onset, onset + duration


def write(path, header, rows, delimiter=",", decimal=".", bom=False):
    def cell(x):
        text = repr(float(x))
        return text.replace(".", ",") if decimal == "," else text
    lines = [delimiter.join(header)] + [delimiter.join(cell(x) for x in r) for r in rows]
    data = ("\n".join(lines) + "\n").encode("utf-8")
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + data)
    return path


# --- reading -------------------------------------------------------------------

FORMATS = [
    # header, delimiter, decimal, bom, time factor (s -> file), moment factor (N.m -> file)
    (["time_s", "moment_Nm"], ",", ".", False, 1.0, 1.0),
    (["time_ms", "moment_Nm"], ",", ".", False, 1e3, 1.0),
    (["Time [s]", "Moment (kNm)"], ";", ",", False, 1.0, 1e-3),
    (["Zeit [ms]", "Drehmoment [Nm]"], ";", ",", True, 1e3, 1.0),
    (["t (s)", "torque_ftlb"], "\t", ",", False, 1.0, 1 / FT_LBF),
    (["sample", "Time [s]", "Force [N]", "Torque [N.m]"], "\t", ".", True, 1.0, 1.0),
]


@pytest.mark.parametrize("header, delimiter, decimal, bom, tf, mf", FORMATS)
def test_formats_are_read_in_si_units(tmp_path, header, delimiter, decimal, bom, tf, mf):
    rng = np.random.default_rng(0)
    t = 100.0 + np.cumsum(rng.uniform(0.005, 0.015, 50))       # uneven, from 100 s
    m = 50 + 10 * rng.standard_normal(50)
    if len(header) == 4:
        rows = np.column_stack([np.arange(50), t * tf, 3 * m, m * mf])
    else:
        rows = np.column_stack([t * tf, m * mf])
    path = write(tmp_path / "r.csv", header, rows, delimiter, decimal, bom)
    raw = read_recording(path)
    np.testing.assert_allclose(raw.time, t, rtol=1e-12)
    np.testing.assert_allclose(raw.moment, m, rtol=1e-12)
    assert raw.delimiter == delimiter and raw.decimal == decimal and raw.bom == bom
    assert raw.how == {"time_column": "header", "moment_column": "header",
                       "time_unit": "header", "moment_unit": "header"}


def test_metadata_quotes_and_a_row_of_units(tmp_path):
    path = tmp_path / "device.csv"
    path.write_text('Device;"Trunk; isometric"\nPatient;007\n"Time";"Torque"\n"ms";"N.m"\n'
                    + "".join(f"{10 * i};{i},5\n" for i in range(1, 21)))
    raw = read_recording(path)
    assert raw.time_column == "Time [ms]" and raw.moment_column == "Torque [N.m]"
    np.testing.assert_allclose(raw.time, np.arange(1, 21) * 0.01)
    np.testing.assert_allclose(raw.moment, np.arange(1, 21) + 0.5)


def test_units_and_columns_can_be_given(tmp_path):
    t = np.arange(1, 21) * 0.01
    m = np.linspace(10, 30, 20)
    path = write(tmp_path / "r.csv", ["a", "b", "c"], np.column_stack([t * 1e3, m, m / FT_LBF]))
    with pytest.raises(ValueError, match="--time-column"):
        read_recording(path)
    with pytest.raises(ValueError, match="unit of the time column 'a'.*--time-unit"):
        read_recording(path, time_column="a", moment_column="3")
    raw = read_recording(path, time_column="a", moment_column="3", time_unit="ms",
                         moment_unit="ftlb")
    np.testing.assert_allclose(raw.time, t)
    np.testing.assert_allclose(raw.moment, m)
    assert raw.moment_column == "c" and raw.how["moment_unit"] == "given"
    assert MOMENT_UNITS["ftlb"] == pytest.approx(1.3558179483314004, rel=1e-15)


@pytest.mark.parametrize("text, message", [
    ("time,force\n1,2\n2,3\n", "none of the columns 'time', 'force' looks like the moment"),
    ("time,moment\n" + "".join(f"{i},{i}\n" for i in range(10)),
     "unit of the time column 'time' is not in its name"),
    ("1,2\n3,4\n", "holds numbers, not column names"),
    ("time_s,moment_Nm\n1,2\n0.5,3\n" + "".join(f"{i},1\n" for i in range(2, 10)),
     "must increase strictly"),
    ("time_s;moment_Nm\n1,0;1.000,5\n", "thousands separators are not allowed"),
    ("time_s moment_Nm\n1 2\n", "no comma, semicolon or tab"),
])
def test_bad_files_are_refused_with_a_clear_message(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_recording(path)


# --- detection -------------------------------------------------------------------

CASES = {
    "baseline and offset": {},
    "pre-trigger (negative times)": {"start": -2.0},
    "drift with a baseline after the release": {"drift": 0.5},
    "recording ends in the contraction": {"post": -1.0},
    "short baseline, other clock": {"pre": 0.3, "start": 1234.5},
    "more noise": {"noise": 5.0, "seed": 4},
    "slow release": {"tau_release": 0.6, "post": 5.0},
}


@pytest.mark.parametrize("case", list(CASES))
def test_detection_and_fit_of_device_recordings(session, contraction, reference, case):
    """Tolerances: onset within 1 sample (10 ms), release within 3 samples
    (5 for a slow release, time constant 0.6 s),
    baseline at the onset within 0.25 noise SD, the noise SD within 15 %;
    every parameter within 3 standard errors (which include the onset's and
    the baseline's uncertainty) of the noise-free fit over the same window
    (one 95 % interval misses 1 time in 20; over the 28 checks here, 3 SE
    keep a correct method's false alarms near 5 %)."""
    kw = CASES[case]
    raw, onset, release = device(contraction, **kw)
    result = fit_recording(raw)
    d = result.detection
    noise = kw.get("noise", 2.0)
    assert abs(d.onset - onset) < 1.0 / RATE
    if kw.get("post", 3.0) < 0:
        assert d.release is None
        assert d.duration == pytest.approx(raw.time[-1] - onset, abs=0.02)
    else:
        assert abs(d.release - release) <= (5.0 if "tau_release" in kw else 3.0) / RATE
    if d.duration < 19.9:     # the noise-free fit over the same (shorter) window
        reference = fit_mvc(emulate_mvc(PERSON2, duration=round(d.duration * RATE) / RATE,
                                        rate=RATE, session=session))
    true_base = kw.get("offset", 30.0) + kw.get("drift", 0.0) * (onset - raw.time[0])
    assert abs(d.baseline - true_base) < 0.25 * noise
    assert d.noise == pytest.approx(noise, rel=0.15)
    assert d.drift == pytest.approx(kw.get("drift", 0.0), abs=0.05)
    assert d.recording.time[0] > 0 and d.recording.time[0] <= 1.0 / RATE
    for i, name in enumerate(("M_max", "T_s", "fit_min", "T_fat")):
        se = result.fit.stderr[name]
        assert abs(result.fit.theta[i] - reference.theta[i]) < 3 * se, (name, se)
    assert result.warnings == (), result.warnings


def test_intervals_include_the_detection_uncertainty(contraction, reference):
    """Over 20 noisy device recordings (onset between samples, 2 s of
    baseline, SD 2 N.m) the 95 % intervals of T_s and M_max hold the
    noise-free values at least 16 times (P(<= 15 | 95 %) = 1.6 %). The
    fit's own intervals, which take the onset and baseline as known, hold
    T_s about 12 times in 20: the onset's uncertainty (a quarter of a
    sample) moves T_s by more than its own standard error. (Measured over
    40 seeds: the rise fit's onset standard error is about 20 % low, 1.9
    against 2.3 ms, so T_s's intervals cover about 90 %; those of M_max,
    fit_min and T_fat hardly depend on the onset.)"""
    inside = np.zeros(2, dtype=int)
    own = 0
    for seed in range(20):
        raw, *_ = device(contraction, seed=100 + seed, shift=seed % FINE)
        result = fit_recording(raw)
        for k, name in enumerate(("T_s", "M_max")):
            lo, hi = result.fit.ci95[name]
            inside[k] += lo <= getattr(reference, name) <= hi
        plain = fit_mvc(result.detection.recording)
        lo, hi = plain.ci95["T_s"]
        own += lo <= reference.T_s <= hi
    assert np.all(inside >= 16), inside
    assert own <= 15, own


def test_own_emulated_files_keep_their_fit(session, tmp_path):
    """nrm's own files start at the contraction (t = 1/rate): the time origin
    stays 0 and nothing is removed, so the fit is fit_mvc's, bit for bit."""
    rec = emulate_mvc(PERSON2, noise=2.0, seed=2, session=session)
    rec.to_csv(tmp_path / "mvc.csv")
    result = fit_recording(tmp_path / "mvc.csv")
    assert result.detection.onset == pytest.approx(0.0, abs=1e-12)
    assert result.detection.has_baseline is False and result.detection.noise is None
    assert result.theta == fit_mvc(rec).theta
    assert result.warnings == ()
    # A slow sensor (T_s = 0.5 s): 35 samples to half the peak, still no baseline.
    slow = emulate_mvc(PERSON2.with_theta(119.82, 0.5, 0.58, 6.99), noise=2.0, seed=2,
                       session=session)
    result = fit_recording(slow)
    assert result.detection.has_baseline is False and result.detection.onset == pytest.approx(0)
    assert result.theta == fit_mvc(slow).theta


def test_time_origin_at_100_s_gives_the_same_fit(session, tmp_path):
    """Issue reproduction: time stamps from 100 s (session time) gave a 10-RM
    of 225 kg; now the origin is found and the fit is the original's."""
    rec = emulate_mvc(PERSON2, noise=2.0, seed=3, session=session)
    shifted = MvcRecording(rec.time + 100.0, rec.moment)
    shifted.to_csv(tmp_path / "late.csv")
    result = fit_recording(tmp_path / "late.csv")
    assert result.detection.onset == pytest.approx(100.0, abs=1e-9)
    np.testing.assert_allclose(result.theta, fit_mvc(rec).theta, rtol=1e-6)


def test_baseline_offset_no_longer_inflates_m_max(contraction, reference):
    """Issue reproduction: +30 N.m on the sensor inflated M_max by 25 %."""
    raw, *_ = device(contraction, offset=30.0)
    assert fit_recording(raw).fit.M_max == pytest.approx(reference.M_max, rel=0.01)


def test_no_contraction_is_an_error(contraction):
    t = 10 + np.arange(2000) / RATE
    flat = RawRecording(t, 5 + np.random.default_rng(0).normal(0, 1, t.size))
    with pytest.raises(ValueError, match="no contraction found"):
        detect_contraction(flat)
    raw, *_ = device(contraction)
    with pytest.raises(ValueError, match="sign reversed"):
        detect_contraction(RawRecording(raw.time, -raw.moment))


def test_drift_without_a_baseline_after_the_release_is_warned_about(contraction):
    """Only the baseline before the onset: its level at the onset is removed
    and the drift (significant over 5 s of baseline) is warned about."""
    raw, onset, _ = device(contraction, pre=5.0, post=-1.0, drift=1.0)
    result = fit_recording(raw)
    assert result.detection.drift == 0.0
    assert result.detection.baseline == pytest.approx(30.0 + 1.0 * (onset - raw.time[0]), abs=0.5)
    assert any("drifts by" in w and "only its level at the onset" in w for w in result.warnings)


# --- warnings ------------------------------------------------------------------------

def test_implausible_parameters_warn(session, contraction):
    """A moment recorded in kN.m but read as N.m gives M_max of 0.12 N.m.
    The plausible ranges are the table's, the same the prediction's subject
    warnings quote: one range per parameter."""
    raw, *_ = device(contraction)
    tiny = RawRecording(raw.time, raw.moment / 1000.0)
    warnings = fit_recording(tiny).warnings
    assert any("M_max = " in w and "implausible (plausible: [30, 600] N.m)" in w
               for w in warnings), warnings
    slow = emulate_mvc(PERSON2.with_theta(120.0, 0.11, 0.5, 400.0), duration=20.0,
                       session=session)
    w = fit_recording(slow).warnings
    assert any("T_fat = " in x and "plausible: [1, 200] s" in x for x in w), w
    lag = emulate_mvc(PERSON2.with_theta(120.0, 1.5, 0.5, 7.0), duration=20.0, session=session)
    w = fit_recording(lag).warnings
    assert any("T_s = " in x and "plausible: [0.01, 1] s" in x for x in w), w
    from nrm.subject import Subject
    subject = Subject(M_max=120.0, T_fat=400.0, fit_min=0.5)
    assert any("plausible: [1, 200] s" in x for x in subject.warnings())


def _noisy_under_load(raw, seed, sd=6.0):
    """A strain gauge that is noisy under load: white noise of ``sd`` [N.m]
    added while the moment is above 60 N.m (no physiological tremor, which
    is correlated and no excess noise)."""
    extra = np.random.default_rng(seed).normal(0.0, sd, raw.time.size)
    return RawRecording(raw.time, raw.moment + extra * (raw.moment > 60))


def test_residuals_much_larger_than_the_baseline_noise_warn(contraction):
    raw, *_ = device(contraction, noise=0.5)
    warnings = fit_recording(_noisy_under_load(raw, 0)).warnings
    assert any("times the baseline noise" in w and "more than 3" in w for w in warnings)


def test_linear_decline_warns_and_exponential_does_not(contraction):
    """Persons 3 and 5 of the paper: a linear decline."""
    t = np.arange(1, 2001) / RATE
    m = 150 * (1 - np.exp(-t / 0.1)) * (1 - 0.02 * t) + np.random.default_rng(1).normal(0, 1, t.size)
    result = fit_recording(MvcRecording(t, m))
    assert result.linearity.linear
    assert any("looks linear rather than exponential" in w for w in result.warnings)
    raw, *_ = device(contraction)
    assert not fit_recording(raw).linearity.linear


def _independent_f(t, m, start):
    """The nested F statistic of line against c + b exp(-(t - t0)/tau) over
    t >= start, computed here with numpy's polyfit and scipy's curve_fit."""
    from scipy.optimize import curve_fit
    phase = t >= start
    tp, mp = t[phase], m[phase]
    n = tp.size
    rss_line = float(np.sum((np.polyval(np.polyfit(tp, mp, 1), tp) - mp) ** 2))
    s = tp - tp[0]
    best = rss_line
    for tau in (0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 1000.0):
        try:
            p, _ = curve_fit(lambda x, c, b, k: c + b * np.exp(-x * k), s, mp,
                             p0=(mp[-1], mp[0] - mp[-1], 1 / tau), maxfev=20000)
        except RuntimeError:
            continue
        best = min(best, float(np.sum((p[0] + p[1] * np.exp(-s * p[2]) - mp) ** 2)))
    return (rss_line - best) / (best / (n - 3))


def test_linearity_f_statistic_is_the_nested_test(contraction):
    """F = (RSS_line - RSS_exp) / 1 / (RSS_exp / (n - 3)) with the exponential
    fitted to the fatigue phase: never negative (it was -838 here, from the
    whole-recording fit's residuals over the phase)."""
    t = np.arange(1, 2001) / RATE
    m = 120 * (1 - np.exp(-t / 0.11)) * (1 - 0.02 * t) + np.random.default_rng(1).normal(0, 1, t.size)
    result = fit_recording(MvcRecording(t, m))
    check = result.linearity
    assert check.f_statistic >= 0 and check.rss_exponential <= check.rss_line
    assert check.f_statistic == pytest.approx(_independent_f(t, m, check.start), rel=0.02, abs=0.05)
    assert check.linear
    # One warning about the linear decline, not two.
    assert sum("linear" in w for w in result.warnings) == 1, result.warnings
    assert not any("poorly identified" in w for w in result.warnings), result.warnings
    raw, *_ = device(contraction)
    fit = fit_recording(raw)
    y = fit.detection.recording
    assert fit.linearity.f_statistic == pytest.approx(
        _independent_f(y.time, y.moment, fit.linearity.start), rel=0.02)
    assert fit.linearity.f_statistic > fit.linearity.f_critical


def test_sign_hint_only_for_a_clear_fall(contraction):
    raw, onset, _ = device(contraction, offset=0.0)
    with pytest.raises(ValueError, match="sign reversed"):
        detect_contraction(RawRecording(raw.time, -raw.moment))
    for seed in range(6):
        noise = RawRecording(raw.time, 3.0 + np.random.default_rng(seed).normal(0, 1, raw.time.size))
        with pytest.raises(ValueError, match="no contraction found") as e:
            detect_contraction(noise)
        assert "sign" not in str(e.value)


def test_contraction_longer_than_the_limit_is_an_error():
    """100 Hz, a 700 s plateau: beyond recording_duration (600 s)."""
    t = np.arange(0, 710, 0.01)
    m = np.where(t > 5.0, 100.0 * (1 - np.exp(-(t - 5.0) / 0.1)), 0.0)
    m = m + np.random.default_rng(0).normal(0, 0.5, t.size)
    with pytest.raises(ValueError, match=r"contraction 11\.7 min long.*time column in ms.*"
                                         r"recording_duration"):
        detect_contraction(RawRecording(t, m))


# --- trials ----------------------------------------------------------------------------

def test_three_trials_jointly(contraction, reference):
    raws = [device(contraction, shift=s, offset=10.0 * s, pre=1.0 + s, start=50.0 * s,
                   seed=10 + s)[0] for s in range(3)]
    result = fit_trials(raws)
    assert len(result.trials) == 3
    onsets = [r.detection.onset for r in result.trials]
    assert onsets == pytest.approx([1.004, 52.006, 103.008], abs=0.01)
    for i, name in enumerate(("M_max", "fit_min", "T_fat")):
        k = ("M_max", "T_s", "fit_min", "T_fat").index(name)
        lo, hi = result.joint.ci95[name]
        assert lo <= reference.theta[k] <= hi, name
        assert result.average.theta[k] == pytest.approx(reference.theta[k], rel=0.02)
    assert result.joint.stderr["M_max"] < result.trials[0].fit.stderr["M_max"]
    assert result.disagree == [] and result.warnings == ()
    assert set(result.sd) == {"M_max", "T_s", "fit_min", "T_fat"}


def test_a_trial_of_another_person_is_flagged(contraction, other_person):
    raws = [device(contraction, seed=20)[0], device(contraction, seed=21)[0],
            device(other_person, seed=22)[0]]
    result = fit_trials(raws)
    assert {"M_max", "fit_min"} <= set(result.disagree)
    assert any("disagree beyond their noise" in w for w in result.warnings)


def test_trials_do_not_repeat_the_residual_warning_for_the_joint_fit(contraction):
    trials = []
    for seed in (1, 2):
        raw, *_ = device(contraction, noise=0.5, seed=seed)
        trials.append(_noisy_under_load(raw, seed))
    warnings = fit_trials(trials).warnings
    assert sum("the residual RMS" in w for w in warnings) == 2, warnings
    assert not any(w.startswith("joint fit: the residual RMS") for w in warnings), warnings


def test_trials_with_a_singular_fit_are_not_judged_as_agreeing(contraction, other_person,
                                                                monkeypatch):
    """A trial whose fit has no finite standard error (a singular Jacobian)
    would get no weight, and the agreement test would pass whatever the
    trials say: it is reported as not judged instead."""
    import dataclasses
    import math

    from nrm.experiments import trials as trials_module
    real = trials_module.fit_recording
    calls = []

    def singular_third(source, **kw):
        result = real(source, **kw)
        calls.append(source)
        if len(calls) == 3:
            fit = dataclasses.replace(result.fit, stderr={k: math.inf for k in result.fit.stderr})
            result = dataclasses.replace(result, fit=fit)
        return result

    monkeypatch.setattr(trials_module, "fit_recording", singular_third)
    raws = [device(contraction, seed=20)[0], device(contraction, seed=21)[0],
            device(other_person, seed=22)[0]]
    result = fit_trials(raws)
    assert any("could not be judged" in w for w in result.warnings), result.warnings
    assert not any("disagree beyond their noise" in w for w in result.warnings)
