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
    w = 2 * half + 1
    if y.size < w:
        return np.full(y.size, float(np.median(y)))
    pad = np.r_[np.full(half, y[0]), y, np.full(half, y[-1])]
    return np.median(np.lib.stride_tricks.sliding_window_view(pad, w), axis=1)


def _runs(mask):
    """(first, last) index of each run of True in ``mask``."""
    if not mask.any():
        return []
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist()))


def local_noise(m, dt):
    """Robust noise SD [N.m] at each sample: from the second differences
    d_i = m_(i+1) - 2 m_i + m_(i-1) (a rise, a decline or a drift cancels
    in them; for white noise of SD s their SD is sqrt(6) s), as 1.4826
    median |d| / sqrt(6) over consecutive windows of :data:`NOISE_WINDOW`
    s (at least 20 samples), each window the largest of itself and the
    smaller of its neighbours (so an artefact's or edge's own window is
    judged with the noise around it)."""
    n = m.size
    d = np.abs(np.r_[0.0, m[2:] - 2 * m[1:-1] + m[:-2], 0.0])
    w = max(20, int(round(NOISE_WINDOW / dt)))
    blocks = max(1, n // w)
    edges = np.linspace(0, n, blocks + 1).astype(int)
    level = np.array([1.4826 * float(np.median(d[lo:hi])) / math.sqrt(6.0)
                      for lo, hi in zip(edges[:-1], edges[1:])])
    if blocks > 2:
        level = np.maximum(level, np.minimum(np.r_[level[1:], level[-1]],
                                             np.r_[level[0], level[:-1]]))
    return np.repeat(level, np.diff(edges))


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
    run = max(ARTEFACT_RUN, int(round(ARTEFACT_SECONDS / dt)))
    med = _moving_median(m, run + 1)
    resid = m - med
    sigma = local_noise(m, dt)
    span = float(np.ptp(med))
    scale = max(span, 1e-12 * max(float(np.max(np.abs(m))), 1.0))
    out = np.abs(resid) > np.maximum(ARTEFACT_K * sigma, ARTEFACT_FLOOR * scale)
    spikes = tuple((a, b) for a, b in _runs(out) if b - a + 1 <= run)
    high, low = float(np.max(m)), float(np.min(m))
    tol = 1e-9 * max(abs(high), abs(low), 1.0)
    clip_hi = tuple((a, b) for a, b in _runs(m >= high - tol) if b - a + 1 >= CLIP_RUN)
    clip_lo = tuple((a, b) for a, b in _runs(m <= low + tol) if b - a + 1 >= CLIP_RUN)
    # A short run far from its neighbours (a dropout to the sensor's zero,
    # a spike to its maximum) is an artefact, not clipping: clipped samples
    # sit next to samples close to them.
    def apart(run):
        return not any(a <= run[1] and run[0] <= b for a, b in spikes)
    clip_hi = _held(m, tuple(r for r in clip_hi if apart(r)), high, -1, sigma)
    clip_lo = _held(m, tuple(r for r in clip_lo if apart(r)), low, +1, sigma)
    return Artefacts(spikes=spikes, clipped_high=clip_hi, clipped_low=clip_lo,
                     high=high, low=low)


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
    values = np.unique(m)
    steps = np.diff(values[-50:] if inward < 0 else values[:50])
    quantum = float(np.min(steps)) if steps.size else 0.0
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
            "of the fit; the onset and the release were found without them")


def clipping_messages(t, found, onset, release, t_peak_end):
    """(warnings, notes) about clipping: a warning (unreliable) when a run at
    the maximum or minimum lies in the contraction (from the onset [s] to
    the release [s] or the end: the peak or the fatigue phase, where
    ``t_peak_end`` [s] is the end of the rise), a note for runs outside it
    (a baseline clipped at the sensor's zero)."""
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
