"""The batch on an existing dask cluster: ``dask scheduler`` and ``dask worker``
started here as subprocesses, as a user would start them.

The workers are started with no usable FMU (``NRM_FMU`` names a missing
file, an empty cache) and in another folder: the batch must send them the
FMU and the recordings itself. One worker has two threads, so the
per-process lock around each subject is exercised; killing a worker in the
middle of a batch must cost nothing but time.
"""

import json
import os
import select
import signal
import subprocess
import sys
import time

import pytest

from nrm.experiments.mvc import emulate_mvc, fit_mvc
from nrm.prediction import predict
from nrm.subject import Subject

from batch_support import (
    as_pairs, cohort, nrm_command, read_results, serial, start, wait_for_rows, write,
)

dask_distributed = pytest.importorskip("dask.distributed")


def _dask(*args):
    return [sys.executable, "-m", "dask", *args]


def _scheduler(folder):
    sched_file = folder / "scheduler.json"
    proc = subprocess.Popen(_dask("scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--no-dashboard", "--scheduler-file", str(sched_file)),
                            cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 60
    while time.monotonic() < end:
        if sched_file.exists():
            try:
                return proc, sched_file, json.loads(sched_file.read_text())["address"]
            except (ValueError, KeyError):
                pass
        if proc.poll() is not None:
            raise AssertionError("dask scheduler did not start")
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("dask scheduler wrote no scheduler file in 60 s")


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two workers (one and two threads), without an FMU of
    their own. Yields (scheduler file, address, client, {address: process})."""
    folder = tmp_path_factory.mktemp("dask")
    elsewhere = tmp_path_factory.mktemp("worker-cwd")
    sched, sched_file, address = _scheduler(folder)
    env = dict(os.environ, NRM_FMU=str(elsewhere / "no-such.fmu"),
               NRM_CACHE_DIR=str(elsewhere / "empty-cache"))
    env.pop("NRM_FMU_DIR", None)
    workers = [subprocess.Popen(_dask("worker", address, "--nthreads", str(n), "--no-nanny",
                                      "--no-dashboard", "--death-timeout", "60"),
                                cwd=elsewhere, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL) for n in (1, 2)]
    client = None
    try:
        client = dask_distributed.Client(address, timeout=30)
        client.wait_for_workers(2, timeout=60)
        pids = client.run(os.getpid)
        by_pid = {w.pid: w for w in workers}
        yield sched_file, address, client, {a: by_pid[p] for a, p in pids.items()}
    finally:
        if client is not None:
            client.close()
        # The workers first, while their scheduler can still take their goodbye:
        # stopped together, a worker waited out its reconnection (10 s).
        _stop(workers)
        _stop([sched])


def test_external_scheduler_and_workers_give_the_serial_results(cluster, tmp_path):
    sched_file, address, _, _ = cluster
    rows = cohort(20, seed=21)
    person = Subject(M_max=96.84, T_fat=2.39, fit_min=0.38, T_s=0.11, shoulder_height=0.63,
                     body_mass=70.0)
    (tmp_path / "rec").mkdir()
    emulate_mvc(person, noise=1.5, seed=2).to_csv(tmp_path / "rec" / "p7.csv")
    columns = list(rows[0]) + ["mvc_csv"]
    recorded = {"id": "rec7", "shoulder_height": 0.63, "body_mass": 70.0,
                "mvc_csv": "rec/p7.csv"}
    cohort_file = write(rows + [recorded], tmp_path / "cohort.csv", columns)
    out = tmp_path / "results.csv"
    done = subprocess.run(nrm_command("batch", cohort_file, "-o", out, "--scheduler", address),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"2 workers at {address}" in done.stdout
    header, written = read_results(out)
    from nrm.frontends.batch import FIT_COLUMNS, RECORDING_COLUMNS
    assert header[-10:] == list(FIT_COLUMNS + RECORDING_COLUMNS)
    assert {r["status"] for r in written} == {"ok"}
    # The recording's row carries its reliability and intervals; the others none.
    rec_row = next(r for r in written if r["id"] == "rec7")
    assert rec_row["reliable"] in ("True", "False") and float(rec_row["closed_form_lo_kg"]) \
        < float(rec_row["closed_form_kg"]) < float(rec_row["closed_form_hi_kg"])
    assert all(r["reliable"] == "" for r in written if r["id"] != "rec7")
    pairs = as_pairs(written)
    fitted = pairs.pop(("rec7", 10))
    assert pairs == serial(rows, (10,))
    fit = fit_mvc(emulate_mvc(person, noise=1.5, seed=2))
    p = predict(person.with_theta(*fit.theta), 10, mvc_duration=20.0)
    assert fitted == (p.closed_form_kg, p.simulated_kg)
    # The scheduler file works as the address too (the API this time).
    from nrm.frontends.batch import run_batch
    again = run_batch(rows[:4], reps=10, scheduler=sched_file)
    assert [(r.closed_form_kg, r.simulated_kg) for r in again] == \
        [pairs[(r["id"], 10)] for r in rows[:4]]


@pytest.mark.parametrize("kind", ["python", "native"])
def test_both_fmu_kinds_on_the_cluster(cluster, kind, tmp_path, request):
    """--fmu-kind picks the FMU whose bytes the workers get (NRM_FMU, the
    Python test build, is not used for --fmu-kind native)."""
    if kind == "native":
        request.getfixturevalue("native_dir")
    _, address, _, _ = cluster
    rows = cohort(6, seed=24)
    cohort_file = write(rows, tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    done = subprocess.run(nrm_command("batch", cohort_file, "-o", out, "--scheduler", address,
                                      "--method", "simulate", "--fmu-kind", kind),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    got, ref = as_pairs(read_results(out)[1]), serial(rows, (10,), method="simulate")
    assert got.keys() == ref.keys()
    for key, (_, simulated) in ref.items():
        assert got[key][1] == pytest.approx(simulated, abs=1e-6)


@pytest.fixture(scope="module")
def lone_scheduler(tmp_path_factory):
    """A scheduler started without workers, for the three tests below, in
    file order (conftest.SHARED_IN_ORDER): the first needs it without
    workers, the second starts and stops its own, the last kills it.
    Yields (process, scheduler file, address)."""
    sched, sched_file, address = _scheduler(tmp_path_factory.mktemp("lone"))
    try:
        yield sched, sched_file, address
    finally:
        _stop([sched])


def test_a_scheduler_without_workers_is_a_clear_error(lone_scheduler, tmp_path):
    _, _, address = lone_scheduler
    cohort_file = write(cohort(2, seed=22), tmp_path / "c.csv")
    done = subprocess.run(nrm_command("batch", cohort_file, "-o", tmp_path / "r.csv",
                                      "--scheduler", address, "--scheduler-timeout", "1"),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1
    assert f"the dask scheduler at {address} has no workers after 1 s" in done.stderr


@pytest.mark.usefixtures("python_fmu_kind")     # chunks long enough to be killed in
def test_a_killed_worker_has_its_chunk_rerun_and_no_row_is_lost(cluster, tmp_path):
    # Last in this file: it leaves the cluster with one worker.
    _, address, client, workers = cluster
    rows = cohort(100, seed=23)
    cohort_file = write(rows, tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    proc = start(nrm_command("batch", cohort_file, "-o", out, "--reps", "1-3",
                             "--scheduler", address))
    try:
        wait_for_rows(out, 1, proc)
        victim = None
        end = time.monotonic() + 30
        while victim is None and time.monotonic() < end and proc.poll() is None:
            busy = {w: keys for w, keys in client.processing().items()
                    if any("nrm-batch" in str(k) for k in keys)}
            victim = next(iter(busy), None)
        assert victim is not None and proc.poll() is None, \
            "no worker was computing a chunk while the batch ran"
        workers[victim].send_signal(signal.SIGKILL)
        workers[victim].wait(timeout=10)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "300 rows (300 ok, 0 error)" in stdout.decode()
    pairs = as_pairs(read_results(out)[1])          # no duplicates
    assert set(pairs) == {(r["id"], n) for r in rows for n in (1, 2, 3)}
    sample = rows[::17]
    assert {k: v for k, v in pairs.items() if k[0] in {r["id"] for r in sample}} == \
        serial(sample, (1, 2, 3))


def _worker(address, cwd):
    return subprocess.Popen(_dask("worker", address, "--nthreads", "1", "--no-nanny",
                                  "--no-dashboard", "--death-timeout", "60"),
                            cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _registered(address, count=1):
    """Wait until the scheduler at ``address`` has ``count`` workers (a
    worker's start on a busy machine can outlast a batch's 1 s timeout)."""
    with dask_distributed.Client(address, timeout=30) as client:
        client.wait_for_workers(count, timeout=60)


@pytest.mark.usefixtures("python_fmu_kind")     # chunks long enough to kill the worker in
def test_no_workers_left_is_said_once_and_the_batch_waits_for_one(lone_scheduler, tmp_path):
    _, _, address = lone_scheduler
    procs = []
    try:
        procs.append(_worker(address, tmp_path))
        _registered(address)
        rows = cohort(60, seed=24)
        cohort_file = write(rows, tmp_path / "cohort.csv")
        out = tmp_path / "results.csv"
        proc = start(nrm_command("batch", cohort_file, "-o", out, "--reps", "1-3",
                                 "--scheduler", address, "--scheduler-timeout", "1"))
        procs.append(proc)
        wait_for_rows(out, 1, proc)
        assert proc.poll() is None, "the batch ended before its worker could be killed"
        procs[0].kill()
        procs[0].wait(timeout=10)
        ready, _, _ = select.select([proc.stderr], [], [], 60)
        assert ready, "nothing said about the missing workers"
        line = proc.stderr.readline().decode()
        assert line == ("nrm batch: no workers for 1 s; waiting \u2014 start a worker, or "
                        "Ctrl-C and --resume later\n")
        assert proc.poll() is None                  # still waiting, rows kept
        procs.append(_worker(address, tmp_path))    # a new worker finishes the batch
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, stderr
        assert stderr == b""
        assert "180 rows (180 ok, 0 error)" in stdout.decode()
        assert set(as_pairs(read_results(out)[1])) == {(r["id"], n) for r in rows
                                                       for n in (1, 2, 3)}
    finally:
        _stop(procs[::-1])


def test_a_killed_scheduler_is_one_whole_line_and_the_rows_are_kept(lone_scheduler, tmp_path):
    """The scheduler of an existing cluster killed mid-batch: one line on
    stderr (not distributed's logged tracebacks of the client's reconnection
    attempts), not cut, exit 2; every row written is an ok row. Last of
    the lone scheduler's tests: it kills it."""
    sched, sched_file, address = lone_scheduler
    procs = []
    try:
        procs.append(_worker(address, tmp_path))
        rows = cohort(80, seed=25)
        cohort_file = write(rows, tmp_path / "cohort.csv")
        out = tmp_path / "results.csv"
        proc = start(nrm_command("batch", cohort_file, "-o", out, "--reps", "1-5",
                                 "--method", "simulate", "--scheduler", sched_file))
        procs.append(proc)
        wait_for_rows(out, 1, proc)
        assert proc.poll() is None, "the batch ended before its scheduler could be killed"
        sched.send_signal(signal.SIGKILL)
        sched.wait(timeout=10)
        _, stderr = proc.communicate(timeout=300)
        text = stderr.decode()
        assert proc.returncode == 2, text
        assert text.count("\n") == 1 and text.endswith("\n"), text
        assert text.startswith("error: nrm batch: "), text
        assert text.endswith("the finished rows are kept: continue with --resume\n"), text
        assert "..." not in text, text
        written = read_results(out)[1]
        assert 0 < len(written) < 400 and all(r["status"] == "ok" for r in written)
    finally:
        _stop(procs[::-1])


def test_the_client_logs_are_quiet_only_during_the_batch(cluster, tmp_path):
    """The batch silences distributed's client loggers while it runs and puts
    their levels back after it; one the user set to DEBUG stays DEBUG."""
    import logging

    from nrm.frontends.batch import run_batch

    _, address, _, _ = cluster
    client_log, comm_log = logging.getLogger("distributed.client"), \
        logging.getLogger("distributed.comm")
    before = client_log.level
    comm_log.setLevel(logging.DEBUG)
    seen = []

    def reader(path):                 # called on the client while the batch runs
        seen.append((client_log.level, comm_log.level))
        raise OSError("not read in this test")      # an error row; the batch goes on
    try:
        rows = [dict(r, mvc_csv="x.csv", M_max="", T_fat="", fit_min="", T_s="")
                for r in cohort(2, seed=26)]
        run_batch(rows, reps=1, method="closed-form", scheduler=address,
                  output=tmp_path / "r.csv", recording_reader=reader)
    finally:
        after = client_log.level, comm_log.level
        comm_log.setLevel(logging.NOTSET)
    assert seen and set(seen) == {(logging.CRITICAL, logging.DEBUG)}
    assert after == (before, logging.DEBUG)
