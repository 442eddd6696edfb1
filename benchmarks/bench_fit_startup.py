"""Benchmark: what a command that fits a recording pays to start, and the
AR(1) filter of the fit's covariance.

Run: ``python benchmarks/bench_fit_startup.py [--repeat N]``. Timed
alternately in the same run:

* the CPU time (user + system, of the child) of a fresh interpreter that
  imports :mod:`nrm.experiments.recording` (all a recording's fit needs)
  against the plain reference: a fresh interpreter importing only numpy,
  scipy.optimize, scipy.special and scipy.ndimage, the libraries the fit
  calls; the difference is nrm's own modules (before the filter was
  written in numpy, importing scipy.signal for lfilter also imported
  scipy.stats, about half a second: the third line, the same with
  scipy.signal);
* :func:`nrm.experiments.mvc.ar1_filter` on a 12 000 x 4 Jacobian-like
  array (a 12 s recording at 1 kHz) against scipy.signal.lfilter on the
  same, with their largest relative difference.

Prints the medians and the ratios.
"""

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nrm.experiments.mvc import ar1_filter  # noqa: E402

NRM = "import nrm.experiments.recording"
PLAIN = "import numpy, scipy.optimize, scipy.special, scipy.ndimage"
WITH_SIGNAL = PLAIN + ", scipy.signal"


def _cpu_of(code):
    """User + system CPU seconds of a fresh interpreter running ``code``."""
    before = os.times()
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                   env=dict(os.environ, PYTHONPATH=str(ROOT)))
    after = os.times()
    return (after.children_user - before.children_user
            + after.children_system - before.children_system)


def _time(f, repeat=20):
    start = time.perf_counter()
    for _ in range(repeat):
        f()
    return (time.perf_counter() - start) / repeat


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="rounds (default 7)")
    args = ap.parse_args(argv)
    from scipy.signal import lfilter
    x = np.random.default_rng(0).normal(size=(12_000, 4)).cumsum(axis=0)
    rho = 0.95
    times = {"nrm": [], "plain": [], "signal": [], "ar1": [], "lfilter": []}
    for _ in range(args.repeat):
        times["nrm"].append(_cpu_of(NRM))
        times["plain"].append(_cpu_of(PLAIN))
        times["signal"].append(_cpu_of(WITH_SIGNAL))
        times["ar1"].append(_time(lambda: ar1_filter(x, rho)))
        times["lfilter"].append(_time(lambda: lfilter([1.0], [1.0, -rho], x, axis=0)))
    med = {k: statistics.median(v) for k, v in times.items()}
    ref = lfilter([1.0], [1.0, -rho], x, axis=0)
    diff = float(np.max(np.abs(ar1_filter(x, rho) - ref) / np.maximum(np.abs(ref), 1.0)))
    print(f"fresh interpreter, import nrm.experiments.recording  median CPU "
          f"{med['nrm']:.3f} s")
    print(f"fresh interpreter, numpy + the scipy parts it uses  median CPU "
          f"{med['plain']:.3f} s   ratio {med['nrm'] / med['plain']:.2f}")
    print(f"fresh interpreter, the same and scipy.signal         median CPU "
          f"{med['signal']:.3f} s   ratio {med['nrm'] / med['signal']:.2f}")
    print(f"ar1_filter, 12000 x 4, rho {rho}                     median "
          f"{1e3 * med['ar1']:.3f} ms")
    print(f"scipy.signal.lfilter, the same                       median "
          f"{1e3 * med['lfilter']:.3f} ms   ratio {med['ar1'] / med['lfilter']:.2f}   "
          f"largest relative difference {diff:.1e}")


if __name__ == "__main__":
    main()
