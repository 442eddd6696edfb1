"""Benchmark: what a batch spends per cohort row beside the 10-RM itself, on
a worker and in the client, each against its plain form in the same run.

Run: ``python benchmarks/bench_batch_rows.py [--rows 12000] [--repeat 9]``.

The rows are random subjects in Table 1's ranges
(:func:`nrm.frontends.batch_cohort.random_cohort`), read from a cohort
file as ``nrm batch`` reads them. Timed with the process's CPU clock (the
figures do not count other processes' load), in turn so that a drift of
the machine's speed favours neither side:

* **the row check on a worker**: :func:`~nrm.frontends.batch_cohort.checked`
  (one ``float()`` per cell and Subject's range checks for a row of plain
  allowed numbers) against the full check it falls back to for any other
  row (``_item_of``, which makes each cell's message ready); both must
  give the same items;
* **the client's rows**: reading the cohort, one result row per subject,
  and the keys the end of a batch sorts them by, in a process that has
  imported numpy, scipy and dask, inside
  :func:`~nrm.frontends.batch.frozen_heap` (as ``run_batch`` does) against
  the same work with the garbage collector walking every object;
* **a result row** made by :func:`~nrm.frontends.batch_rows.row_of` (on
  the workers and in the client) against ``BatchRow(*values)``.

Prints each median in microseconds per row and the ratio of the plain form
to the batch's.
"""

import argparse
import gc
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import dask.distributed  # noqa: E402,F401  (a client's heap: dask, numpy, scipy)
import scipy.optimize  # noqa: E402,F401

from nrm.frontends.batch import frozen_heap  # noqa: E402
from nrm.frontends.batch_cohort import (  # noqa: E402
    _item_of, checked, load_cohort, random_cohort, write_cohort,
)
from nrm.frontends.batch_rows import NO_FIT, BatchRow, row_of  # noqa: E402


def cpu_us_per_row(work, rows):
    t = time.process_time()
    work()
    return (time.process_time() - t) / rows * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=12000)
    parser.add_argument("--repeat", type=int, default=9)
    args = parser.parse_args()
    n = args.rows
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cohort.csv"
        write_cohort(random_cohort(n, seed=2024), path)
        items, _ = load_cohort(path)

        def fast():
            return [checked(it) for it in items]

        def full():
            return [_item_of(it.order, dict(zip(it.columns, it.cells), _line=it.line), None)
                    for it in items]

        assert fast() == full(), "the two checks give other items"

        def client_rows():
            got, _ = load_cohort(path)
            rows = [BatchRow(it.id, 10, None, 30.0 + 1e-3 * k, "ok", "")
                    for k, it in enumerate(got)]
            return {(r.id, r.reps) for r in rows}

        def frozen():
            with frozen_heap():
                client_rows()

        values = [(it.id, 10, 31.0, 30.0 + 1e-3 * k, "ok", "") + NO_FIT
                  for k, it in enumerate(items)]

        def rows_made():
            return [row_of(v) for v in values]

        def rows_initialised():
            return [BatchRow(*v) for v in values]

        assert rows_made() == rows_initialised()

        times = {"check": [], "full check": [], "client, frozen heap": [],
                 "client, every object walked": [], "row_of": [], "BatchRow()": []}
        for _ in range(args.repeat):
            times["check"].append(cpu_us_per_row(fast, n))
            times["full check"].append(cpu_us_per_row(full, n))
            gc.collect()
            times["client, frozen heap"].append(cpu_us_per_row(frozen, n))
            gc.collect()
            times["client, every object walked"].append(cpu_us_per_row(client_rows, n))
            gc.collect()
            times["row_of"].append(cpu_us_per_row(rows_made, n))
            gc.collect()
            times["BatchRow()"].append(cpu_us_per_row(rows_initialised, n))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{n} random cohort rows, {args.repeat} rounds, CPU time per row (median)")
    print(f"row check on a worker      {med['check']:6.2f} us; the full check "
          f"{med['full check']:6.2f} us: {med['full check'] / med['check']:.2f}x")
    print(f"client's rows, frozen heap {med['client, frozen heap']:6.2f} us; every object "
          f"walked {med['client, every object walked']:6.2f} us: "
          f"{med['client, every object walked'] / med['client, frozen heap']:.2f}x")
    print(f"a result row by row_of   {med['row_of']:6.2f} us; by BatchRow() "
          f"{med['BatchRow()']:6.2f} us: {med['BatchRow()'] / med['row_of']:.2f}x")


if __name__ == "__main__":
    main()
