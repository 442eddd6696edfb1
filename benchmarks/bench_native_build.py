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
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from build_rounds import children_cpu, compare  # noqa: E402  (this folder)
from nrm.fmi import native_build, native_fmi3  # noqa: E402
from nrm.fmi.build import build_in_subprocess  # noqa: E402

NAMES = tuple(native_fmi3.ME_MODELS)
KINDS = (("fmi3", "fmi3"), ("me2", "me"), ("me3", "fmi3/me"))


def _build(folder, twins, shared):
    """The nine variants into ``folder``: ``(CPU s, wall s, {path: bytes})``."""
    cpu, wall = children_cpu(), time.perf_counter()
    if shared:
        native_fmi3.build_all(folder, list(NAMES), twins)
    else:
        for name in NAMES:
            for kind, sub in KINDS:
                native_fmi3.build_variant(native_build.NATIVE_MODELS[name],
                                          folder / sub / f"{name}.fmu", kind, twins[name])
    out = {f"{sub}/{name}": (folder / sub / f"{name}.fmu").read_bytes()
           for name in NAMES for _, sub in KINDS}
    return children_cpu() - cpu, time.perf_counter() - wall, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="rounds (default 3)")
    args = parser.parse_args(argv)
    native_build.mingw()
    with tempfile.TemporaryDirectory(prefix="nrm_bench_build_") as tmp:
        tmp = Path(tmp)
        twins = {name: build_in_subprocess(tmp / f"{name}.python.fmu", name=name)
                 for name in NAMES}
        compare(args.repeats, lambda i, shared: _build(tmp / f"{i}-{shared}", twins, shared),
                ("objects shared (the build)", "one store per variant (reference)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
