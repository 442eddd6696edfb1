"""Is the fit of an MVC recording to be trusted? Plausibility and model adequacy.

The warnings here make a prediction *unreliable*: parameters outside
their plausible range (:func:`plausibility_warnings`), a residual much
larger than the baseline noise, a contraction too short to identify the
fatigue (:func:`duration_warnings`), a decline that looks linear
(:func:`linearity_check`), and a systematic pattern in the residuals
after whitening them for their AR(1) correlation (:func:`residual_pattern`):
the curve itself does not fit. Correlated residuals alone are no such
warning: a device's low-pass filter correlates them, and the AR(1)
covariance of the fit (:func:`nrm.experiments.mvc.serial_covariance`)
already widens the intervals for it.

Units: time [s], moment [N.m].
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri, fdtri

from nrm.limits import limit

#: Plausible ranges of the fitted parameters: the table's (nrm.limits), the
#: same ranges the prediction's subject warnings use.
PLAUSIBLE = {name: tuple(limit(name).plausible) for name in ("M_max", "T_fat", "T_s")}

#: The fatigue (fit_min, T_fat) is poorly identified when the contraction is
#: shorter than MIN_FATIGUE_SPANS T_fat (the fatigue term has then decayed to
#: less than e^-2 = 13.5 % of its span, so the end level is extrapolated) or
#: than MIN_CONTRACTION s.
MIN_FATIGUE_SPANS = 2.0
MIN_CONTRACTION = 10.0
#: Residual RMS above this many baseline noise SDs is "much larger than the noise".
RESIDUAL_NOISE_FACTOR = 3.0
#: A patient's own fluctuation of the effort (a tremor, a slow 0.3-2 Hz
#: wavering, typically 1-3 % of the MVC) floors the noise of a recording's fit.
PHYSIOLOGICAL_FRACTION = 0.01
#: The residual RMS is judged after this many rise time constants T_s ...
RISE_SPANS = 5.0
#: ... and this many periods of a declared filter's cut-off [1/Hz = s].
FILTER_SETTLING = 3.0
#: Floor of the noise in that comparison, as a fraction of M_max (a sensor's resolution).
NOISE_FLOOR_FRACTION = 1e-3
#: Significance level of the test "the decline is no better described by the
#: exponential than by a straight line".
LINEARITY_LEVEL = 0.01


def duration_text(seconds):
    """A duration as text: ``0.01 s``, ``20.00 s``, ``5.2 min``, ``3.3 h``."""
    if seconds < 1.0:
        return f"{seconds:.3g} s"
    if seconds < 120.0:
        return f"{seconds:.2f} s"
    if seconds < 7200.0:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def moving_median(y, w=5):
    """The running median of ``y`` over ``w`` samples (``y`` itself if shorter)."""
    if y.size < w:
        return y.copy()
    if w % 2:
        # The same order statistic over the same windows (the ends padded
        # with the nearest sample), in scipy's O(n log w) filter.
        from scipy.ndimage import median_filter
        return median_filter(np.asarray(y, dtype=float), size=w, mode="nearest")
    h = w // 2
    pad = np.r_[np.full(h, y[0]), y, np.full(h, y[-1])]
    windows = np.lib.stride_tricks.sliding_window_view(pad, w)
    return np.median(windows, axis=1)


def plausibility_warnings(fit, noise=None, recording=None, filter_hz=None):
    """Warnings for a fit whose parameters or residuals are implausible.

    M_max, T_fat or T_s outside its plausible range in the table of
    allowed values (:data:`PLAUSIBLE`, from :mod:`nrm.limits`); the residual RMS more than
    :data:`RESIDUAL_NOISE_FACTOR` (3) times the baseline noise ``noise``
    [N.m] (floored at 0.1 % of M_max, a sensor's resolution). Parameters
    at a bound are warned about by the fit itself. With the ``recording``,
    the residual RMS is judged outside the rise (after :data:`RISE_SPANS`
    T_s and, with a declared filter, :data:`FILTER_SETTLING` / ``filter_hz``
    [s]) and whitened with the residuals' lag-1 autocorrelation: a device's
    low-pass filter distorts the fast rise, which eq. (13) cannot follow,
    and shrinks the baseline noise it is compared with; a slow fluctuation
    of the effort (0.3-2 Hz) or a tremor is correlated, not excess noise, and
    the noise is then floored at :data:`PHYSIOLOGICAL_FRACTION` of M_max.

    Parameters
    ----------
    fit : nrm.experiments.mvc.MvcFit
    noise : float, optional
        Baseline noise SD [N.m]; without it the residuals are not judged.
    recording : nrm.experiments.mvc.MvcRecording, optional
        The fitted samples (time [s] since the onset, moment [N.m]).
    filter_hz : float, optional
        The device's declared low-pass cut-off [Hz].

    Returns
    -------
    list of str
    """
    out = []
    for name in PLAUSIBLE:
        v = getattr(fit, name)
        entry = limit(name)
        if entry.warning(v) is not None:
            out.append(f"{name} = {v:.4g}{entry.unit_text()} is physiologically implausible "
                       f"(plausible: {entry.plausible_text()}): check the recording, "
                       "its units and the detected contraction")
    if noise is not None:
        floor = max(noise, (NOISE_FLOOR_FRACTION if recording is None
                            else PHYSIOLOGICAL_FRACTION) * abs(fit.M_max))
        rms = fit.residual_rms if recording is None else _rms_after_rise(fit, recording,
                                                                         filter_hz)
        if rms > RESIDUAL_NOISE_FACTOR * floor:
            out.append(f"the residual RMS {rms:.3g} N.m is "
                       f"{rms / floor:.1f} times the baseline noise "
                       f"{noise:.3g} N.m (more than {RESIDUAL_NOISE_FACTOR:g}): eq. (13) does "
                       "not describe this curve well")
    return out


def _rms_after_rise(fit, recording, filter_hz):
    """RMS residual [N.m] after the rise (see :func:`plausibility_warnings`);
    of all samples when fewer than half remain."""
    from nrm.formulas.analytic import mvc_moment, mvc_moment_exact_lag
    curve = mvc_moment if fit.model == "eq13" else mvc_moment_exact_lag
    t = np.asarray(recording.time, dtype=float)
    resid = curve(t, *fit.theta) - np.asarray(recording.moment, dtype=float)
    settle = RISE_SPANS * fit.T_s + (FILTER_SETTLING / filter_hz if filter_hz else 0.0)
    after = t > settle
    if np.count_nonzero(after) < 0.5 * t.size:
        after = np.ones(t.size, dtype=bool)
    r = resid[after]
    rho = float(fit.residual_correlation)
    if rho > 0 and r.size > 2:
        # Whitened: a slow fluctuation of the patient's effort (or a filter's
        # correlation) is no excess noise; AR(1) innovations scaled back to
        # white noise's SD, sqrt(1 + rho^2).
        r = (r[1:] - rho * r[:-1]) / math.sqrt(1.0 + rho * rho)
    return float(np.sqrt(np.mean(r ** 2)))


def duration_warnings(duration, fit):
    """A warning when the contraction is too short to identify the fatigue.

    Shorter than :data:`MIN_FATIGUE_SPANS` (2) T_fat or :data:`MIN_CONTRACTION`
    (10) s: the fatigue term has not decayed to e^-2 = 13.5 % of its span,
    so the end level fit_min is extrapolated and trades off against T_fat
    (the paper records 20 s; its persons 3 and 5, with T_fat 37 and 29 s,
    ended at the fit_min bound).

    Parameters
    ----------
    duration : float
        The fitted contraction [s].
    fit : nrm.experiments.mvc.MvcFit

    Returns
    -------
    list of str
    """
    need = max(MIN_FATIGUE_SPANS * fit.T_fat, MIN_CONTRACTION)
    if duration >= need:
        return []
    why = (f"{MIN_FATIGUE_SPANS:g} T_fat = {duration_text(MIN_FATIGUE_SPANS * fit.T_fat)}"
           if MIN_FATIGUE_SPANS * fit.T_fat >= MIN_CONTRACTION else duration_text(MIN_CONTRACTION))
    return [f"the contraction lasts {duration_text(duration)}, shorter than {why}: fit_min and "
            "T_fat are poorly identified (the fatigue has not levelled off); record a longer "
            "MVC"]


def merge_linear(fit_warnings, adequacy):
    """One warning about a linear decline: when the linearity test says so,
    the fit's "fit_min ended at its lower bound: ... declines almost
    linearly ..." keeps only its first part."""
    if not adequacy:
        return fit_warnings
    out = [w.split(":")[0] if w.startswith("fit_min ended at its lower bound") else w
           for w in fit_warnings]
    return out + adequacy


@dataclass(frozen=True)
class LinearityCheck:
    """Exponential (the fit) against a straight line over the fatigue phase.

    Attributes
    ----------
    start : float
        Start of the fatigue phase [s] since the onset (5 T_s, or the peak if later).
    rss_exponential, rss_line : float
        Residual sums of squares of the best exponential
        c + b exp(-t/tau) and of the best straight line over the phase
        [N.m^2]; the line is the exponential's limit tau -> inf, so
        rss_exponential <= rss_line.
    f_statistic : float
        (rss_line - rss_exponential) / 1 / (rss_exponential / (n - 3)),
        never negative.
    f_critical : float
        The F(1, n - 3) quantile at 1 - LINEARITY_LEVEL (0.99).
    linear : bool
        True when the exponential is not significantly better than the line.
    """

    start: float
    rss_exponential: float
    rss_line: float
    f_statistic: float
    f_critical: float
    linear: bool

    def as_dict(self):
        return {"fatigue_phase_start_s": self.start, "rss_exponential": self.rss_exponential,
                "rss_line": self.rss_line, "f_statistic": self.f_statistic,
                "f_critical": self.f_critical, "linear": self.linear}


def linearity_check(recording, fit):
    """Does the decline look linear rather than exponential?

    Over the fatigue phase (t >= max(5 T_s, time of the peak)) the best
    exponential c + b exp(-t/tau) (3 parameters, as the fatigue law has
    there: the end level, the span and T_fat; fitted to the phase, starting
    from the fit's T_fat) is compared with the best straight line (2
    parameters), which it contains as tau -> inf, by the F test of the
    nested models: F = (RSS_line - RSS_exp) / (3 - 2) / (RSS_exp / (n - 3)),
    >= 0. The decline looks linear when F is below the F(1, n - 3)
    quantile at 0.99: the curvature of the exponential is not significant.
    (Comparing the whole-recording fit's RSS over the phase instead could
    give F < 0, when that fit, pulled by the rise, misses the phase.)

    Parameters
    ----------
    recording : MvcRecording
        The contraction (time since the onset [s], moment [N.m]).
    fit : nrm.experiments.mvc.MvcFit

    Returns
    -------
    LinearityCheck
    """
    t, m = recording.time, recording.moment
    start = max(5 * fit.T_s, float(t[int(np.argmax(moving_median(m)))]))
    phase = t >= start
    n = int(np.count_nonzero(phase))
    if n < 6:
        return LinearityCheck(start, math.nan, math.nan, math.nan, math.nan, False)
    tp, mp = t[phase], m[phase]
    A = np.column_stack([np.ones(n), tp])
    coef, *_ = np.linalg.lstsq(A, mp, rcond=None)
    rss_line = float(np.sum((A @ coef - mp) ** 2))
    rss_exp = min(_exponential_rss(tp, mp, fit.T_fat), rss_line)
    scale = max(rss_exp / (n - 3), 1e-300)
    f = (rss_line - rss_exp) / 1.0 / scale
    crit = float(fdtri(1, n - 3, 1 - LINEARITY_LEVEL))
    return LinearityCheck(float(start), rss_exp, rss_line, float(f), crit, bool(f < crit))


def _line_in_exp_rss(s, yc, syy, log_taus):
    """RSS of the best line c + b x in x = exp(-s / tau) for each log tau
    (s [s] from the first sample, yc the centred moment [N.m], syy its sum
    of squares): syy - sxy^2 / sxx (centred sums), in closed form, for a
    few taus at a time; unclipped (may be slightly negative)."""
    out = []
    step = max(1, 4_000_000 // max(s.size, 1))
    for k in range(0, len(log_taus), step):
        x = -s[:, None] / np.exp(np.asarray(log_taus[k:k + step]))[None, :]
        np.exp(x, out=x)
        x -= x.mean(axis=0)
        sxx = np.einsum("ij,ij->j", x, x)
        sxy = yc @ x
        with np.errstate(divide="ignore", invalid="ignore"):
            out.append(np.where(sxx > 1e-300, syy - sxy * sxy / sxx, syy))
    return np.concatenate(out)


def _exponential_rss(t, y, tau0):
    """Least RSS of c + b exp(-(t - t[0])/tau) over tau [s] (c, b linear)."""
    from scipy.optimize import minimize_scalar
    s = t - t[0]
    span = max(float(s[-1]), 1e-9)

    yc = y - float(np.mean(y))
    syy = float(yc @ yc)

    def rss_many(log_taus):
        return np.maximum(_line_in_exp_rss(s, yc, syy, log_taus), 0.0)

    def rss(log_tau):
        return float(rss_many([log_tau])[0])
    lo, hi = math.log(1e-3 * span), math.log(1e3 * span)
    grid = np.linspace(lo, hi, 61)
    values = rss_many(grid)
    i = int(np.argmin(values))
    best = values[i]
    r = minimize_scalar(rss, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, 60)]),
                        method="bounded", options={"xatol": 1e-6})
    best = min(best, float(r.fun))
    if tau0 and math.isfinite(tau0) and tau0 > 0:
        best = min(best, rss(math.log(tau0)))
    return best


def adequacy_warnings(recording, fit):
    """Model-adequacy warnings (the decline looks linear); see :func:`linearity_check`."""
    check = linearity_check(recording, fit)
    if check.linear:
        return [f"the MVC decline looks linear rather than exponential (F = "
                f"{check.f_statistic:.3g} < {check.f_critical:.3g}: the fatigue law of eq. (13) "
                "describes it no better than a straight line): fit_min and T_fat, and N-RM "
                "predictions from them, are unreliable"], check
    return [], check

#: Residual-pattern test: blocks of the contraction, significance level,
#: and the smallest block mean [fraction of M_max] that matters.
PATTERN_BLOCKS = 10
PATTERN_LEVEL = 1e-3
PATTERN_FLOOR = 0.01


@dataclass(frozen=True)
class ResidualPattern:
    """The whitened residuals' block test (:func:`residual_pattern`).

    Attributes
    ----------
    chi2 : float
        Sum over :data:`PATTERN_BLOCKS` blocks of the squared standardised
        block sums of the whitened residuals [1].
    critical : float
        The chi-square quantile at 1 - :data:`PATTERN_LEVEL`.
    largest : float
        Largest |block mean| of the residuals themselves [N.m].
    systematic : bool
        chi2 > critical and largest > :data:`PATTERN_FLOOR` M_max.
    """

    chi2: float
    critical: float
    largest: float
    systematic: bool


def residual_pattern(resid, rho, m_max, blocks=PATTERN_BLOCKS):
    """A systematic residual pattern after whitening, or not.

    The residuals r [N.m] (one recording, in time order) are whitened with
    their lag-1 autocorrelation rho: e_i = r_i - rho r_(i-1), which is
    white noise when r is AR(1) noise (the model of the fit's covariance).
    Over ``blocks`` consecutive blocks of equal length the block sums of e,
    standardised by the SD of e times sqrt(block length), are N(0, 1)
    under that model; their squares sum to chi-square(``blocks``). A curve
    that does not fit (a drift, a clipped peak, a second contraction)
    leaves residual means that do not average out: the test is
    significant at :data:`PATTERN_LEVEL` and, to matter, some block's mean
    residual exceeds :data:`PATTERN_FLOOR` (1 %) of M_max [N.m]. A smooth
    device filter (a Butterworth's) only makes the test conservative: the
    differenced noise's block sums telescope.
    """
    r = np.asarray(resid, dtype=float)
    n = r.size
    crit = float(chdtri(blocks, PATTERN_LEVEL))
    if n < 4 * blocks:
        return ResidualPattern(0.0, crit, 0.0, False)
    e = r[1:] - rho * r[:-1]
    sd = float(np.std(e))
    edges = np.linspace(0, e.size, blocks + 1).astype(int)
    if sd <= 0:
        return ResidualPattern(0.0, crit, 0.0, False)
    z = np.array([float(np.sum(e[a:b])) / (sd * math.sqrt(b - a))
                  for a, b in zip(edges[:-1], edges[1:])])
    redges = np.linspace(0, n, blocks + 1).astype(int)
    largest = max(abs(float(np.mean(r[a:b]))) for a, b in zip(redges[:-1], redges[1:]))
    chi2 = float(z @ z)
    return ResidualPattern(chi2, crit, largest,
                           bool(chi2 > crit and largest > PATTERN_FLOOR * abs(m_max)))


def pattern_warnings(recording, fit):
    """The warning of :func:`residual_pattern` on a contraction and its fit."""
    from nrm.formulas.analytic import mvc_moment, mvc_moment_exact_lag
    curve = mvc_moment if fit.model == "eq13" else mvc_moment_exact_lag
    resid = curve(recording.time, *fit.theta) - recording.moment
    check = residual_pattern(resid, fit.residual_correlation, fit.M_max)
    if not check.systematic:
        return []
    return [f"the residuals show a systematic pattern (whitened block test chi2 = "
            f"{check.chi2:.3g} > {check.critical:.3g}; a block's mean residual "
            f"{check.largest:.3g} N.m, more than {100 * PATTERN_FLOOR:g} % of M_max): eq. (13) "
            "does not describe this curve (a drift, clipping, a second effort?); check the "
            "recording"]
