"""Benchmark: batch throughput on a 2-worker local dask cluster against the
single-process API loop, and the cluster's fixed start-up cost.

Run: ``python benchmarks/bench_batch.py [--repeat 5] [--subjects N]
[--small N] [--fmu-kind native|python] [--dask-defaults]`` (the last: the local cluster
with dask's default settings, without ``LOCAL_CLUSTER_CONFIG``, to see what
those settings gain). The FMU kind is nrm's default (native) unless given:
with the native FMU a subject costs about a sixth of the Python FMU's, so
the batch's fixed costs per chunk weigh more, and the chunks grow by the
rows' cost (``ROW_COST`` in :mod:`nrm.frontends.batch_engine`).

Random subjects, uniform in Table 1's parameter ranges (seeded,
:func:`nrm.frontends.batch_cohort.random_cohort`), simulated 10-RM: by
default 2000 (and a small batch of 400) through the Python FMU, and six
times as many (12 000 and 2400, the same compute time) through the native
one, whose 10-RM costs a sixth: with 2000 native
subjects the marginal work (1600 subjects, about 0.3 s on two workers) is
smaller than the spread of the cluster's start, which the marginal figure
subtracts. Each round times, one after the other so they share the
machine's state:

* the plain loop: :func:`~nrm.experiments.repetition_maximum.simulated_nrm`
  over all the subjects in this process (FMU session warmed up first),
  each subject's ``Subject`` made from its row inside the loop, as a
  loop over a cohort makes it (and the batch does), once before and once
  after the batches (the round's loop rate is that of the two together,
  so that a drift of the machine's speed during the round does not
  favour either side); beside it, once per round, the loop over Subject
  objects made before it, their FMU parameters computed
  before the rounds (the reference of earlier versions of this script,
  some 5 % faster than any single pass over a cohort); and, as the machine's own ceiling
  for 2 processes, the two halves of that loop in two fresh processes at
  once (timed from a common start, until the slower ends): on a shared
  virtual machine two busy cores are often slower each than one;
* ``run_batch`` of the small batch and of all subjects with
  ``workers=2``, each in a fresh Python process (so each pays a cold
  cluster start, as ``nrm batch`` does), timed inside it around
  ``run_batch`` (the interpreter's own start and ``import nrm`` excluded).

Marginal batch throughput = (big - small) / (T_big - T_small) subjects/s;
fixed start-up cost = T_small - small / marginal rate (the intercept), and beside it
the time of a whole 2-subject batch (a direct upper bound). Prints the
medians over the rounds and the ratio to the loop (median of the per-round
ratios). Targets: marginal >= 1.6x the loop, start-up <= 3 s. On a shared
machine the figures move with the other load; the answers must agree
exactly. The script also prints the worker processes' CPU time per
subject against the loop's (psutil), which does not depend on the other
load, and the throughput that implies on 2 idle cores.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrm.frontends.batch import run_batch  # noqa: E402
from nrm.frontends.batch_cohort import random_cohort, write_cohort  # noqa: E402

REPS = 10
SEED = 2024


def child(cohort, output):
    """Time one batch in this (fresh) process; print JSON with its wall time
    and the CPU time [s] of this process and of its worker processes."""
    import threading

    import psutil

    me = psutil.Process()
    seen, stop = {}, threading.Event()

    def sample():                 # last CPU time seen of every descendant
        known, scanned = {}, 0.0
        while not stop.is_set():
            if time.monotonic() - scanned >= 1.0:   # a scan of all processes: 1.5 ms
                scanned = time.monotonic()
                for p in me.children(recursive=True):
                    known.setdefault(p.pid, p)
            for pid, p in list(known.items()):       # 20 us each
                try:
                    t = p.cpu_times()
                    seen[pid] = t.user + t.system
                except psutil.Error:
                    known.pop(pid)
            stop.wait(0.05)
    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    c0, t0 = me.cpu_times(), time.perf_counter()
    run_batch(cohort, reps=REPS, method="simulate", workers=2, output=output, force=True)
    seconds = time.perf_counter() - t0
    c1 = me.cpu_times()
    stop.set()
    watcher.join()
    print(json.dumps({"seconds": seconds, "workers_cpu": sum(seen.values()),
                      "own_cpu": c1.user + c1.system - c0.user - c0.system}))


def batch_in_subprocess(cohort, output, dask_defaults=False):
    t0 = time.perf_counter()
    extra = ["--dask-defaults"] if dask_defaults else []
    proc = subprocess.run([sys.executable, __file__, "--child", str(cohort), str(output)]
                          + extra, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    return json.loads(proc.stdout.strip().splitlines()[-1]), wall


def half(k, n):
    """Child: the plain loop over every other subject (``k``: 0 or 1) of the
    ``n``-subject cohort, timed from the parent's "go" (both halves then run
    at once); prints JSON with the wall time [s]."""
    from nrm.experiments.repetition_maximum import simulated_nrm
    from nrm.subject import Subject
    rows = random_cohort(n, seed=SEED)[k::2]
    params = [{c: v for c, v in r.items() if c != "id"} for r in rows]
    simulated_nrm(Subject(**params[0]), REPS)               # warm the FMU session
    print("ready", flush=True)
    sys.stdin.readline()
    t0 = time.perf_counter()
    for p in params:
        simulated_nrm(Subject(**p), REPS)
    print(json.dumps({"seconds": time.perf_counter() - t0}), flush=True)


def halves_at_once(n):
    """The machine's own ceiling for 2 processes: both halves of the plain loop
    in two processes at once; the wall time [s] until the slower one ends."""
    procs = [subprocess.Popen([sys.executable, __file__, "--half", str(k), str(n)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for k in (0, 1)]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    seconds = [json.loads(p.stdout.readline())["seconds"] for p in procs]
    for p in procs:
        p.wait()
    return max(seconds)


def loop(subjects):
    """The plain API loop over ``subjects``: Subject objects, or the cohort's
    rows as keyword dicts, each made into a new Subject inside the timed loop
    (as a loop over a cohort does, and the batch); (wall [s], CPU [s], the
    10-RMs [kg])."""
    from nrm.experiments.repetition_maximum import simulated_nrm
    from nrm.subject import Subject
    t0, c0 = time.perf_counter(), time.process_time()
    out = [simulated_nrm(Subject(**s) if isinstance(s, dict) else s, REPS).load_kg
           for s in subjects]
    return time.perf_counter() - t0, time.process_time() - c0, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="rounds (default 5)")
    parser.add_argument("--subjects", type=int, default=None,
                        help="big batch (default 2000 through the Python FMU, 12000 native)")
    parser.add_argument("--small", type=int, default=None,
                        help="small batch (default a fifth of the big one)")
    parser.add_argument("--fmu-kind", choices=("native", "python"), default=None,
                        help="the FMU kind of loop and batch (default: NRM_FMU_KIND, else "
                             "native); NRM_FMU, if set, is used as it is")
    parser.add_argument("--dask-defaults", action="store_true",
                        help="run the local cluster with dask's default settings instead "
                             "of nrm's LOCAL_CLUSTER_CONFIG (to see what those gain)")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument("--half", nargs=2, type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.half:
        half(*args.half)
        return
    if args.child:
        if args.dask_defaults:
            import nrm.frontends.batch_local as batch_local
            batch_local.LOCAL_CLUSTER_CONFIG = {}
        child(*args.child)
        return

    from nrm.experiments.repetition_maximum import simulated_nrm
    from nrm.fmi.cache import fmu_path
    from nrm.subject import Subject

    # Built once, before timing; loop and batch (its processes inherit this) use it.
    os.environ.setdefault("NRM_FMU", str(fmu_path(kind=args.fmu_kind)))
    from nrm.fmi.cache import fmu_kind_of
    kind = fmu_kind_of(os.environ["NRM_FMU"])
    big = args.subjects or (12000 if kind == "native" else 2000)
    small = args.small or big // 5
    rows = random_cohort(big, seed=SEED)
    params = [{k: v for k, v in r.items() if k != "id"} for r in rows]
    subjects = [Subject(**p) for p in params]
    [s.fmu_parameters() for s in subjects]    # cached from round 1 on, as said above
    simulated_nrm(subjects[0], REPS)                        # warm the FMU session
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{kind} FMU {os.environ['NRM_FMU']}")
    print(f"{big} random subjects in Table 1's ranges (seed {SEED}), simulated {REPS}-RM, "
          f"2 local workers ({'dask defaults' if args.dask_defaults else 'LOCAL_CLUSTER_CONFIG'}); "
          f"{cpus} CPUs, load average {os.getloadavg()[0]:.1f}")

    with tempfile.TemporaryDirectory() as tmp:
        cohort_small, cohort_big = Path(tmp) / "small-cohort.csv", Path(tmp) / "cohort.csv"
        write_cohort(rows[:small], cohort_small)
        write_cohort(rows, cohort_big)
        t_loop, t_small, t_big, walls, ratios, startups = [], [], [], [], [], []
        cpu_ratios, marginals, tinies, ceilings, own_ratios = [], [], [], [], []
        built_ratios = []
        cohort_tiny = Path(tmp) / "tiny-cohort.csv"
        write_cohort(rows[:2], cohort_tiny)
        answers_equal, loads_seen = True, []
        for k in range(args.repeat):
            dt_before, cpu_before, loads = loop(params)
            plain = args.dask_defaults
            small_run, _ = batch_in_subprocess(cohort_small, Path(tmp) / "small.csv", plain)
            big_run, wall = batch_in_subprocess(cohort_big, Path(tmp) / "big.csv", plain)
            tinies.append(batch_in_subprocess(cohort_tiny, Path(tmp) / "tiny.csv",
                                              plain)[0]["seconds"])
            dt_after, cpu_after, again = loop(params)
            ceilings.append((dt_before + dt_after) / 2 / halves_at_once(big))
            dt_built, _, built_loads = loop(subjects)
            answers_equal &= again == loads == built_loads
            dt_loop, cpu_loop = (dt_before + dt_after) / 2, (cpu_before + cpu_after) / 2
            dt_small, dt_big = small_run["seconds"], big_run["seconds"]
            # CPU per subject in the workers (marginal) against the loop's.
            cpu_marginal = (big_run["workers_cpu"] - small_run["workers_cpu"]) / (big - small)
            cpu_ratios.append(cpu_marginal / (cpu_loop / big))
            # ... and of the batch's own process (client, scheduler, writing the rows),
            # which shares the same cores with the workers.
            own_marginal = (big_run["own_cpu"] - small_run["own_cpu"]) / (big - small)
            own_ratios.append(own_marginal / (cpu_loop / big))
            marginal = (big - small) / (dt_big - dt_small)
            loop_rate = big / dt_loop
            startup = dt_small - small / marginal
            t_loop.append(dt_loop)
            t_small.append(dt_small)
            t_big.append(dt_big)
            walls.append(wall)
            ratios.append(marginal / loop_rate)
            built_ratios.append(marginal * dt_built / big)
            marginals.append(marginal)
            startups.append(startup)
            loads_seen.append(os.getloadavg()[0])
            got = _read(Path(tmp) / "big.csv")
            answers_equal &= [got[r["id"]] for r in rows] == loads
            print(f"round {k + 1}: loop {dt_loop:.2f} s ({loop_rate:.0f} subjects/s), batch "
                  f"{small} {dt_small:.2f} s, {big} {dt_big:.2f} s -> marginal "
                  f"{marginal:.0f} subjects/s ({marginal / loop_rate:.2f}x), start-up "
                  f"{startup:.2f} s (2-subject batch {tinies[-1]:.2f} s); CPU per subject: loop {1000 * cpu_loop / big:.2f} ms, "
                  f"workers {1000 * cpu_marginal:.2f} ms, batch process "
                  f"{1000 * own_marginal:.2f} ms; two plain loops at once "
                  f"{ceilings[-1]:.2f}x; loop over Subjects built before "
                  f"{dt_built:.2f} s ({built_ratios[-1]:.2f}x); load {loads_seen[-1]:.1f}",
                  flush=True)

    summary(big, small, answers_equal, t_loop=t_loop, t_small=t_small, t_big=t_big, walls=walls,
            ratios=ratios, built_ratios=built_ratios, marginals=marginals, startups=startups,
            tinies=tinies, cpu_ratios=cpu_ratios, own_ratios=own_ratios, ceilings=ceilings, loads_seen=loads_seen)


def summary(big, small, answers_equal, **rounds):
    """Print the medians over the rounds (``rounds``: each figure's list,
    one value per round), their ratios and the targets."""
    from types import SimpleNamespace
    r = SimpleNamespace(**rounds)
    m_loop, m_small, m_big = (statistics.median(x) for x in (r.t_loop, r.t_small, r.t_big))
    m_marginal = statistics.median(r.marginals)
    print()
    print(f"median single-process loop   {m_loop:7.2f} s  {big / m_loop:6.0f} subjects/s  "
          f"({1000 * m_loop / big:.2f} ms per 10-RM)")
    print(f"median batch of {small:<5}        {m_small:7.2f} s")
    print(f"median batch of {big:<5}        {m_big:7.2f} s  (fresh process wall "
          f"{statistics.median(r.walls):.2f} s)")
    print(f"marginal batch throughput    {m_marginal:6.0f} subjects/s  = "
          f"{statistics.median(r.ratios):.2f}x the loop (median of per-round ratios; "
          "target >= 1.6x)")
    print(f"  against the loop over Subject objects built before it, whose FMU parameters "
          f"are cached before the rounds: {statistics.median(r.built_ratios):.2f}x")
    print(f"fixed start-up cost          {statistics.median(r.startups):7.2f} s  (target <= 3 s; "
          f"a whole 2-subject batch: {statistics.median(r.tinies):.2f} s)")
    cpu_ratio = statistics.median(r.cpu_ratios)
    print(f"CPU per subject, workers/loop {cpu_ratio:6.2f}  -> on 2 idle cores the marginal "
          f"throughput would be about {2 / cpu_ratio:.2f}x the loop (wall-clock figures "
          "above share the CPUs with whatever else runs)")
    own_ratio = statistics.median(r.own_ratios)
    print(f"CPU per subject, batch process (client, scheduler, rows written)/loop "
          f"{own_ratio:.2f}; workers + batch process {cpu_ratio + own_ratio:.2f} -> on 2 idle "
          f"cores at most {2 / (cpu_ratio + own_ratio):.2f}x the loop (all of it on 2 cores)")
    print(f"the machine's own ceiling: the plain loop halved into 2 processes at once "
          f"{statistics.median(r.ceilings):.2f}x the loop (median; rounds "
          f"{min(r.ceilings):.2f}-{max(r.ceilings):.2f}x); the batch reached "
          f"{statistics.median(r / c for r, c in zip(r.ratios, r.ceilings)):.0%} of it "
          "(median of per-round shares)")
    print(f"load average at the end {os.getloadavg()[0]:.1f} (rounds: "
          f"{', '.join(f'{x:.1f}' for x in r.loads_seen)})")
    print(f"answers: batch == loop for all {big} subjects in every round: "
          f"{'yes' if answers_equal else 'NO'}")


def _read(path):
    import csv
    with open(path, newline="") as f:
        return {r["id"]: float(r["simulated_kg"]) for r in csv.DictReader(f)}


if __name__ == "__main__":
    main()
