"""Benchmark: three parts of fitting a clinic recording, each against its plain form.

Run: ``python benchmarks/bench_recording_parts.py [--repeat N]``. On a 25 s
contraction of person 2 (exact sensor lag, SD 1 N.m noise, 1 s of rest
either side) at 250 Hz and 1 kHz, each also clipped at 100 N.m, timed
alternately in the same run (medians over the four recordings):

* the artefact detector's noise per window
  (:func:`nrm.experiments.artefacts.local_noise`: the windows without a held
  sample in one median per window length) against two medians per window;
* the linearity check's exponential RSS over the tau grid
  (:func:`nrm.experiments.adequacy._line_in_exp_rss`, which
  ``_exponential_rss`` runs: exp taken in place of the tau grid's array)
  against exp into a second fresh array (a few MB per recording, whose page
  faults cost more than the exp);
* the several-contractions check's stretches of active samples
  (:func:`nrm.experiments.detection._stretches`, which
  ``_check_single_contraction`` runs: split with one numpy diff) against a
  loop over the samples.

Prints the medians and ratios; the answers must be identical (checked).
"""

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrm.experiments import adequacy, artefacts, detection  # noqa: E402
from nrm.formulas.analytic import mvc_moment_exact_lag  # noqa: E402
from nrm.subject import PERSON2  # noqa: E402


def recording(rate=1000.0, clip=None):
    """Time [s] and moment [N.m]: rest, a 25 s contraction of person 2, rest."""
    t = np.arange(0.0, 27.0, 1.0 / rate)
    on = (t >= 1.0) & (t < 26.0)
    m = np.where(on, mvc_moment_exact_lag(np.clip(t - 1.0, 0.0, None), PERSON2.M_max,
                                          PERSON2.T_s, PERSON2.fit_min, PERSON2.T_fat), 0.0)
    m = m + np.random.default_rng(2).normal(0.0, 1.0, t.size)
    return t, (np.minimum(m, clip) if clip else m)


def local_noise_plain(m, resid, dt):
    """local_noise with two medians per window (the reference)."""
    n = resid.size
    r = np.abs(resid)
    d = np.abs(np.r_[0.0, m[2:] - 2 * m[1:-1] + m[:-2], 0.0]) / math.sqrt(6.0)
    w = max(20, int(round(artefacts.NOISE_WINDOW / dt)))
    blocks = max(1, n // w)
    edges = np.linspace(0, n, blocks + 1).astype(int)
    held = np.r_[False, m[1:] == m[:-1]] | np.r_[m[:-1] == m[1:], False]
    level = np.full(blocks, np.nan)
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        live = ~held[lo:hi]
        if np.count_nonzero(live) >= 10:
            level[k] = 1.4826 * max(float(np.median(r[lo:hi][live])),
                                    float(np.median(d[lo:hi][live])))
    return artefacts.noise_per_sample(level, r, d, edges)      # the same completion


def rss_grid_plain(s, yc, log_taus):
    """The tau grid's RSS with exp into a fresh array (the reference)."""
    x = np.exp(-s[:, None] / np.exp(np.asarray(log_taus))[None, :])
    x -= x.mean(axis=0)
    sxx = np.einsum("ij,ij->j", x, x)
    sxy = yc @ x
    return np.where(sxx > 1e-300, float(yc @ yc) - sxy * sxy / sxx, float(yc @ yc))


def rss_grid(s, yc, log_taus):
    """The same with exp in place: what _exponential_rss runs."""
    return adequacy._line_in_exp_rss(s, yc, float(yc @ yc), log_taus)


def stretches_plain(tt, idx):
    """The several-contractions check's stretches, one sample at a time (the reference)."""
    segments = [[idx[0], idx[0]]]
    for i in idx[1:]:
        if tt[i] - tt[segments[-1][1]] > detection.MIN_REST:
            segments.append([i, i])
        else:
            segments[-1][1] = i
    return segments


def stretches(tt, idx):
    """The same split with numpy: what _check_single_contraction runs."""
    return [list(p) for p in detection._stretches(tt, idx)]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    cases = {"250 Hz": recording(250.0), "250 Hz clipped": recording(250.0, clip=100.0),
             "1 kHz": recording(), "1 kHz clipped": recording(clip=100.0)}
    prepared = {}
    for name, (t, m) in cases.items():
        dt = float(np.median(np.diff(t)))
        med = artefacts._moving_median(m, 21)
        phase = t >= 3.0
        s = t[phase] - t[phase][0]
        yc = m[phase] - float(np.mean(m[phase]))
        span = float(s[-1])
        grid = np.linspace(math.log(1e-3 * span), math.log(1e3 * span), 61)
        prepared[name] = (t, m, dt, m - med, s, yc, grid)
    times = {k: [] for k in ("noise", "noise_plain", "rss", "rss_plain", "split", "split_plain")}
    # One part at a time (the grid's arrays of several MB would otherwise
    # leave the others' allocations to fresh pages), the form and its plain
    # reference in turn first (the first of a pair finds the pages the
    # other freed).

    def pair(key, i, fast, plain):
        calls = [(key, fast), (key + "_plain", plain)][::1 if i % 2 else -1]
        out = {}
        for k, fn in calls:
            d, out[k] = timed(fn)
            times[k].append(d)
        return out[key], out[key + "_plain"]
    for i in range(args.repeat):
        for name, (t, m, dt, resid, s, yc, grid) in prepared.items():
            a, b = pair("noise", i, lambda: artefacts.local_noise(m, resid, dt),
                        lambda: local_noise_plain(m, resid, dt))
            assert np.array_equal(a, b), name
    for i in range(args.repeat):
        for name, (t, m, dt, resid, s, yc, grid) in prepared.items():
            a, b = pair("rss", i, lambda: rss_grid(s, yc, grid),
                        lambda: rss_grid_plain(s, yc, grid))
            assert np.array_equal(a, b), name
    for i in range(args.repeat):
        for name, (t, m, dt, resid, s, yc, grid) in prepared.items():
            idx = np.nonzero(m > 0.05 * float(np.max(m)))[0]
            a, b = pair("split", i, lambda: stretches(t, idx), lambda: stretches_plain(t, idx))
            assert a == b, name
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"noise per window           median {1e3 * med['noise']:7.2f} ms  "
          f"(x{med['noise_plain'] / med['noise']:.1f} faster than two medians per window, "
          f"{1e3 * med['noise_plain']:.2f} ms; identical)")
    print(f"exponential RSS, tau grid  median {1e3 * med['rss']:7.2f} ms  "
          f"(x{med['rss_plain'] / med['rss']:.1f} faster than exp into a fresh array, "
          f"{1e3 * med['rss_plain']:.2f} ms; identical)")
    print(f"contraction stretches      median {1e3 * med['split']:7.2f} ms  "
          f"(x{med['split_plain'] / med['split']:.0f} faster than one sample at a time, "
          f"{1e3 * med['split_plain']:.2f} ms; identical)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
