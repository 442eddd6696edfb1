"""Detection of the contraction in a raw MVC recording: onset, release, baseline.

:func:`detect_contraction` finds the contraction in a
:class:`~nrm.experiments.recording_files.RawRecording` (or any samples
with ``time`` [s] and ``moment`` [N.m]) and returns it as a
:class:`Contraction`: an :class:`~nrm.experiments.mvc.MvcRecording` with
its own time origin (t = 0 at the onset) and the baseline removed.
:func:`with_detection_uncertainty` adds the onset's and the baseline's
standard errors to a fit's covariance.

The rules:

* **Baseline and noise**: from the samples before the rise, iterated
  with the onset: a constant level (the mean) or, when its slope is
  significant (more than 3 standard errors), a straight line; the noise
  is the SD of the samples about it.
* **Onset**: the first sample of the final run of samples above
  baseline + ``k`` noise SDs (``k`` = 5) that leads up to half the peak;
  refined back to the true start by fitting a first-order rise
  A (1 - exp(-(t - t0)/tau)) to the samples from the last one at or
  below the baseline up to 63 % of the peak (t0 between the last
  baseline sample and the crossing). The contraction's clock starts at
  t0; it holds the samples after t0.
* **Release**: the start of the final drop: found as the steepest
  descent (5-sample moving median) after the last sample above half-way
  between the end level and the peak (an earlier dip that comes back is
  no release), then moved to the last sample still within max(3 SD,
  2 %) of the level over the 1.0-0.3 s before it (on, when the drop is
  sudden, as a dropout at the release; back, for a slow release). When
  that point lies in a slow relaxation's tail (the 0.5 s before it falls
  significantly and at least half as steeply as the 0.5 s after it), it
  is walked back to where the relaxation starts. None
  when the moment has not fallen below half that level by the end of
  the recording (it ends during the contraction).
* **Drift**: when the recording has a baseline after the release too
  (>= ``min_baseline`` samples from 0.25 s after the moment has settled
  within half a noise SD of its final level, and settled: no slope
  significantly different from the baseline's before the onset, else
  its start moves on, and a relaxation still falling at the end is no
  baseline, with a note), one straight line through both
  baselines is removed (a linear drift); with only the baseline before
  the onset, its level at the onset is removed as a constant and a
  warning says so if that baseline has a significant slope (a drift
  extrapolated over a whole contraction from a short baseline would
  add more error than it removes).
* **Sanity**: a median sample interval above 0.1 s or a contraction
  longer than 600 s (table entries ``recording_sample_interval``,
  ``recording_duration``) is an error asking whether the time column is
  in ms; more than one contraction (stretches above max(k SD, 5 % of
  the peak) that reach a quarter of it, apart by more than
  :data:`MIN_REST` = 1 s) is an error saying where they start.
* **No baseline** (fewer than ``min_baseline`` samples before the
  rise, or a "baseline" that changes by more than ``k`` SDs over its
  length, i.e. the rise itself, as in nrm's own emulated files, which
  start at t = 1/rate): the
  onset is the first sample's time minus one sample interval. The
  settled level after the release, when there is one, is removed as a
  constant baseline (with a note); without it nothing is removed and
  the noise is unknown (None): a warning when the moment after the
  release does not settle (a device offset could not be removed). When
  the recording holds only the contraction, the level its rise starts
  from (c of c + A (1 - exp(-(t - onset)/tau)) up to 63 % of the peak)
  must be about 0, since the sensor's lag starts from 0 at the onset:
  beyond max(``k`` noise SDs, :data:`START_FRACTION` of the peak) it is a
  device offset that cannot be removed, a warning; else a note (none for
  nrm's own baseline-free files, whose clock starts one sample after 0).

Units: time [s], moment [N.m].
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from nrm.experiments.adequacy import duration_text, moving_median
from nrm.experiments.mvc import MvcRecording
from nrm.limits import limit

#: Threshold of the onset and release over the baseline, in baseline noise SDs.
ONSET_K = 5.0
#: Fewest samples before the rise that count as a baseline.
MIN_BASELINE_SAMPLES = 10
#: Largest median sample interval [s] and longest contraction [s] (table
#: entries recording_sample_interval and recording_duration): beyond them
#: the time column is almost surely in ms under a header saying s.
MAX_SAMPLE_INTERVAL = limit("recording_sample_interval").hi
MAX_CONTRACTION = limit("recording_duration").hi
#: Shortest settled stretch after the release that is a baseline [s]: a
#: shorter one cannot show that a slow relaxation has ended.
MIN_POST_BASELINE = 0.5
#: A recording without rest before the onset or after the release must
#: start its rise from about 0 (the sensor's lag starts from 0 at the
#: onset): a start level beyond max(k noise SDs, this fraction of the
#: peak) is a device offset that cannot be removed (a warning).
START_FRACTION = 0.03
#: A return to the baseline longer than this [s] inside the detected window
#: separates two contractions.
MIN_REST = 1.0


# --- detection ----------------------------------------------------------------

@dataclass(frozen=True)
class Contraction:
    """The contraction found in a raw recording.

    Attributes
    ----------
    onset : float
        Start of the contraction [s], on the raw recording's clock.
    release : float or None
        Start of the final drop [s] (raw clock); None if the recording ends
        during the contraction.
    baseline : float
        Baseline offset at the onset [N.m] (removed); 0 without a baseline.
    noise : float or None
        Standard deviation of the baseline about its level or line [N.m];
        None without a baseline.
    drift : float
        Slope of the baseline that was removed [N.m/s] (0: a constant offset).
    recording : MvcRecording
        The contraction: time [s] since the onset (t = 0 at the onset, only
        samples after it) and moment [N.m] with the baseline removed, up to
        the release.
    has_baseline : bool
        False when the recording starts at the contraction (then the time
        origin is the first sample's time minus one sample interval).
    warnings : tuple of str
        Notes on the detection (e.g. a drift that could not be removed).
    onset_sd : float
        Standard error of the onset [s] (from the rise fit; 0 without a baseline).
    baseline_sd : float
        Standard error of the removed baseline at the onset [N.m] (0 without
        a baseline), widened by sqrt((1 + rho) / (1 - rho)) for the baseline
        noise's lag-1 autocorrelation rho (filtered signals).
    notes : tuple of str
        What the detection noted without making the fit unreliable (a
        relaxation still falling after the release, a baseline taken from
        after the release only).
    baseline_before : bool
        The removed baseline includes samples before the onset (False: from
        after the release only, or none).
    """

    onset: float
    release: float | None
    baseline: float
    noise: float | None
    drift: float
    recording: MvcRecording
    has_baseline: bool = True
    warnings: tuple = ()
    onset_sd: float = 0.0
    baseline_sd: float = 0.0
    notes: tuple = ()
    baseline_before: bool = True

    @property
    def duration(self):
        """Length of the contraction that was fitted [s] (onset to release or end)."""
        return float(self.recording.time[-1])

    def as_dict(self):
        return {"onset_s": self.onset, "release_s": self.release,
                "baseline_Nm": self.baseline, "noise_sd_Nm": self.noise,
                "drift_Nm_per_s": self.drift, "duration_s": self.duration,
                "onset_sd_s": self.onset_sd, "baseline_sd_Nm": self.baseline_sd,
                "samples": int(self.recording.time.size), "has_baseline": self.has_baseline,
                "baseline_before_onset": self.baseline_before,
                "warnings": list(self.warnings), "notes": list(self.notes)}


def _level(t, y):
    """Baseline model of a segment: (intercept at t=0, slope, residual SD).

    A straight line when its slope is significant (|slope| > 3 standard
    errors), else the mean.
    """
    n = y.size
    mean = float(np.mean(y))
    if n >= 4 and np.ptp(t) > 0:
        A = np.column_stack([np.ones(n), t - t.mean()])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = y - A @ coef
        s2 = float(r @ r) / (n - 2)
        se = math.sqrt(s2 / float(np.sum((t - t.mean()) ** 2)))
        # Filtered noise makes a spurious slope look significant: widen its
        # SE by the AR(1) factor of the residuals' lag-1 autocorrelation.
        from nrm.experiments.mvc import residual_autocorrelation
        rho = residual_autocorrelation(r, [0] + [int(i) + 1 for i in
                                                 np.nonzero(np.diff(t) > 5 * np.median(
                                                     np.diff(t)))[0]])
        se *= math.sqrt((1.0 + rho) / (1.0 - rho))
        if abs(coef[1]) > 3 * se:
            return float(coef[0] - coef[1] * t.mean()), float(coef[1]), math.sqrt(s2)
    return mean, 0.0, float(np.std(y, ddof=1)) if n > 1 else 0.0


def _rise_fit(t, y, i_lo, i_hi, t_lo, t_hi):
    """Onset t0 [s] of a first-order rise A (1 - exp(-(t - t0)/tau)) fitted
    to the baseline-free samples i_lo..i_hi, t0 within [t_lo, t_hi]."""
    tt, yy = t[i_lo:i_hi + 1], y[i_lo:i_hi + 1]
    if tt.size < 4:
        return None
    A0 = max(float(yy[-1]) / 0.63, 1e-9)
    tau0 = max(float(tt[-1] - t_hi), float(np.median(np.diff(tt))))

    def resid(x):
        t0, A, tau = x
        s = np.clip(tt - t0, 0.0, None)
        return A * -np.expm1(-s / tau) - yy
    try:
        lo = [t_lo, 0.0, 1e-4]
        hi = [t_hi, 10 * A0 + 1.0, 10.0]
        x0 = np.clip([0.5 * (t_lo + t_hi), A0, tau0], np.array(lo) + 1e-12, np.array(hi) - 1e-12)
        r = least_squares(resid, x0, bounds=(lo, hi), method="trf")
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not r.success:
        return None
    s2 = float(r.fun @ r.fun) / max(tt.size - 3, 1)
    try:
        se = math.sqrt(max(s2 * float(np.linalg.inv(r.jac.T @ r.jac)[0, 0]), 0.0))
    except np.linalg.LinAlgError:
        se = math.nan
    if not math.isfinite(se):
        se = float(np.median(np.diff(tt))) / 2
    return float(r.x[0]), se


def _level_se(t_used, t_at, slope, sd):
    """Standard error [N.m] at ``t_at`` of the baseline model fitted to ``t_used``."""
    n = t_used.size
    if slope == 0.0:
        return sd / math.sqrt(n)
    sxx = float(np.sum((t_used - t_used.mean()) ** 2))
    return sd * math.sqrt(1.0 / n + (t_at - t_used.mean()) ** 2 / sxx)


def detect_contraction(raw, k=ONSET_K, min_baseline=MIN_BASELINE_SAMPLES):
    """Find the contraction in a raw recording: onset, release, baseline.

    The rules (baseline and noise, onset, release, drift, sanity, no
    baseline) are in the module's description.

    Parameters
    ----------
    raw : RawRecording or MvcRecording
        Time [s] and moment [N.m].
    k : float
        Threshold over the baseline in noise SDs (default 5).
    min_baseline : int
        Fewest samples that make a baseline (default 10).

    Returns
    -------
    Contraction

    Raises
    ------
    NoContractionError
        A ValueError: no contraction can be found (the moment never rises
        clearly above the baseline or its noise) or too few samples remain
        for a fit; "is the moment's sign reversed?" only when it clearly falls.
    ValueError
        The sanity limits above, or several contractions.
    """
    if not (isinstance(k, (int, float)) and math.isfinite(k) and k > 0):
        raise ValueError(f"k = {k!r} is out of range; allowed: (0, inf) noise SDs")
    source = getattr(raw, "source", "<memory>")
    t = np.asarray(raw.time, dtype=float)
    m = np.asarray(raw.moment, dtype=float)
    n = t.size
    dt_med = float(np.median(np.diff(t)))
    if dt_med > MAX_SAMPLE_INTERVAL:
        raise ValueError(f"{source}: sample interval {duration_text(dt_med)}, recording "
                         f"{duration_text(float(t[-1] - t[0]))}: {_unit_hint(raw)}; allowed: a "
                         f"median sample interval of at most {MAX_SAMPLE_INTERVAL:g} s "
                         "(recording_sample_interval)")
    s = moving_median(m)
    ip = int(np.argmax(s))
    peak = float(s[ip])
    start = float(np.median(m[:min(5, n)]))
    no_contraction = (f"{source}: no contraction found: the moment never rises clearly above "
                      "its level at the start of the recording")
    # The sign hint only for a clear fall: far beyond the sample-to-sample
    # noise and more than twice any rise (not for a recording of noise).
    d_all = np.diff(m)
    sigma_all = 1.4826 * float(np.median(np.abs(d_all - np.median(d_all)))) / math.sqrt(2)
    fall = float(np.max(start - s))
    hint = (" (it falls instead: is the moment's sign reversed?)"
            if fall > 2.0 * max(peak - start, 0.0) and fall > SIGN_HINT_K * sigma_all
            and fall > 0 else "")
    no_contraction += hint
    if peak - start <= 0:
        raise NoContractionError(no_contraction)
    # Half-rise point: first sample of the smoothed curve above half-way.
    i_half = int(np.argmax(s >= start + 0.5 * (peak - start)))
    warnings = []

    base, end = _pre_baseline(t, m, i_half, peak, k, min_baseline)
    if base is not None and (peak - (base[0] + base[1] * t[base[4]])) <= k * base[2]:
        raise NoContractionError(f"{source}: no contraction found: the peak {peak:.3g} N.m is within "
                         f"{k:g} noise SDs ({base[2]:.3g} N.m) of the baseline{hint}")
    (onset, onset_sd, b_level, b_slope, noise, i_first, used, sigma,
     has_baseline) = _onset(source, t, m, base, end, ip, peak, start, k, hint, no_contraction)

    _check_single_contraction(source, t, m - (b_level + b_slope * t), onset, sigma, k)

    # Release: the final drop.
    y = m - (b_level + b_slope * t)
    release, i_rel, i_post = _release(t, y, ip, onset, sigma)
    b_level, b_slope, noise, used, has_baseline, warnings, notes = _removed_baseline(
        t, m, onset, release, i_post, end, min_baseline, b_level, b_slope, noise, used,
        has_baseline, warnings)
    if not has_baseline and release is None:
        # Neither rest before the onset nor a settled rest after the release:
        # the level the rise starts from is the only trace of an offset.
        start_level = _start_level(t, m, peak)
        if abs(start_level) > max(k * sigma, START_FRACTION * abs(peak)):
            warnings.append(_start_offset_warning(float(np.median(m[:min(5, n)])),
                                                  start_level))
            notes = [x for x in notes if x != _NO_BASELINE_NOTE]
    baseline_at_onset = b_level + b_slope * onset
    baseline_sd = _baseline_sd(t, m, used, onset)
    i_stop = i_rel + 1 if release is not None else n
    tt = t[i_first:i_stop] - onset
    mm = m[i_first:i_stop] - (b_level + b_slope * t[i_first:i_stop])
    keep = tt > 0
    tt, mm = tt[keep], mm[keep]
    if tt.size < 8:
        raise NoContractionError(f"{source}: no contraction found: only {tt.size} samples "
                                 "between the onset and the release (at least 8 needed)")
    if tt[-1] > MAX_CONTRACTION:
        raise ValueError(f"{source}: contraction {duration_text(float(tt[-1]))} long: "
                         f"{_unit_hint(raw)}; allowed: at most {MAX_CONTRACTION:g} s "
                         "(recording_duration)")
    return Contraction(onset=float(onset), release=release, baseline=float(baseline_at_onset),
                       noise=None if noise is None else float(noise), drift=float(b_slope),
                       recording=MvcRecording(tt, mm), has_baseline=has_baseline,
                       warnings=tuple(warnings), onset_sd=float(onset_sd),
                       baseline_sd=float(baseline_sd), notes=tuple(notes),
                       baseline_before=bool(used is not None and used.size and used[0] < i_first))


def _onset(source, t, m, base, end, ip, peak, start, k, hint, no_contraction):
    """(onset [s], its SE [s], baseline level [N.m] and slope [N.m/s], noise
    SD, first contraction index, baseline samples, threshold noise SD,
    has_baseline) from the baseline before the rise (``base``, None: the
    recording starts at the contraction)."""
    if base is None:
        # No baseline: the recording starts at the contraction.
        dt = float(t[1] - t[0])
        onset = float(t[0] - dt)
        b_level, b_slope, noise, i_first = 0.0, 0.0, None, 0
        onset_sd, used = 0.0, None
        d = np.diff(m)
        sigma = max(1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2),
                    1e-9 * max(abs(peak), 1.0))
        has_baseline = False
        if peak <= 0:
            raise NoContractionError(no_contraction)
        if peak - start <= 2 * k * sigma:
            # Without a baseline the rise must still stand out of the noise:
            # a recording of noise alone has its "half-rise" anywhere.
            raise NoContractionError(
                f"{source}: no contraction found: the moment rises by only "
                f"{peak - start:.3g} N.m from its start, within {2 * k:g} noise SDs "
                f"({sigma:.3g} N.m){hint}")
    else:
        b0, slope, sigma, sd, i_cross, j = base
        has_baseline = True
        y = m - (b0 + slope * t)
        # Rise fit from the last baseline sample up to 63 % of the peak.
        top = y[ip]
        i63 = i_cross + int(np.argmax(y[i_cross:ip + 1] >= 0.63 * top)) if ip > i_cross else ip
        i_lo = max(0, min(j, i_cross - 10))
        t0 = _rise_fit(t, y, i_lo, max(i63, i_cross + 2), float(t[i_lo]), float(t[i_cross]))
        onset, onset_sd = t0 if t0 is not None else (float(t[j]), float(t[i_cross] - t[j]) / 2)
        noise = sd
        used = np.arange(0, end)
        b_level, b_slope = b0, slope
        i_first = int(np.searchsorted(t, onset, side="right"))
    return (onset, onset_sd, b_level, b_slope, noise, i_first, used, sigma,
            has_baseline)


def _pre_baseline(t, m, i_half, peak, k, min_baseline):
    """The baseline before the rise, iterated with the onset: ((level at
    t = 0 [N.m], slope [N.m/s], noise SD for the threshold, SD about the
    level, first index of the final run above it, last index at or below
    it), the samples used) or (None, ...) when there is none."""
    end = i_half
    base = None
    for _ in range(60):
        if end < min_baseline:
            base = None
            break
        b0, slope, sd = _level(t[:end], m[:end])
        d = np.diff(m[:end])
        sd_diff = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2)
        sigma = max(sd, sd_diff, 1e-9 * max(abs(peak), 1.0))
        thr = b0 + slope * t + k * sigma
        i = i_half
        while i > 0 and m[i - 1] > thr[i - 1]:
            i -= 1
        i_cross = i
        # The last sample at or below the baseline before the crossing.
        j = i_cross - 1
        while j > 0 and m[j] > b0 + slope * t[j]:
            j -= 1
        new_end = max(j, 0)
        if abs(slope) * float(t[end - 1] - t[0]) > k * sigma:
            # Not a baseline but the start of the rise: the recording starts at the contraction.
            base = None
            break
        base = (b0, slope, sigma, sd, i_cross, j)
        if new_end >= end:
            break
        end = new_end
    return base, end


#: An excursion of the moment shorter than this [s] is an artefact (a spike,
#: a dropout), not a contraction or a release: :func:`_without_brief_excursions`.
MAX_ARTEFACT = 0.1
#: An active stretch shorter than this [s] is not a contraction.
MIN_ACTIVE = 0.2


def _without_brief_excursions(t, y, sigma):
    """``y`` with its brief excursions (runs of samples more than 5 ``sigma``
    from the running median over 2 :data:`MAX_ARTEFACT`, lasting less than
    :data:`MAX_ARTEFACT`) replaced by that median: a 3-sample spike in the
    rest after the release moves neither the release nor makes a contraction.
    A median keeps the steps of a release and a rise where they are."""
    if t.size < 3:
        return y
    dt_med = float(np.median(np.diff(t)))
    w = 2 * max(2, int(round(MAX_ARTEFACT / dt_med))) + 1
    wide = moving_median(y, w)
    off = np.abs(y - wide) > 5.0 * max(sigma, 1e-12)
    if not off.any():
        return y
    out = y.copy()
    edges = np.flatnonzero(np.diff(np.r_[0, off.astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2]):          # runs [a, b)
        if t[b - 1] - t[a] < MAX_ARTEFACT:
            out[a:b] = wide[a:b]
    return out


def _release(t, y, ip, onset, sigma):
    """(release [s] or None, its index, the first index after the drop) of
    the baseline-free moment ``y``; ``ip``: the peak's index. Brief
    artefacts are left out first (:func:`_without_brief_excursions`)."""
    n = t.size
    clean = _without_brief_excursions(t, y, sigma)
    sy = moving_median(clean)
    if clean is not y:              # the peak may have been a spike
        ip = int(np.argmax(sy))
    y = clean
    release, i_rel, i_post = None, n - 1, n
    dt_med = float(np.median(np.diff(t)))
    h = max(1, int(round(0.05 / dt_med)))
    # The final drop: after the last sample above half-way from the end level to the peak.
    above = np.nonzero(sy[ip:] > 0.5 * (sy[ip] + np.median(sy[-max(3, h):])))[0]
    seg = np.arange(max(ip, ip + int(above[-1]) - h if above.size else ip), n - h)
    if seg.size > 2 * h:
        i_steep = int(seg[np.argmin(sy[seg + h] - sy[seg])])
        win = (t >= t[i_steep] - 1.0) & (t <= t[i_steep] - 0.3) & (t > onset)
        if np.count_nonzero(win) < 3:
            win = (t >= t[ip]) & (t <= t[i_steep]) & (t > onset)
        level = float(np.median(y[win])) if np.any(win) else float(sy[ip])
        tail = float(np.median(y[-min(max(3, int(round(0.2 / dt_med))), n - i_steep):]))
        if tail < 0.5 * level:
            tol = max(3 * sigma, 0.02 * abs(level))
            i = i_steep
            # The steepest window may start before a sudden drop (a
            # dropout at the release): on to the last sample still at the level.
            while i < i_steep + h and i + 1 < n and sy[i + 1] >= level - tol:
                i += 1
            while i > ip and sy[i] < level - tol:
                i -= 1
            i_rel = _slow_release_start(t, y, sy, i, ip, dt_med, tol)
            release = float(t[i_rel])
            # End of the drop: settled within half a noise SD of the final level.
            settled = np.nonzero(sy[i_steep:] <= tail + 0.5 * sigma)[0]
            guard = max(2 * h, int(round(0.25 / dt_med)))
            i_post = i_steep + int(settled[0]) + guard if settled.size else n
            i_post = max(i_post, _relaxed(t, y, i_steep, sigma))
    return release, i_rel, i_post


def _line_slope(t, y):
    """(slope [N.m/s], its standard error) of a straight line through the samples."""
    tc = t - t.mean()
    sxx = float(tc @ tc)
    b = float(tc @ (y - y.mean())) / sxx
    r = y - y.mean() - b * tc
    return b, math.sqrt(float(r @ r) / max(y.size - 2, 1) / sxx)


def _slow_release_start(t, y, sy, i, ip, dt_med, tol):
    """The start of a slow relaxation, when the release index ``i`` lies in
    its tail: walked back (10 ms steps, not before the peak ``ip``) while
    the 0.5 s before it falls significantly (3 SEs) and at least half as
    steeply as the 0.5 s after it (a decaying relaxation falls faster the
    earlier; a contraction before its release falls far more slowly), then
    back to the last sample within ``tol`` [N.m] of the level 0.5-0.2 s
    before that point. ``i`` itself when it is not in such a tail."""
    w = max(5, int(round(0.5 / dt_med)))
    step = max(1, int(round(0.01 / dt_med)))
    j = i
    while j - w - step > ip and j + w <= t.size:
        before, se = _line_slope(t[j - w:j], y[j - w:j])
        after, _ = _line_slope(t[j:j + w], y[j:j + w])
        if not (before < -3 * se and before < 0.5 * after):
            break
        j -= step
    if j == i:
        return i
    win = (t >= t[j] - 0.5) & (t <= t[j] - 0.2)
    level = float(np.median(y[win])) if np.count_nonzero(win) >= 3 else float(sy[j])
    while j > ip and sy[j] < level - tol:
        j -= 1
    return j


def _removed_baseline(t, m, onset, release, i_post, end, min_baseline, b_level, b_slope,
                      noise, used, has_baseline, warnings):
    """The baseline to remove, with the settled moment after the release:
    (level [N.m], slope [N.m/s], noise SD, samples used, has_baseline,
    warnings, notes)."""
    n = t.size
    warnings = list(warnings)
    notes = []
    if release is not None:
        # The moment after the release is a baseline only once it has settled.
        i_settled = (_settled_start(t, m, i_post, b_slope, min_baseline)
                     if n - i_post >= min_baseline else None)
        if i_settled is None and t[-1] - release > 2 * MIN_POST_BASELINE:
            notes.append(_tail_note(release, float(t[-1])))
        i_post = n if i_settled is None else i_settled
    if has_baseline:
        if release is not None and n - i_post >= min_baseline:
            # A baseline after the release too: one line through both (linear drift).
            used = np.r_[np.arange(0, end), np.arange(i_post, n)]
            b_level, b_slope, noise = _level(t[used], m[used])
        elif b_slope != 0.0:
            # Only the baseline before the onset: its level at the onset, as a constant.
            warnings.append(_drift_warning(b_slope))
            b_level, b_slope = b_level + b_slope * onset, 0.0
    elif release is not None and n - i_post >= min_baseline:
        # No baseline before the onset (a triggered recording): the level
        # after the release, as a constant (a drift needs both baselines).
        used = np.arange(i_post, n)
        b_level, b_slope, has_baseline = float(np.mean(m[used])), 0.0, True
        noise = float(np.std(m[used], ddof=1))
        notes.append(f"no baseline before the onset (the recording starts in the "
                     f"contraction): the level after the release, {b_level:.3g} N.m, was "
                     "removed as the baseline")
    elif release is not None:
        # The recording goes on after the contraction but never settles.
        warnings.append(_no_baseline_warning())
    elif abs(float(t[0]) - float(t[1] - t[0])) > 1e-6 * float(t[1] - t[0]):
        # Only the contraction: noted, unless the clock starts one sample
        # after 0 at the onset (nrm's own files, written baseline-free).
        notes.append(_NO_BASELINE_NOTE)
    return b_level, b_slope, noise, used, has_baseline, warnings, notes


def _baseline_sd(t, m, used, onset):
    """Standard error [N.m] of the removed baseline at the onset (0 without one)."""
    if used is None:
        return 0.0
    b0_used, slope_used, sd_used = _level(t[used], m[used])
    baseline_sd = _level_se(t[used], onset, slope_used, sd_used)
    # Filtered (serially correlated) noise: the level is known to fewer
    # independent samples; the AR(1) factor sqrt((1 + rho) / (1 - rho)),
    # rho the lag-1 autocorrelation within each baseline segment.
    from nrm.experiments.mvc import residual_autocorrelation
    r = m[used] - (b0_used + slope_used * t[used])
    gaps = [0] + [int(i) + 1 for i in np.nonzero(np.diff(used) > 1)[0]]
    rho = residual_autocorrelation(r, gaps)
    if rho > 0:
        # Kendall's small-sample bias of rho, (1 + 3 rho) / n, and the
        # residual variance's, which misses the share f / n of it
        # (f = (1 + rho) / (1 - rho), the variance factor of a mean).
        rho = min(rho + (1.0 + 3.0 * rho) / r.size, 0.999)
        f = (1.0 + rho) / (1.0 - rho)
        baseline_sd *= math.sqrt(f * r.size / max(r.size - f, 1.0))
    return baseline_sd


class NoContractionError(ValueError):
    """A recording in which no contraction can be found (a failed trial)."""


#: The "sign reversed?" hint needs a fall of more than this many
#: sample-to-sample noise SDs.
SIGN_HINT_K = 20.0


def _unit_hint(raw):
    if getattr(raw, "time_unit", "s") == "ms":
        return "the recording is sampled too coarsely or its time column is not in ms"
    return "is the time column in ms? give --time-unit ms (time_unit='ms')"


def _check_single_contraction(source, t, y, onset, sigma, k):
    """ValueError when the baseline-free moment ``y`` holds several
    contractions after ``onset``: stretches above max(k sigma, 5 % of the
    peak) reaching a quarter of the peak, separated by returns below it
    longer than MIN_REST s. Brief artefacts are left out first
    (:func:`_without_brief_excursions`) and a stretch shorter than
    :data:`MIN_ACTIVE` is not a contraction."""
    after = t >= onset
    tt = t[after]
    yy = moving_median(_without_brief_excursions(tt, y[after], sigma))
    if tt.size < 3:
        return
    top = float(np.max(yy))
    active = yy > max(k * sigma, 0.05 * top)
    idx = np.nonzero(active)[0]
    if idx.size == 0:
        return
    spans = [(float(tt[a]), float(tt[b])) for a, b in _stretches(tt, idx)
             if np.max(yy[a:b + 1]) >= 0.25 * top and tt[b] - tt[a] >= MIN_ACTIVE]
    if len(spans) > 1:
        raise SeveralContractionsError(
            f"{source}: {len(spans)} contractions found, at "
            f"{', '.join(f'{x:.1f}' for x, _ in spans)} s (returns to the baseline for more "
            f"than {MIN_REST:g} s between them): pick one with contraction=K (--contraction K, "
            f"1-{len(spans)}), split the file or give them as separate trials", spans)


def _stretches(tt, idx):
    """(first, last) of each stretch of the active samples ``idx`` (indices
    into the times ``tt`` [s], ascending, at least one): a new stretch
    starts where the gap to the previous active sample is longer than
    :data:`MIN_REST`."""
    split = np.nonzero(np.diff(tt[idx]) > MIN_REST)[0]
    return zip(idx[np.r_[0, split + 1]], idx[np.r_[split, idx.size - 1]])


class SeveralContractionsError(ValueError):
    """Several contractions in one recording; ``spans``: (start, end) of each [s]."""

    def __init__(self, message, spans):
        super().__init__(message)
        self.spans = spans


def _settled_start(t, m, i, slope, min_baseline):
    """The first index from ``i`` on after which the moment is settled: a
    straight line through the rest, and one through its first half (where
    a decaying tail falls most), has no slope significantly different
    from ``slope`` [N.m/s] (the baseline's drift before the onset, 0 without
    it; :func:`_level`'s test, AR(1)-widened); tried from ``i`` on, each
    step a fifth of what remains later. None when fewer than
    ``min_baseline`` samples or :data:`MIN_POST_BASELINE` s remain settled (a relaxation still falling at
    the end of the recording)."""
    n = t.size
    while n - i >= min_baseline and t[-1] - t[i] >= MIN_POST_BASELINE:
        tt, y = t[i:], m[i:] - slope * t[i:]
        half = (n - i) // 2
        if _level(tt, y)[1] == 0.0 and _level(tt[:half], y[:half])[1] == 0.0:
            return i
        i += max(1, (n - i) // 5)
    return None


def _relaxed(t, y, i, sigma):
    """The first index where the relaxation after the release has decayed
    to a tenth of the noise SD ``sigma`` [N.m]: c + A exp(-(t - t_i)/tau)
    fitted to the samples from ``i`` (the steepest drop) to the end; the
    end of the recording (``t.size``) when it has not decayed by then, ``i``
    when the fit fails."""
    tt, yy = t[i:] - t[i], y[i:]
    if tt.size < 8:
        return i

    def resid(x):
        c, a, tau = x
        return c + a * np.exp(-tt / tau) - yy
    a0 = max(float(yy[0] - yy[-1]), 1e-9)
    try:
        r = least_squares(resid, [float(yy[-1]), a0, min(0.1, 0.5 * float(tt[-1]))],
                          bounds=([-np.inf, 0.0, 1e-4], [np.inf, np.inf, 10.0]))
    except (ValueError, np.linalg.LinAlgError):
        return i
    if not r.success:
        return i
    _, a, tau = r.x
    if a <= 0.1 * sigma:
        return i
    return i + int(np.searchsorted(tt, tau * math.log(a / (0.1 * sigma))))


def _start_level(t, m, peak):
    """The level [N.m] a recording without a baseline starts its rise from:
    c of c + A (1 - exp(-(t - t0)/tau)) fitted to the samples up to 63 %
    of the way from the first sample to ``peak`` [N.m], with t0 the first
    sample's time minus one sample interval (the onset such a recording is
    given). The sensor's lag starts from 0 at the onset, so without a
    device offset c is about 0 whatever the sampling rate; the first
    sample's moment when fewer than 4 samples precede the 63 % point."""
    dt = float(t[1] - t[0])
    t0 = float(t[0]) - dt
    sm = moving_median(m)
    first = float(m[0])
    i63 = int(np.argmax(sm >= first + 0.63 * (peak - first)))
    tt, yy = t[:i63 + 1] - t0, m[:i63 + 1]
    if tt.size < 4:
        return first
    span = max(abs(peak), abs(first), 1e-9)

    def resid(x):
        c, a, tau = x
        return c + a * -np.expm1(-tt / tau) - yy
    tau0 = min(max(float(tt[-1]), dt), 10.0 - 1e-9)
    try:
        r = least_squares(resid, [first, max(peak - first, 1e-9), tau0],
                          bounds=([-2 * span, 0.0, 1e-4], [2 * span, 10 * span, 10.0]))
    except (ValueError, np.linalg.LinAlgError):
        return first
    return float(r.x[0]) if r.success else first


def _start_offset_warning(first, level):
    return (f"the recording starts at {first:.3g} N.m (its rise starts from {level:.3g} N.m, "
            "not from about 0) with no rest before or after: a device "
            "offset cannot be removed (it biases M_max and fit_min); record 1-2 s at rest "
            "before or after the contraction")


def _tail_note(start, end):
    return (f"the moment after the release ({start:.2f}-{end:.2f} s) does not settle (a slow "
            "relaxation, still falling at the end): not used as a baseline")


def _no_baseline_warning():
    return ("no baseline: the recording starts in the contraction and the moment after the "
            "release does not settle, so a device offset cannot be removed (it biases M_max "
            "and fit_min); record 1-2 s at rest before the contraction or after the release")


_NO_BASELINE_NOTE = ("no baseline: the recording holds only the contraction, so its moment "
                     "is taken as free of any device offset (as in nrm's own files); record "
                     "1-2 s at rest before or after the contraction to have one removed")


def _drift_warning(slope):
    return (f"the baseline before the onset drifts by {slope:.3g} N.m/s and the recording has "
            "no baseline after the release: only its level at the onset was removed")


# --- uncertainty of the detection -----------------------------------------------

def with_detection_uncertainty(fit, parts):
    """The fit with the detection's uncertainty added to its covariance.

    The fit takes the onset and the baseline as known; their errors move
    the estimates linearly: a baseline error e shifts every sample by -e,
    so theta by -(J'J)^-1 J' 1 e; an onset error d shifts the clock, the
    samples by about M'(t) d, so theta by (J'J)^-1 J' M' d (J: the model's
    Jacobian at the estimate, M' its time derivative). Both are added to
    the covariance, and the standard errors and 95 % intervals follow.

    Parameters
    ----------
    fit : nrm.experiments.mvc.MvcFit
    parts : list of (t, baseline_sd, onset_sd)
        Per recording fitted (several for a joint fit, in the order their
        samples were stacked): its contraction's times [s], the standard
        errors of its baseline [N.m] and onset [s].

    Returns
    -------
    nrm.experiments.mvc.MvcFit
    """
    from dataclasses import replace

    from scipy.special import stdtrit

    from nrm.experiments.mvc import PARAMETERS
    from nrm.formulas.analytic import (
        mvc_moment, mvc_moment_exact_lag, mvc_moment_exact_lag_jacobian, mvc_moment_jacobian,
    )
    if not any(b or o for _, b, o in parts):
        return fit
    cov = np.array(fit.covariance, dtype=float)
    if cov.shape != (4, 4) or not np.all(np.isfinite(cov)):
        return fit
    theta = np.array(fit.theta)
    curve = mvc_moment if fit.model == "eq13" else mvc_moment_exact_lag
    t_all = np.concatenate([np.asarray(t, dtype=float) for t, _, _ in parts])
    J = (mvc_moment_jacobian if fit.model == "eq13" else mvc_moment_exact_lag_jacobian)(
        t_all, *theta)
    try:
        A = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return fit
    extra = np.zeros((4, 4))
    start = 0
    for t, b_sd, o_sd in parts:
        t = np.asarray(t, dtype=float)
        Ji = J[start:start + t.size]
        start += t.size
        if b_sd:
            g = A @ Ji.sum(axis=0)
            extra += b_sd ** 2 * np.outer(g, g)
        if o_sd:
            dt = 1e-6
            slope = (curve(t + dt, *theta) - curve(np.maximum(t - dt, 0.0), *theta)) / (
                t + dt - np.maximum(t - dt, 0.0))
            h = A @ (Ji.T @ slope)
            extra += o_sd ** 2 * np.outer(h, h)
    cov = cov + extra
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    from nrm.experiments.mvc import effective_dof
    q = float(stdtrit(effective_dof(fit.n_samples, fit.residual_correlation), 0.975))
    return replace(fit, stderr={k: float(v) for k, v in zip(PARAMETERS, se)},
                   ci95={k: (float(v - q * e), float(v + q * e))
                         for k, v, e in zip(PARAMETERS, theta, se)},
                   covariance=tuple(tuple(float(c) for c in row) for row in cov))
