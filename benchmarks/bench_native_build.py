"""Speed benchmark: the native FMI 3.0 and Model Exchange build of the
three models with its objects shared against the same build with every
variant compiling its own, in the same run.

Run: ``python benchmarks/bench_native_build.py [--repeats N]``. One round
builds the nine variants (FMI 3.0 co-simulation, FMI 2.0 and FMI 3.0
Model Exchange of each model; linux64 and win64) twice, alternately: as
the build does (:func:`nrm.fmi.native_fmi3.build_all`: one
:class:`~nrm.fmi.native_build.ObjectStore` for all, so each C file is
compiled once per compiler, defines and inputs) and, as the plain
reference, each variant with a store of its own (every C file compiled for every variant,
as a one-command build per binary does). The figures are medians of the
compilers' CPU seconds (children of this process) and of the wall time;
the speed-up is the median of the per-round ratios. Both builds must give
the same bytes.

Needs the C compiler and x86_64-w64-mingw32-gcc.
"""

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from resource import RUSAGE_CHILDREN, getrusage

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrm.fmi import native_build, native_fmi3  # noqa: E402
from nrm.fmi.build import build_in_subprocess  # noqa: E402

NAMES = tuple(native_fmi3.ME_MODELS)
KINDS = (("fmi3", "fmi3"), ("me2", "me"), ("me3", "fmi3/me"))


def _cpu():
    r = getrusage(RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _build(folder, twins, shared):
    """The nine variants into ``folder``: ``(CPU s, wall s, {path: bytes})``."""
    cpu, wall = _cpu(), time.perf_counter()
    if shared:
        native_fmi3.build_all(folder, list(NAMES), twins)
    else:
        for name in NAMES:
            for kind, sub in KINDS:
                native_fmi3.build_variant(native_build.NATIVE_MODELS[name],
                                          folder / sub / f"{name}.fmu", kind, twins[name])
    out = {f"{sub}/{name}": (folder / sub / f"{name}.fmu").read_bytes()
           for name in NAMES for _, sub in KINDS}
    return _cpu() - cpu, time.perf_counter() - wall, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="rounds (default 3)")
    args = parser.parse_args(argv)
    native_build.mingw()
    with tempfile.TemporaryDirectory(prefix="nrm_bench_build_") as tmp:
        tmp = Path(tmp)
        twins = {name: build_in_subprocess(tmp / f"{name}.python.fmu", name=name)
                 for name in NAMES}
        rows = {True: [], False: []}
        for i in range(args.repeats):
            for shared in (True, False):
                rows[shared].append(_build(tmp / f"{i}-{shared}", twins, shared))
        assert all(r[2] == rows[True][0][2] for r in rows[True] + rows[False]), \
            "the two builds differ"
    for shared, label in ((True, "objects shared (the build)"),
                          (False, "one store per variant (reference)")):
        cpu = statistics.median(r[0] for r in rows[shared])
        wall = statistics.median(r[1] for r in rows[shared])
        print(f"{label:36s} median {cpu:6.2f} CPU-s  {wall:6.2f} s wall")
    ratio = statistics.median(b[0] / a[0] for a, b in zip(rows[True], rows[False]))
    print(f"speed-up (CPU, median of per-round ratios): {ratio:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
