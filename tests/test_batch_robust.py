"""Batch robustness: a signal inside an FMU call stops the batch, a refused
resume leaves a foreign file alone, a failing cluster stops the batch
instead of writing permanent error rows, huge N ranges are refused at once,
the final rewrite keeps links and modes, a complete resume still sorts.

Real FMU through fmpy, real subprocesses and a real dask cluster.
"""

import os
import signal
import stat
import subprocess
import threading
import time

import pytest

from nrm.frontends import batch_engine, batch_local, batch_work
from nrm.frontends.batch import FAILED_PREFIX, RESULT_COLUMNS, parse_reps, run_batch
from nrm.frontends.cli import main

from batch_support import (
    as_pairs, cohort, data_lines, nrm_command, read_results, serial, start, wait_for_rows,
    write,
)


# --- 1. a SIGTERM inside an FMU call (workers=0) --------------------------------------

@pytest.mark.parametrize("how", ["SIGTERM", "Ctrl-C"])
def test_a_signal_in_process_stops_the_batch_and_resume_completes(how, tmp_path):
    # 150 subjects x 20 N: after the first chunk some 0.8 s of simulations
    # are left for the signal to land in (50 left about 0.2 s: too little
    # margin on a busy machine).
    rows = cohort(150, seed=21)
    cohort_file = write(rows, tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    total = 150 * 20
    args = ("batch", cohort_file, "-o", out, "--reps", "1-20", "--workers", "0",
            "--method", "simulate")
    proc = start(nrm_command(*args))
    try:
        wait_for_rows(out, 1, proc)
        assert proc.poll() is None, "the batch ended before it could be interrupted"
        os.kill(proc.pid, signal.SIGTERM if how == "SIGTERM" else signal.SIGINT)
        sent = time.monotonic()
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
    err = err.decode()
    if how == "SIGTERM":
        assert proc.returncode == 143, err
        assert err == f"nrm: terminated; the finished rows are in {out}; continue with --resume\n"
    else:
        assert proc.returncode == 2, err
        assert err == f"nrm: interrupted; the finished rows are in {out}; continue with --resume\n"
    assert took < 10, f"the batch went on for {took:.1f} s after the signal"
    partial = data_lines(out)
    assert 0 < partial < total
    _, written = read_results(out)
    assert all(r["status"] == "ok" for r in written), \
        [r["message"] for r in written if r["status"] != "ok"][:3]
    done = subprocess.run(nrm_command(*args, "--resume"), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    _, after = read_results(out)
    pairs = as_pairs(after)                       # asserts no duplicates
    assert set(pairs) == {(r["id"], n) for r in rows for n in range(1, 21)}
    assert all(r["status"] == "ok" for r in after)
    sample = rows[::50]                           # three subjects
    assert {k: v for k, v in pairs.items() if k[0] in {r["id"] for r in sample}} == \
        serial(sample, range(1, 21), method="simulate")


@pytest.mark.parametrize("how", ["SIGTERM", "Ctrl-C"])
@pytest.mark.usefixtures("python_fmu_kind")     # it patches the Python slave's doStep
def test_a_signal_landing_inside_an_fmu_call_is_no_error_row(how, tmp_path, capsys,
                                                              monkeypatch):
    # Deterministic: the signal is sent from inside the FMU's own doStep (the
    # real slave, run by fmpy through pythonfmu), once rows are on disk, so
    # its handler's exception is raised in the FMU call and comes back as an
    # FmuError, as a signal from outside does most of the time.
    import hashlib
    import sys

    from nrm.fmi.cache import fmu_path

    rows = cohort(40, seed=32)
    cohort_file = write(rows, tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    data = fmu_path().read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    batch_work._session_of(sha, data)            # the batch's session, so the slave is loaded
    # The FMU's modules are private to its build (_nrm_fmu_<hash>.<name>):
    # patch the slave class of every build loaded in this process.
    slaves = [m.LumbarExtensor for n, m in list(sys.modules.items())
              if n.startswith("_nrm_fmu_") and n.endswith(".nrm_lumbar_extensor")]
    assert slaves
    reals, sent = [slave.do_step for slave in slaves], []

    def patched(real):
        def do_step(self, *args, **kwargs):
            if not sent and data_lines(out) > 0:
                sent.append(1)
                os.kill(os.getpid(), signal.SIGTERM if how == "SIGTERM" else signal.SIGINT)
            return real(self, *args, **kwargs)
        return do_step
    for slave, real in zip(slaves, reals):
        monkeypatch.setattr(slave, "do_step", patched(real))
    args = ["batch", str(cohort_file), "-o", str(out), "--reps", "1-3", "--workers", "0",
            "--method", "simulate"]
    try:
        code = main(args)
        assert sent, "the signal was not sent"
        err = capsys.readouterr().err
        assert code == (143 if how == "SIGTERM" else 2), err
        partial = data_lines(out)
        assert 0 < partial < 120
        _, written = read_results(out)
        assert all(r["status"] == "ok" for r in written), written[-1]
        for slave, real in zip(slaves, reals):
            monkeypatch.setattr(slave, "do_step", real)
        assert main(args + ["--resume"]) == 0, capsys.readouterr().err
    finally:
        session = batch_work._sessions.pop(sha, None)
        if session is not None:
            session.close()
    _, after = read_results(out)
    assert len(as_pairs(after)) == 120 and all(r["status"] == "ok" for r in after)


# --- 2. a refused resume leaves the file alone ------------------------------------------

def test_a_refused_resume_leaves_a_foreign_file_byte_identical(tmp_path, capsys):
    cohort_file = write(cohort(2, seed=22), tmp_path / "c.csv")
    out = tmp_path / "notes.csv"
    foreign = b"name,value\nalpha,1\nbeta,2"          # no final newline
    out.write_bytes(foreign)
    assert main(["batch", str(cohort_file), "-o", str(out), "--workers", "0", "--method",
                 "closed-form", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot resume" in err
    assert out.read_bytes() == foreign
    # One line, no newline at all, not our header: also left alone.
    out.write_bytes(b"name,value")
    with pytest.raises(ValueError, match="cannot resume"):
        run_batch(cohort_file, method="closed-form", workers=0, output=out, resume=True)
    assert out.read_bytes() == b"name,value"


def test_resume_still_drops_our_own_partial_line(tmp_path):
    rows = cohort(3, seed=23)
    out = tmp_path / "r.csv"
    full = run_batch(rows, reps=10, method="closed-form", workers=0, output=out)
    complete = out.read_bytes()
    lines = complete.split(b"\n")
    out.write_bytes(b"\n".join(lines[:2]) + b"\n" + lines[2][:7])
    assert run_batch(rows, reps=10, method="closed-form", workers=0, output=out,
                     resume=True) == full
    assert out.read_bytes() == complete
    out.write_bytes(complete[:10])                 # stopped inside the header
    assert run_batch(rows, reps=10, method="closed-form", workers=0, output=out,
                     resume=True) == full
    assert out.read_bytes() == complete


# --- 3. the cluster's failures are not the subject's -----------------------------------

@pytest.mark.usefixtures("python_fmu_kind")     # a chunk lasts long enough to be killed in
def test_a_killed_worker_stops_the_batch_and_resume_recomputes(tmp_path, monkeypatch):
    import dask
    from dask.distributed import Client, LocalCluster

    # 15 subjects of one chunk each: after the first, 14 chunks of the Python
    # FMU's simulations are left for the kill to land in, and few to resume.
    rows = cohort(15, seed=24)
    total = 15 * 20
    out = tmp_path / "results.csv"
    monkeypatch.setattr(batch_engine, "MAX_CHUNK_ROWS", 20)    # one subject (20 rows) a chunk
    # No retries: the first death of a worker fails its task with KilledWorker.
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with batch_local.fast_worker_start():
            cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=50,
                                   scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        client = Client(cluster)
        try:
            pid = next(iter(client.run(os.getpid).values()))
            failure = []

            def go():
                try:
                    run_batch(rows, reps="1-20", method="simulate", scheduler=client,
                              output=out)
                except BaseException as e:
                    failure.append(e)
            t = threading.Thread(target=go)
            t.start()
            end = time.monotonic() + 120
            while data_lines(out) < 1 and time.monotonic() < end and t.is_alive():
                time.sleep(0.01)
            assert t.is_alive(), f"the batch ended before the kill: {failure}"
            os.kill(pid, signal.SIGKILL)
            t.join(120)
            assert not t.is_alive()
        finally:
            client.close()
            cluster.close()
    assert failure and isinstance(failure[0], RuntimeError), failure
    text = str(failure[0])
    assert "KilledWorker" in text and "resume" in text
    partial = data_lines(out)
    assert 0 < partial < total
    _, written = read_results(out)
    assert all(r["status"] == "ok" for r in written)
    summary = []
    result = run_batch(rows, reps="1-20", method="simulate", workers=0, output=out,
                       resume=True, summary=summary)
    assert summary[0].computed == total - partial
    assert len(result) == total and all(r.status == "ok" for r in result)


def test_resume_recomputes_rows_an_older_run_marked_as_failed(tmp_path):
    rows = cohort(4, seed=25)
    out = tmp_path / "r.csv"
    full = run_batch(rows, reps=10, method="closed-form", workers=0, output=out)
    complete = out.read_bytes()
    # An older run's infrastructure failure written as a row of subject 2.
    lines = complete.decode().split("\n")
    lines[2] = f"{rows[1]['id']},10,,,error,{FAILED_PREFIX} KilledWorker: lost"
    out.write_text("\n".join(lines))
    summary = []
    assert run_batch(rows, reps=10, method="closed-form", workers=0, output=out,
                     resume=True, summary=summary) == full
    assert summary[0].computed == 1
    assert out.read_bytes() == complete
    # A subject's own error row stays (not recomputed).
    bad = [dict(rows[0], M_max=-5.0)] + rows[1:]
    wrong = run_batch(bad, reps=10, method="closed-form", workers=0, output=out, force=True)
    summary.clear()
    assert run_batch(bad, reps=10, method="closed-form", workers=0, output=out, resume=True,
                     summary=summary) == wrong
    assert summary[0].computed == 0 and wrong[0].status == "error"


# --- 4. a huge N range ------------------------------------------------------------------

def test_a_huge_reps_range_is_refused_at_once(tmp_path):
    cohort_file = write(cohort(2, seed=26), tmp_path / "c.csv")
    started = time.monotonic()
    done = subprocess.run(nrm_command("batch", cohort_file, "-o", tmp_path / "r.csv",
                                      "--reps", "1-1000000000", "--workers", "0"),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "out of range" in done.stderr
    assert time.monotonic() - started < 30
    for reps in ("1-1000000000", range(1, 10 ** 12), "5,1-999999999999"):
        with pytest.raises(ValueError, match="out of range"):
            parse_reps(reps)
    assert parse_reps("1-3,2-4,4") == (1, 2, 3, 4)


# --- 5. the final rewrite and the output check -----------------------------------------

def test_a_symlinked_output_stays_a_link_and_keeps_its_mode(tmp_path, capsys):
    rows = cohort(5, seed=27)
    cohort_file = write(rows, tmp_path / "c.csv")
    real = tmp_path / "store" / "results.csv"
    real.parent.mkdir()
    link = tmp_path / "results.csv"
    expected = run_batch(rows, reps="9-10", method="closed-form", workers=0, output=real)
    complete = real.read_bytes()
    lines = complete.split(b"\n")
    real.write_bytes(b"\n".join([lines[0]] + lines[5:1:-1]) + b"\n")   # shuffled, partial
    os.chmod(real, 0o640)
    link.symlink_to(real)
    assert main(["batch", str(cohort_file), "-o", str(link), "--workers", "0", "--method",
                 "closed-form", "--reps", "9-10", "--resume"]) == 0, capsys.readouterr().err
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_bytes() == complete
    assert stat.S_IMODE(real.stat().st_mode) == 0o640
    assert sorted(os.listdir(real.parent)) == ["results.csv"]      # no temporary left
    assert run_batch(rows, reps="9-10", method="closed-form", workers=0, output=link,
                     resume=True) == expected


def test_output_equal_to_an_input_is_refused_before_any_work(tmp_path, capsys):
    rows = cohort(3, seed=28)
    cohort_file = write(rows, tmp_path / "c.csv")
    before = cohort_file.read_bytes()
    env = dict(os.environ, NRM_FMU=str(tmp_path / "absent.fmu"))   # no FMU is read
    for other in (cohort_file, tmp_path / "alias.csv"):
        if other.name == "alias.csv":
            other.symlink_to(cohort_file)
        done = subprocess.run(nrm_command("batch", cohort_file, "-o", other, "--resume"),
                              capture_output=True, text=True, timeout=60, env=env)
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert "cohort" in done.stderr
        assert cohort_file.read_bytes() == before
    # An mvc_csv recording of the cohort is an input too.
    rec = tmp_path / "rec.csv"
    rec.write_text("time_s,moment_Nm\n0,0\n")
    with_rec = tmp_path / "with_rec.csv"
    with_rec.write_text("id,M_max,T_fat,fit_min,shoulder_height,body_mass,mvc_csv\n"
                        "a,,,,0.65,70,rec.csv\n")
    assert main(["batch", str(with_rec), "-o", str(rec), "--workers", "0", "--force"]) == 2
    err = capsys.readouterr().err
    assert "mvc_csv" in err and err.count("\n") == 1
    assert rec.read_text() == "time_s,moment_Nm\n0,0\n"



def test_a_row_of_too_many_cells_names_no_recording_for_the_output_check(tmp_path, capsys,
                                                                       monkeypatch):
    """A row of too many cells is an error row, its recording never read: the
    cell that falls under mvc_csv (here a decimal comma before it) is no
    input, so -o may have its name."""
    (tmp_path / "c.csv").write_text("id,shoulder_height,body_mass,mvc_csv,M_max,T_fat,fit_min\n"
                                    "x,0,65,r.csv,,,,\n" "y,0.65,70,,120,7,0.58\n")
    monkeypatch.chdir(tmp_path)
    assert main(["batch", "c.csv", "-o", "r.csv", "--workers", "0", "--reps", "1",
                 "--method", "closed-form"]) == 0, capsys.readouterr().err
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert [line.split(",")[:5] for line in lines[1:]] == [
        ["x", "1", "", "", "error"], ["y", "1", lines[2].split(",")[2], "", "ok"]]
    assert "8 cells for 7 columns" in lines[1]

def test_an_output_that_is_no_regular_file_is_refused_before_any_work(tmp_path):
    # A named pipe: without the check the batch would block opening it (no
    # reader), then replace it by a regular file.
    cohort_file = write(cohort(2, seed=29), tmp_path / "c.csv")
    pipe = tmp_path / "pipe.csv"
    os.mkfifo(pipe)
    done = subprocess.run(nrm_command("batch", cohort_file, "-o", pipe, "--force",
                                      "--workers", "0", "--method", "closed-form"),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "not a regular file" in done.stderr
    assert stat.S_ISFIFO(os.lstat(pipe).st_mode)


# --- 6. a complete resume still sorts --------------------------------------------------

def test_a_resume_with_every_row_present_sorts_and_compacts_the_file(tmp_path):
    rows = cohort(4, seed=30)
    out = tmp_path / "r.csv"
    full = run_batch(rows, reps="9-10", method="closed-form", workers=0, output=out)
    complete = out.read_bytes()
    lines = complete.rstrip(b"\n").split(b"\n")
    # Every row there, out of order, one twice.
    out.write_bytes(b"\n".join([lines[0]] + lines[:0:-1] + [lines[3]]) + b"\n")
    summary = []
    assert run_batch(rows, reps="9-10", method="closed-form", workers=0, output=out,
                     resume=True, summary=summary) == full
    assert summary[0].computed == 0
    assert out.read_bytes() == complete
    header, written = read_results(out)
    assert tuple(header) == RESULT_COLUMNS and len(written) == 8


# --- minor: an existing cluster's workers free their FMU sessions ---------------------

def test_an_external_workers_fmu_extraction_is_removed_after_the_batch(tmp_path):
    import json
    import sys

    from dask.distributed import Client

    def dask_cmd(*args):
        return [sys.executable, "-m", "dask", *args]

    sched_file = tmp_path / "scheduler.json"
    worker_tmp = tmp_path / "worker-tmp"
    worker_tmp.mkdir()
    procs = [subprocess.Popen(dask_cmd("scheduler", "--host", "127.0.0.1", "--port", "0",
                                       "--no-dashboard", "--scheduler-file", str(sched_file)),
                              cwd=tmp_path, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        end = time.monotonic() + 60
        address = None
        while address is None and time.monotonic() < end:
            try:
                address = json.loads(sched_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        assert address, "dask scheduler did not start"
        procs.append(subprocess.Popen(
            dask_cmd("worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                     "--local-directory", str(tmp_path / "dask-local")),
            cwd=tmp_path, env=dict(os.environ, TMPDIR=str(worker_tmp)),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=60)
        rows = cohort(3, seed=31)
        result = run_batch(rows, reps=10, method="simulate", scheduler=address,
                           output=tmp_path / "r.csv")
        assert all(r.status == "ok" for r in result)
        assert procs[1].poll() is None                 # the worker lives on ...
        assert os.listdir(worker_tmp) == []            # ... without the FMU's extraction
    finally:
        for p in procs[::-1]:
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_lost_scheduler_stops_the_batch_with_no_error_rows(tmp_path):
    from dask.distributed import Client, LocalCluster

    rows = cohort(80, seed=33)
    out = tmp_path / "results.csv"
    with batch_local.fast_worker_start():
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=50,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
    client = Client(cluster)
    failure = []

    def go():
        try:
            run_batch(rows, reps="1-5", method="simulate", scheduler=client, output=out)
        except BaseException as e:
            failure.append(e)
    t = threading.Thread(target=go)
    try:
        t.start()
        end = time.monotonic() + 120
        while data_lines(out) < 1 and time.monotonic() < end and t.is_alive():
            time.sleep(0.01)
        assert t.is_alive(), f"the batch ended before the scheduler went: {failure}"
        cluster.close()                     # scheduler and worker gone
        t.join(120)
        assert not t.is_alive()
    finally:
        client.close()
        cluster.close()
    assert failure, "the batch did not stop"
    assert isinstance(failure[0], (RuntimeError, OSError)), repr(failure[0])
    assert "resume" in str(failure[0])
    _, written = read_results(out)
    assert 0 < len(written) < 400 and all(r["status"] == "ok" for r in written)


def test_the_default_sheet_given_on_resume_is_the_same_recording_options(tmp_path):
    """``sheet=1`` names the first sheet, the default: a resume with it of a
    run without it is no change of options; another sheet is refused."""
    from nrm.experiments.mvc import emulate_mvc
    from nrm.subject import Subject

    person = Subject(M_max=119.82, T_fat=6.99, fit_min=0.58, T_s=0.11,
                     shoulder_height=0.68, body_mass=60.0)
    emulate_mvc(person, noise=1.0, seed=4).to_csv(tmp_path / "p.csv")
    rows = [dict(id="fitted", M_max="", T_fat="", fit_min="", shoulder_height=0.68,
                 body_mass=60.0, mvc_csv="p.csv")]
    path = write(rows, tmp_path / "cohort.csv",
                 ["id", "M_max", "T_fat", "fit_min", "shoulder_height", "body_mass",
                  "mvc_csv"])
    out = tmp_path / "results.csv"
    run_batch(path, reps="1", method="closed-form", workers=0, output=out)
    again = run_batch(path, reps="1-2", method="closed-form", workers=0, output=out,
                      resume=True, recording_options={"sheet": "1"})
    assert [r.status for r in again] == ["ok", "ok"], again
    with pytest.raises(ValueError, match="recording options: sheet=2"):
        run_batch(path, reps="1-3", method="closed-form", workers=0, output=out,
                  resume=True, recording_options={"sheet": "2"})


def test_a_cohort_of_recordings_needs_no_theta_columns(tmp_path):
    """With mvc_csv, M_max, T_fat and fit_min come from the recordings: the
    cohort may leave their columns out; a row without a recording then says
    that M_max is missing."""
    from nrm.experiments.mvc import emulate_mvc
    from nrm.subject import Subject

    person = Subject(M_max=119.82, T_fat=6.99, fit_min=0.58, T_s=0.11,
                     shoulder_height=0.68, body_mass=60.0)
    emulate_mvc(person, noise=1.0, seed=4).to_csv(tmp_path / "p.csv")
    rows = [dict(id="fitted", shoulder_height=0.68, body_mass=60.0, mvc_csv="p.csv"),
            dict(id="none", shoulder_height=0.68, body_mass=60.0, mvc_csv="")]
    path = write(rows, tmp_path / "cohort.csv",
                 ["id", "shoulder_height", "body_mass", "mvc_csv"])
    out = {r.id: r for r in run_batch(path, reps="1", method="closed-form", workers=0)}
    assert out["fitted"].status == "ok" and out["fitted"].closed_form_kg > 0, out["fitted"]
    assert out["none"].status == "error" and "M_max is missing" in out["none"].message, \
        out["none"]
