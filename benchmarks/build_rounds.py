"""What the build benchmarks share: the CPU clock of the builds' child
processes, and rounds of a build and its reference, made in turn and
printed as medians with their ratio."""

import statistics
from resource import RUSAGE_CHILDREN, getrusage


def children_cpu():
    """CPU seconds (user + system) of the child processes that have ended."""
    r = getrusage(RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def compare(repeats, build, labels):
    """``build(round, is_the_build)`` -> (CPU s, wall s, outputs), ``repeats``
    times each way, in turn; both ways must give the same outputs. Prints
    the medians under ``labels`` (the build's, the reference's) and the
    median of the per-round CPU ratios."""
    rows = {True: [], False: []}
    for i in range(repeats):
        for way in (True, False):
            rows[way].append(build(i, way))
    assert all(r[2] == rows[True][0][2] for r in rows[True] + rows[False]), \
        "the two builds differ"
    width = max(len(label) for label in labels)
    for way, label in zip((True, False), labels):
        cpu = statistics.median(r[0] for r in rows[way])
        wall = statistics.median(r[1] for r in rows[way])
        print(f"{label:{width}s} median {cpu:6.2f} CPU-s  {wall:6.2f} s wall")
    ratio = statistics.median(b[0] / a[0] for a, b in zip(rows[True], rows[False]))
    print(f"speed-up (CPU, median of per-round ratios): {ratio:.2f}x")
