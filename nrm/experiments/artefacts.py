"""Artefacts and saturation in MVC recordings: spikes, dropouts, clipping.

A clinic's export holds samples that are not the patient's moment:

* **spikes and dropouts**: a few samples far above or below their
  neighbours (an electrical artefact, a lost sample read as 0). They are
  found against a robust local noise level: the moving median over
  :data:`ARTEFACT_RUN` + 1 samples (or 20 ms) on each side (a median
  follows monotone rises and drops, the onset and the release, exactly),
  and the noise SD from the median absolute second difference in windows
  of about :data:`NOISE_WINDOW` s (:func:`local_noise`). A sample is an
  outlier when it departs from the median by more than :data:`ARTEFACT_K`
  local noise SDs and by more than :data:`ARTEFACT_FLOOR` of the
  recording's range (that of the moving median); a run of at most
  :data:`ARTEFACT_RUN` samples (or 20 ms) of outliers is an artefact.
  Longer runs are the signal (or clipping), never an artefact.
* **clipping**: runs of at least :data:`CLIP_RUN` consecutive samples at
  the recording's maximum (or minimum), a saturated sensor or amplifier,
  when more samples sit at that level than just inside it (so a smooth
  peak rounded by a coarse resolution is none).

:func:`find_artefacts` returns both as an :class:`Artefacts`; its
:meth:`Artefacts.repaired` is the moment with the artefacts replaced by a
straight line between their neighbours, which the detection of the onset
and the release works on (so a spike never moves them and never splits a
contraction); the fit leaves the artefacts out, and the clipped samples
where the rest of the curve identifies theta (:func:`fit_mask`).

Units: time [s], moment [N.m].
"""

import math
from dataclasses import dataclass

import numpy as np

#: An outlier departs from the local median by more than this many local noise SDs.
ARTEFACT_K = 8.0
#: ... and by more than this fraction of the recording's range (that of
#: the moving median, which a short artefact does not reach), so that a
#: noise-free or coarsely quantised recording has no "outliers".
ARTEFACT_FLOOR = 0.03
#: Longest run of outliers that is an artefact [samples] (at least 20 ms).
ARTEFACT_RUN = 5
ARTEFACT_SECONDS = 0.02
#: Window of the local noise level [s] (at least 20 samples).
NOISE_WINDOW = 0.5
#: Shortest run at the recording's maximum or minimum that is clipping [samples].
CLIP_RUN = 3
#: ... and at least this long [s]: a smooth filtered peak written with few
#: decimals holds a few equal samples at a high sampling rate.
CLIP_SECONDS = 0.02
#: Shortest flat plateau near the maximum or minimum that is clipping [s]
#: (at least 10 samples): its spread at most 1.5 resolution steps plus
#: CLIP_QUIET_SPREAD of the range, where the resolution is at most
#: CLIP_QUIET_QUANTUM of the range (a coarse device's equal samples are judged by :func:`_held`).
CLIP_QUIET_SECONDS = 0.1
CLIP_QUIET_SPREAD = 1e-4
CLIP_QUIET_QUANTUM = 2e-3
#: Longest run of samples of the short-artefact rule (bounds the running median's window).
ARTEFACT_MAX_RUN = 50
#: Longest excursion away from the moment's level and back that is a gap
#: (a dropout or a spike) [s]: the shortest rest between two contractions
#: (detection.MIN_REST).
GAP_SECONDS = 1.0
#: An outlier with more than this share of the samples around it (half a
#: noise window each side) beyond half the threshold is the signal (a tremor).
ARTEFACT_DENSITY = 0.03


@dataclass(frozen=True)
class Artefacts:
    """What :func:`find_artefacts` found in a recording.

    Attributes
    ----------
    spikes : tuple of (int, int)
        First and last index of each artefact run (spikes and dropouts).
    clipped_high, clipped_low : tuple of (int, int)
        First and last index of each run at the recording's maximum, minimum.
    high, low : float
        The recording's maximum and minimum [N.m].
    """

    spikes: tuple = ()
    clipped_high: tuple = ()
    clipped_low: tuple = ()
    high: float = math.nan
    low: float = math.nan

    def mask(self, n, runs):
        out = np.zeros(n, dtype=bool)
        for a, b in runs:
            out[a:b + 1] = True
        return out

    def spike_mask(self, n):
        """True at each artefact sample of a recording of ``n`` samples."""
        return self.mask(n, self.spikes)

    def clip_mask(self, n):
        """True at each clipped sample (high or low)."""
        return self.mask(n, self.clipped_high + self.clipped_low)

    def repaired(self, t, m):
        """The moment [N.m] with each artefact run replaced by the straight
        line between its neighbours (the first or last good sample at an end)."""
        m = np.array(m, dtype=float)
        bad = self.spike_mask(m.size)
        if not bad.any():
            return m
        good = np.nonzero(~bad)[0]
        m[bad] = np.interp(np.asarray(t, dtype=float)[bad], np.asarray(t)[good], m[good])
        return m


def _moving_median(y, half):
    """Running median over 2 ``half`` + 1 samples (the ends padded with the
    nearest sample); O(n) memory."""
    from scipy.ndimage import median_filter
    w = 2 * half + 1
    if y.size < w:
        return np.full(y.size, float(np.median(y)))
    return median_filter(y, size=w, mode="nearest")


def _runs(mask):
    """(first, last) index of each run of True in ``mask``."""
    if not mask.any():
        return []
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist()))


def local_noise(m, resid, dt):
    """Robust noise SD [N.m] at each sample, over consecutive windows of
    :data:`NOISE_WINDOW` s (at least 20 samples): the larger of 1.4826
    median |r| of the residual r from the moving median (a tremor or a slow
    fluctuation the median does not follow counts as noise, never as an
    outlier) and 1.4826 median |d| / sqrt(6) of the second differences d_i =
    m_(i+1) - 2 m_i + m_(i-1) (the median follows a steep rise exactly,
    leaving no residual, but a rise cancels in d; for white noise of SD s
    their SD is sqrt(6) s), both over the samples not held at a
    neighbour's value (a clipped plateau; a window held throughout takes
    the nearest other window's level); each window the largest of itself and the
    smaller of its neighbours (so an artefact's or edge's own window is
    judged with the noise around it)."""
    n = resid.size
    r = np.abs(resid)
    d = np.abs(np.r_[0.0, m[2:] - 2 * m[1:-1] + m[:-2], 0.0]) / math.sqrt(6.0)
    w = max(20, int(round(NOISE_WINDOW / dt)))
    blocks = max(1, n // w)
    edges = np.linspace(0, n, blocks + 1).astype(int)
    # Samples held at their neighbour's value (a clipped plateau) carry no
    # noise: a window judged by them would call the noise on the rise to
    # the plateau or just off it outliers.
    held = np.r_[False, m[1:] == m[:-1]] | np.r_[m[:-1] == m[1:], False]
    level = np.full(blocks, np.nan)
    sizes = np.diff(edges)
    partly_held = np.add.reduceat(held.astype(np.intp), edges[:-1]) > 0
    # Windows with no held sample, those of one length at a time: the same
    # medians as one window at a time.
    for size in np.unique(sizes[~partly_held]):
        which = ~partly_held & (sizes == size)
        rows = edges[:-1][which][:, None] + np.arange(size)
        level[which] = 1.4826 * np.maximum(np.median(r[rows], axis=1),
                                           np.median(d[rows], axis=1))
    for k in np.nonzero(partly_held)[0]:
        lo, hi = edges[k], edges[k + 1]
        live = ~held[lo:hi]
        if np.count_nonzero(live) >= 10:
            level[k] = 1.4826 * max(float(np.median(r[lo:hi][live])),
                                    float(np.median(d[lo:hi][live])))
    return noise_per_sample(level, r, d, edges)


def noise_per_sample(level, r, d, edges):
    """:func:`local_noise` from each window's level (NaN: the window is held
    throughout): every window held, the levels of all samples; one held,
    the nearest other window's; then each window the largest of itself and
    the smaller of its neighbours, repeated over its samples. ``r`` and
    ``d``: the moving-median residual and the scaled second differences,
    ``edges``: the windows' bounds (indices)."""
    blocks = level.size
    if np.isnan(level).all():
        level = np.array([1.4826 * max(float(np.median(r[lo:hi])), float(np.median(d[lo:hi])))
                          for lo, hi in zip(edges[:-1], edges[1:])])
    elif np.isnan(level).any():
        # A window held throughout: the noise of the nearest window that is not.
        good = np.nonzero(~np.isnan(level))[0]
        nearest = good[np.abs(np.arange(blocks)[:, None] - good[None, :]).argmin(axis=1)]
        level = level[nearest]
    if blocks > 2:
        level = np.maximum(level, np.minimum(np.r_[level[1:], level[-1]],
                                             np.r_[level[0], level[:-1]]))
    return np.repeat(level, np.diff(edges))


def _gaps(t, m, threshold, longest):
    """Excursions that jump away from the moment's level and come back to
    it within ``longest`` [s] (:data:`GAP_SECONDS`): a dropout or a spike of
    any length up to that, never the onset (the moment stays up) or the
    release (it stays down). A jump is a step between neighbours beyond
    ``threshold`` [N.m] (per sample); the excursion ends at the first jump
    back after which the level is within half the jump of the level before
    it, every sample in between beyond half the jump on its side."""
    d = np.diff(m)
    jumps = np.nonzero(np.abs(d) > threshold[1:])[0]
    out, skip_to = [], -1
    look = 5
    for k, i in enumerate(jumps):
        if i <= skip_to or i + 1 >= m.size:
            continue
        s = math.copysign(1.0, d[i])
        before = float(np.median(m[max(0, i - look + 1):i + 1]))
        for j in jumps[k + 1:k + 200]:
            if t[j] - t[i + 1] > longest:
                break
            if math.copysign(1.0, d[j]) == s or j + 1 >= m.size:
                continue
            after = float(np.median(m[j + 1:j + 1 + look]))
            size = min(abs(m[i + 1] - before), abs(m[j] - after))
            if abs(after - before) > 0.5 * size:
                continue
            line = np.interp(t[i + 1:j + 1], [t[i], t[j + 1]], [before, after])
            if np.all(s * (m[i + 1:j + 1] - line) > 0.5 * size):
                out.append((int(i + 1), int(j)))
                skip_to = j
                break
    return out


def find_artefacts(t, m):
    """Spikes, dropouts and clipping in a recording (time [s], moment [N.m]).

    See the module's description for the rules; returns :class:`Artefacts`.
    """
    t = np.asarray(t, dtype=float)
    m = np.asarray(m, dtype=float)
    n = m.size
    if n < 3 * ARTEFACT_RUN:
        return Artefacts(high=float(np.max(m)), low=float(np.min(m)))
    dt = float(np.median(np.diff(t)))
    run = min(max(ARTEFACT_RUN, int(round(ARTEFACT_SECONDS / dt))), ARTEFACT_MAX_RUN)
    med = _moving_median(m, run + 1)
    resid = m - med
    sigma = local_noise(m, resid, dt)
    span = float(np.ptp(med))
    scale = max(span, 1e-12 * max(float(np.max(np.abs(m))), 1.0))
    threshold = np.maximum(ARTEFACT_K * sigma, ARTEFACT_FLOOR * scale)
    out = np.abs(resid) > threshold
    short = [(a, b) for a, b in _runs(out) if b - a + 1 <= run]
    # An outlier among many samples beyond half the threshold is the signal
    # (a tremor near the floor), not an artefact: an artefact stands out of
    # quiet neighbours.
    if short:
        half = max(run + 1, int(round(0.5 * NOISE_WINDOW / dt)))
        c = np.r_[0, np.cumsum(np.abs(resid) > 0.5 * threshold)]

        def busy(a, b):
            lo, hi = max(0, a - half), min(n, b + 1 + half)
            around = c[hi] - c[lo] - (c[min(n, b + 1 + run)] - c[max(0, a - run)])
            return around > ARTEFACT_DENSITY * (hi - lo)
        short = [(a, b) for a, b in short if not busy(a, b)]
    bad = np.zeros(n, dtype=bool)
    for a, b in short + _gaps(t, m, threshold, GAP_SECONDS):
        bad[a:b + 1] = True
    spikes = tuple(_runs(bad))
    rm = Artefacts(spikes=spikes).repaired(t, m)
    # The plateau's level from the repaired moment's running median: a
    # spike on a clipped plateau or one noisy sample above it is no top.
    med = _moving_median(rm, run + 1) if spikes else med
    high, low = float(np.max(med)), float(np.min(med))
    clip_hi = _clipped(t, rm, med, high, -1, sigma, spikes)
    clip_lo = _clipped(t, rm, med, low, +1, sigma, spikes)
    # The level a plateau is clipped at: that of its samples.
    if clip_hi:
        high = float(np.median(rm[Artefacts(spikes=clip_hi).spike_mask(n)]))
    if clip_lo:
        low = float(np.median(rm[Artefacts(spikes=clip_lo).spike_mask(n)]))
    return Artefacts(spikes=spikes, clipped_high=clip_hi, clipped_low=clip_lo,
                     high=high, low=low)


def _quantum(m, inward):
    values = np.unique(m)
    steps = np.diff(values[-50:] if inward < 0 else values[:50])
    return float(np.min(steps)) if steps.size else 0.0


def _clipped(t, rm, med, level, inward, sigma, spikes):
    """Runs of the repaired moment ``rm`` clipped at ``level`` (the top,
    ``inward`` -1, or the bottom, +1): either held exactly at it (and more
    samples there than just inside, :func:`_held`), or a flat plateau within
    :data:`ARTEFACT_FLOOR` of the range of it: at least
    :data:`CLIP_QUIET_SECONDS` (10 samples) whose spread is at most 1.5
    resolution steps plus :data:`CLIP_QUIET_SPREAD` of the range (a
    saturated sensor's plateau, also after a device filter, with one step of
    jitter, or a little below the top a spike or a filter's overshoot
    reaches). A patient's moment is never that still."""
    tol = 1e-9 * max(abs(level), 1.0)
    at = np.abs(rm - level) <= tol
    dt = float(np.median(np.diff(t)))
    shortest = max(CLIP_RUN, int(math.ceil(CLIP_SECONDS / dt - 1e-9)))
    exact = tuple((a, b) for a, b in _runs(at) if b - a + 1 >= shortest)
    exact = tuple(r for r in exact if not any(a <= r[1] and r[0] <= b for a, b in spikes))
    runs = set(_held(rm, exact, level, inward, sigma))
    quantum = _quantum(rm, inward)
    scale = max(float(np.ptp(med)), 1e-12)
    if quantum <= CLIP_QUIET_QUANTUM * scale:
        from scipy.ndimage import maximum_filter1d, minimum_filter1d
        w = max(10, int(round(CLIP_QUIET_SECONDS / dt)))
        if rm.size > w:
            spread = (maximum_filter1d(rm, w, origin=-(w // 2))
                      - minimum_filter1d(rm, w, origin=-(w // 2)))[:rm.size - w + 1]
            flat_start = spread <= 1.5 * quantum + CLIP_QUIET_SPREAD * scale
            # A sample is flat when some window of w samples holding it is.
            c = np.r_[0, np.cumsum(flat_start)]
            idx = np.arange(rm.size)
            flat = c[np.clip(idx + 1, 0, flat_start.size)] - c[np.clip(idx - w + 1, 0,
                                                                       flat_start.size)] > 0
            near = (rm >= level - ARTEFACT_FLOOR * scale if inward < 0
                    else rm <= level + ARTEFACT_FLOOR * scale)
            runs.update((a, b) for a, b in _runs(flat & near) if b - a + 1 >= w)
    return tuple(sorted(runs))


def _merged(t, runs, gap=0.25):
    """Runs closer than ``gap`` [s] joined (a clipped plateau the noise dips out of)."""
    out = []
    for a, b in runs:
        if out and t[a] - t[out[-1][1]] < gap:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def _held(m, runs, level, inward, sigma):
    """The runs at ``level`` (the maximum, ``inward`` -1, or the minimum,
    +1) if the recording is held there: more samples sit exactly at the
    level than in the band just inside it (one noise SD, at least two steps
    of the recording's resolution). A smooth peak that a coarse resolution
    rounds to a few equal samples has more samples just below its top than
    at it; a saturated sensor piles them up at the limit. Else ()."""
    if not runs:
        return ()
    at = int(np.count_nonzero(np.abs(m - level) <= 1e-9 * max(abs(level), 1.0)))
    quantum = _quantum(m, inward)
    band = max(float(np.median(sigma)), 2.0 * quantum)
    inside = (m < level) & (m >= level - band) if inward < 0 else (m > level) & (m <= level + band)
    return runs if at > np.count_nonzero(inside) else ()


def _times(t, runs):
    return ", ".join(f"{t[a]:.2f} s" if a == b else f"{t[a]:.2f}-{t[b]:.2f} s"
                     for a, b in runs[:5]) + (f" and {len(runs) - 5} more" if len(runs) > 5
                                              else "")


def artefact_note(t, found):
    """The note naming the removed artefacts, or None."""
    if not found.spikes:
        return None
    count = sum(b - a + 1 for a, b in found.spikes)
    return (f"removed {len(found.spikes)} artefact(s) (spikes or dropouts, {count} "
            f"sample(s) far from their neighbours) at {_times(t, found.spikes)}: left out "
            "of the fit, and the onset and the release were found without them")


def clipping_messages(t, found, onset, release):
    """(warnings, notes) about clipping: a warning (unreliable) when a run at
    the maximum or minimum lies in the contraction (from the onset [s] to
    the release [s] or the end: the peak or the fatigue phase), a note for
    runs outside it (a baseline clipped at the sensor's zero)."""
    warnings, notes = [], []
    stop = math.inf if release is None else release
    for runs, side, level in ((found.clipped_high, "maximum", found.high),
                              (found.clipped_low, "minimum", found.low)):
        inside = [(a, b) for a, b in runs if t[b] > onset and t[a] <= stop]
        outside = [r for r in runs if r not in inside]
        if inside:
            inside = _merged(t, inside)
            total = sum(float(t[b] - t[a]) for a, b in inside)
            warnings.append(
                f"the moment is clipped at the recording's {side} {level:.4g} N.m for "
                f"{total:.2f} s in the contraction ({_times(t, inside)}): a saturated sensor "
                "or amplifier; the clipped samples were left out of the fit, but the peak or "
                "the fatigue phase is missing, so M_max, fit_min and T_fat are unreliable "
                "(check the device's range and repeat the MVC)")
        if outside:
            outside = _merged(t, outside)
            notes.append(f"the moment sits at the recording's {side} {level:.4g} N.m outside "
                         f"the contraction ({_times(t, outside)}): a clipped baseline")
    return warnings, notes


def fit_mask(t_contraction, raw_index, found, n_raw, min_share=0.5):
    """Which samples of a contraction the fit uses: not the artefacts, and
    not the clipped samples as long as at least ``min_share`` of the samples
    remain, some of them after the last clipped one (the fatigue phase
    still identifies theta). ``raw_index``: each contraction sample's index
    in the raw recording."""
    bad = found.spike_mask(n_raw)[raw_index]
    clip = found.clip_mask(n_raw)[raw_index]
    keep = ~bad
    if clip.any():
        without = keep & ~clip
        last_clip = int(np.nonzero(clip)[0][-1])
        if (np.count_nonzero(without) >= min_share * keep.size
                and np.count_nonzero(without[last_clip:]) >= 8):
            keep = without
    return keep


def filter_note(filter_hz, raw):
    """The note on a declared low-pass filter of ``filter_hz`` [Hz];
    ValueError when it is not below half the sampling rate of ``raw``."""
    rate = 1.0 / float(np.median(np.diff(raw.time)))
    if filter_hz >= rate / 2 * (1 - 1e-9):
        raise ValueError(f"filter_hz = {filter_hz:g} Hz is out of range; allowed: below half "
                         f"the sampling rate, {rate / 2:.4g} Hz (filter_hz)")
    lag = 1.0 / (2 * math.pi * filter_hz)
    return (f"declared device filter: low-pass at {filter_hz:g} Hz (sampling {rate:.4g} Hz): "
            "correlated residuals are expected and covered by the AR(1) intervals; the "
            f"filter's lag, about 1/(2 pi f) = {lag:.3g} s, adds to the fitted T_s")
