"""Speed benchmark: the three Python FMUs built in one process (as
``python build_fmu.py`` and the Python twins of ``build_fmu.py --native``
build them: the native bridge compiled once for the three) against each
in a process of its own (the bridge compiled for every FMU), in the same
run.

Run: ``python benchmarks/bench_python_build.py [--repeats N]``. One round
builds the three FMUs both ways, alternately. The figures are medians of
the builds' CPU seconds (children of this process: the build processes
and their compilers) and of the wall time; the speed-up is the median of
the per-round ratios. Both ways must give the same bytes.

Needs a C compiler (the bridge).
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from build_rounds import children_cpu, compare  # noqa: E402  (this folder)
from nrm.fmi.build import FMUS, build_in_subprocess, build_several_in_subprocess  # noqa: E402


def _build(folder, together):
    """The three FMUs into ``folder``: ``(CPU s, wall s, {name: bytes})``."""
    cpu, wall = children_cpu(), time.perf_counter()
    outputs = {name: folder / f"{name}.fmu" for name in FMUS}
    if together:
        build_several_in_subprocess(outputs)
    else:
        for name, output in outputs.items():
            build_in_subprocess(output, name=name)
    out = {name: path.read_bytes() for name, path in outputs.items()}
    return children_cpu() - cpu, time.perf_counter() - wall, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="rounds (default 3)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="nrm_bench_python_build_") as tmp:
        tmp = Path(tmp)
        compare(args.repeats, lambda i, together: _build(tmp / f"{i}-{together}", together),
                ("one process (the build)", "a process per FMU (reference)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
