"""Benchmark: a 100 000-subject cohort end to end with ``nrm batch`` on the
native FMU, against the plain single-process loop in the same run.

Run: ``python benchmarks/bench_cohort.py [--subjects 100000] [--workers 2]
[--python-sample 2000]``.

* the batch: ``nrm batch COHORT.csv -o RESULTS.csv --workers 2 --fmu-kind
  native`` (closed form and simulated 10-RM for every subject) as a user
  runs it, in a fresh process: the wall time from start to exit, with the
  interpreter's start, the cluster's start, reading the cohort and writing
  the results;
* the reference: the plain loop, :func:`nrm.prediction.predict` (both
  methods) over the same subjects in this process through the native FMU
  (session warmed up first), timed before and after the batch (their mean,
  so that a drift of the machine's speed does not favour either side);
* for scale, the same loop through the Python FMU over the first
  ``--python-sample`` subjects, extrapolated linearly to the whole cohort
  (labelled as an extrapolation; 0 leaves it out).

Prints the times, the subjects per second and the batch's speed-up over the
loop, and checks that the batch's results equal the loop's for every
subject. On a machine shared with other work the wall-clock figures move
with that work; the load average is printed beside them.
"""

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrm.fmi.cache import fmu_path  # noqa: E402
from nrm.fmi.session import FmuSession  # noqa: E402
from nrm.frontends.batch import random_cohort, write_cohort  # noqa: E402
from nrm.prediction import predict  # noqa: E402
from nrm.subject import Subject  # noqa: E402

REPS = 10
SEED = 100


def loop(subjects, session):
    t0 = time.perf_counter()
    out = []
    for s in subjects:
        p = predict(s, REPS, session=session)
        out.append((p.closed_form_kg, p.simulated_kg))
    return time.perf_counter() - t0, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subjects", type=int, default=100_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--python-sample", type=int, default=2000)
    args = parser.parse_args()
    n = args.subjects
    native_fmu, python_fmu = fmu_path(kind="native"), fmu_path(kind="python")   # built first
    rows = random_cohort(n, seed=SEED)
    subjects = [Subject(**{k: v for k, v in r.items() if k != "id"}) for r in rows]
    native = FmuSession(native_fmu, instance_name="bench-cohort")
    predict(subjects[0], REPS, session=native)                                # warm up
    print(f"{n} random subjects in Table 1's ranges (seed {SEED}), closed form and "
          f"simulated {REPS}-RM; {os.cpu_count()} CPUs")

    t_before, loads = loop(subjects, native)
    print(f"plain loop, native FMU, this process: {t_before:.1f} s "
          f"({n / t_before:.0f} subjects/s); load {os.getloadavg()[0]:.1f}", flush=True)
    exe = Path(sys.executable).parent / "nrm"
    with tempfile.TemporaryDirectory() as tmp:
        cohort, results = Path(tmp) / "cohort.csv", Path(tmp) / "results.csv"
        write_cohort(rows, cohort)
        env = dict(os.environ, NRM_FMU=str(native_fmu))
        t0 = time.perf_counter()
        done = subprocess.run([str(exe), "batch", str(cohort), "-o", str(results),
                               "--workers", str(args.workers), "--fmu-kind", "native"],
                              env=env, capture_output=True, text=True)
        t_batch = time.perf_counter() - t0
        if done.returncode != 0:
            raise SystemExit(f"nrm batch failed: {done.stderr.strip()}")
        print(f"nrm batch --workers {args.workers} --fmu-kind native, end to end: "
              f"{t_batch:.1f} s ({n / t_batch:.0f} subjects/s); load "
              f"{os.getloadavg()[0]:.1f}; it said: {done.stdout.strip()}", flush=True)
        with open(results, newline="") as f:
            got = {(r["id"], int(r["reps"])): (float(r["closed_form_kg"]),
                                                float(r["simulated_kg"]))
                   for r in csv.DictReader(f)}
    t_after, again = loop(subjects, native)
    t_loop = (t_before + t_after) / 2
    equal = again == loads and all(got[(r["id"], REPS)] == a for r, a in zip(rows, loads))
    print(f"plain loop again: {t_after:.1f} s; mean {t_loop:.1f} s")
    print(f"\n{n} subjects end to end: nrm batch {t_batch:.1f} s = {t_loop / t_batch:.2f}x "
          f"the plain loop ({t_loop:.1f} s, native FMU); answers equal for every subject: "
          f"{'yes' if equal else 'NO'}")
    native.close()
    k = min(args.python_sample, n)
    if k:
        python = FmuSession(python_fmu, instance_name="bench-cohort-python")
        predict(subjects[0], REPS, session=python)
        t_py, _ = loop(subjects[:k], python)
        python.close()
        print(f"Python FMU, plain loop over the first {k} subjects: {t_py:.1f} s; "
              f"EXTRAPOLATED to {n}: {t_py * n / k:.0f} s ({t_py * n / k / t_loop:.1f}x the "
              "native loop)")


if __name__ == "__main__":
    main()
