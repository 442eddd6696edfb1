"""Cohort batches on a local dask cluster: same answers as the plain API loop,
bad rows, nothing lost on interruption, resume, progress and clear errors.

The reference is the serial loop over :func:`nrm.prediction.predict` in
this process (real FMU through fmpy); the batch's numbers must equal it
exactly, since every worker runs the same FMU with the same search.
"""

import csv
import io
import os
import pty
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

import psutil
import pytest

from nrm.experiments.mvc import emulate_mvc, fit_mvc
from nrm.frontends import (
    batch, batch_cohort, batch_engine, batch_local, batch_remote, batch_rows,
)
from nrm.frontends.batch import (
    FIT_COLUMNS, RECORDING_COLUMNS, RESULT_COLUMNS, BatchRow, Progress, parse_reps,
    run_batch,
)
from nrm.frontends.cli import main
from nrm.limits import limit
from nrm.prediction import predict
from nrm.subject import Subject

from batch_support import (
    as_pairs, cohort, data_lines, nrm_command, read_results, serial, start, wait_for_rows,
    write,
)


@pytest.fixture(scope="module")
def client():
    """One two-process local cluster for the tests that do not test its start."""
    from dask.distributed import Client, LocalCluster
    with batch_local.fast_worker_start():
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=50,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


# --- the same answers ---------------------------------------------------------------

def test_two_process_local_cluster_gives_the_serial_results(tmp_path):
    rows = cohort(20, seed=1)
    path = write(rows, tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    summary = []
    result = run_batch(path, reps="9-10", workers=2, output=out, summary=summary)
    assert summary[0].workers == 2 and summary[0].computed == 40
    expected = serial(rows, (9, 10))
    assert {(r.id, r.reps): (r.closed_form_kg, r.simulated_kg) for r in result} == expected
    assert all(isinstance(r, BatchRow) and r.status == "ok" for r in result)
    # The file holds the same numbers exactly (repr round-trips), in cohort order.
    header, written = read_results(out)
    assert tuple(header) == RESULT_COLUMNS
    assert as_pairs(written) == expected
    assert [(r["id"], int(r["reps"])) for r in written] == [(r.id, r.reps) for r in result]


def test_methods_fill_only_their_column(client):
    rows = cohort(3, seed=2)
    closed = run_batch(rows, reps=10, method="closed-form", scheduler=client)
    simulated = run_batch(rows, reps=10, method="simulate", scheduler=client)
    expected = serial(rows, (10,))
    assert [(r.closed_form_kg, r.simulated_kg) for r in closed] == \
        [(expected[(r["id"], 10)][0], None) for r in rows]
    assert [(r.closed_form_kg, r.simulated_kg) for r in simulated] == \
        [(None, expected[(r["id"], 10)][1]) for r in rows]


# --- bad rows -------------------------------------------------------------------------

def test_bad_rows_are_reported_and_the_rest_completes(client, tmp_path):
    good = cohort(3, seed=3)
    person = Subject(M_max=119.82, T_fat=6.99, fit_min=0.58, T_s=0.11,
                     shoulder_height=0.68, body_mass=60.0)
    (tmp_path / "rec").mkdir()
    emulate_mvc(person, noise=1.0, seed=4).to_csv(tmp_path / "rec" / "p2.csv")
    (tmp_path / "rec" / "broken.csv").write_text("time_s,moment_Nm\n0.1,abc\n")
    columns = ["id", "M_max", "T_fat", "fit_min", "shoulder_height", "body_mass", "T_s",
               "T_rec", "mvc_csv"]
    base = {"M_max": 120.0, "T_fat": 7.0, "fit_min": 0.58, "shoulder_height": 0.68,
            "body_mass": 60.0, "T_s": 0.11}
    bad = [
        dict(base, id="no-mmax", M_max=""),
        dict(base, id="text", T_fat="seven"),
        dict(base, id="range", fit_min=1.5),
        dict(base, id="tall", shoulder_height=4.0),
        dict(base, id="dup"), dict(base, id="dup", M_max=130.0),
        dict(id="norec", shoulder_height=0.68, body_mass=60.0, mvc_csv="rec/missing.csv"),
        dict(id="broken", shoulder_height=0.68, body_mass=60.0, mvc_csv="rec/broken.csv"),
        dict(base, id="both", mvc_csv="rec/p2.csv"),
        dict(base, id="trec", T_rec=-1.0),
        dict(base, id="trec0", T_rec=0.0),
    ]
    fitted = dict(id="fitted", shoulder_height=0.68, body_mass=60.0, mvc_csv="rec/p2.csv")
    recover = dict(base, id="recover", T_rec=20.0)
    path = write(good[:2] + bad + [fitted, recover] + good[2:], tmp_path / "cohort.csv",
                 columns)
    out = tmp_path / "results.csv"
    result = {(r.id, r.reps): r for r in run_batch(path, reps="10,12", scheduler=client,
                                                   output=out)}
    assert len(result) == 2 * (len(good) + len(bad) - 1 + 2)      # "dup" is one id
    messages = {key[0]: r.message for key, r in result.items() if r.status == "error"}
    assert sorted(messages) == sorted({b["id"] for b in bad})
    assert "M_max is missing" in messages["no-mmax"]
    assert "T_fat = 'seven' is not a number" in messages["text"]
    assert "fit_min = 1.5 is out of range" in messages["range"]
    assert "shoulder_height = 4.0 m is out of range" in messages["tall"]
    assert "id 'dup' is not unique" in messages["dup"]
    dup = 2 + 2 + [b["id"] for b in bad].index("dup")   # header, good[:2], then bad
    assert f"cohort lines {dup}, {dup + 1} (the rows" in messages["dup"], messages["dup"]
    # Every row's own error names its line in the cohort file (header: line 1).
    lines = {r["id"]: n for n, r in enumerate(good[:2] + bad, start=2)}
    for ident, message in messages.items():
        if ident != "dup":
            assert message.startswith(f"cohort line {lines[ident]}: "), message
    assert "missing.csv cannot be read" in messages["norec"]
    assert "broken.csv" in messages["broken"] and "no rows of numbers" in messages["broken"]
    assert "not both" in messages["both"]
    # T_rec is checked against the table, as Subject's overrides are; the
    # column replaces Table 2's 10 T_fat, so the FMU's 0 (derive) is refused
    # with the column's name and the same range.
    assert limit("T_rec").allowed() == "0 or [0.01, 1e+06] s"
    for ident, shown in (("trec", "-1.0"), ("trec0", "0.0")):
        assert (f"T_rec = {shown} s is out of range; allowed: [0.01, 1e+06] s (an empty "
                f"cell: Table 2's 10 T_fat)" in messages[ident]), messages[ident]
        assert "overrides" not in messages[ident]
    for key, r in result.items():
        if r.status == "error":
            assert r.closed_form_kg is None and r.simulated_kg is None
            assert "\n" not in r.message
    # The good rows are the serial results.
    expected = serial(good, (10, 12))
    assert {k: (r.closed_form_kg, r.simulated_kg) for k, r in result.items()
            if k in expected} == expected
    # The recording was fitted (as fit_mvc does) and predicted from its fit.
    fit = fit_mvc(emulate_mvc(person, noise=1.0, seed=4))
    row = result[("fitted", 10)]
    assert row.status == "ok"
    assert (row.M_max_fit, row.T_s_fit, row.fit_min_fit, row.T_fat_fit) == fit.theta
    s = person.with_theta(*fit.theta)
    p = predict(s, 10)
    assert (row.closed_form_kg, row.simulated_kg) == (p.closed_form_kg, p.simulated_kg)
    # A row with a recording: reliable, its intervals and notes in their own columns.
    assert row.reliable is True and row.message == "" and row.notes == ""
    assert row.closed_form_lo_kg < row.closed_form_kg < row.closed_form_hi_kg
    assert row.simulated_lo_kg < row.simulated_kg < row.simulated_hi_kg
    assert all(r.reliable is None for k, r in result.items() if k[0] != "fitted")
    # T_rec overrides Table 2's 10 T_fat; recovery raises the simulated N-RM.
    quick = Subject(M_max=120.0, T_fat=7.0, fit_min=0.58, T_s=0.11, shoulder_height=0.68,
                    body_mass=60.0, overrides={"T_rec": 20.0})
    assert result[("recover", 10)].simulated_kg == predict(quick, 10).simulated_kg
    slow = Subject(M_max=120.0, T_fat=7.0, fit_min=0.58, T_s=0.11, shoulder_height=0.68,
                   body_mass=60.0)
    assert result[("recover", 10)].simulated_kg > predict(slow, 10).simulated_kg
    header, written = read_results(out)
    assert tuple(header) == RESULT_COLUMNS + FIT_COLUMNS + RECORDING_COLUMNS
    assert len(written) == len(result)
    assert {r["status"] for r in written} == {"ok", "error"}


def test_bad_cohort_files_are_value_errors(tmp_path):
    (tmp_path / "a.csv").write_text("id,M_max,T_fat,fit_min,shoulder_height\n1,2,3,0.5,0.6\n")
    with pytest.raises(ValueError, match="missing column.*body_mass"):
        run_batch(tmp_path / "a.csv", workers=0)
    (tmp_path / "b.csv").write_text(
        "id,M_max,T_fat,fit_min,shoulder_height,body_mass,Tfat\n")
    with pytest.raises(ValueError, match="unknown column.*Tfat"):
        run_batch(tmp_path / "b.csv", workers=0)
    with pytest.raises(ValueError, match="cannot be read"):
        run_batch(tmp_path / "none.csv", workers=0)
    with pytest.raises(ValueError, match="reps = '0-3' is out of range; allowed: whole"):
        run_batch(tmp_path / "a.csv", reps="0-3")
    with pytest.raises(ValueError, match="method"):
        run_batch([], method="fast")
    with pytest.raises(ValueError, match="workers"):
        run_batch([], workers=2, scheduler="tcp://127.0.0.1:1")


def test_limits_are_named_and_enforced(monkeypatch):
    assert parse_reps(10) == (10,)
    assert parse_reps("1-3,7") == (1, 2, 3, 7)
    assert parse_reps([12, 10, 10]) == (10, 12)
    with pytest.raises(ValueError, match=f"allowed: whole numbers in \\[1, {batch.MAX_REPS}\\]"):
        parse_reps(batch.MAX_REPS + 1)
    for bad in ("", "a", "5-3", 2.5, True, 0):
        with pytest.raises(ValueError, match="reps"):
            parse_reps(bad)
    monkeypatch.setattr(batch_cohort, "MAX_SUBJECTS", 3)
    with pytest.raises(ValueError, match="4 subjects; allowed: at most 3"):
        run_batch(cohort(4, seed=5), workers=0)
    monkeypatch.setattr(batch, "MAX_ROWS", 5)
    with pytest.raises(ValueError, match="= 6 rows; allowed: at most 5"):
        run_batch(cohort(3, seed=5), reps="1-2", workers=0)
    with pytest.raises(ValueError, match=f"workers = {batch.MAX_LOCAL_WORKERS + 1} is out"):
        run_batch([], workers=batch.MAX_LOCAL_WORKERS + 1)


def _worker_settings():
    import gc

    import dask
    return (dask.config.get("distributed.worker.profile.enabled"),
            dask.config.get("distributed.admin.tick.interval"),
            dask.config.get("distributed.worker.memory.monitor-interval"),
            gc.get_freeze_count() > 10_000)     # the worker's start-up objects frozen


def test_the_local_cluster_quiets_dasks_diagnostics_but_keeps_the_users_settings():
    """The local cluster's workers run without the 10 ms sampling profiler and
    the 20 ms tick (with them the batch's marginal throughput was about 18 %
    lower), also a worker restarted by its nanny, and with the objects of
    their start left out of the cyclic garbage collector's walks; its
    scheduler runs without work stealing. A setting the user made is kept."""
    import dask
    import distributed  # noqa: F401  (dask's distributed settings)

    before = dask.config.get("distributed.admin.tick.interval")
    engine = batch_engine.Dask(2, None, 5.0)
    try:
        settings = engine.client.run(_worker_settings)
        stealing = engine.client.run_on_scheduler(
            lambda dask_scheduler: "stealing" in dask_scheduler.extensions)
        # New worker processes, from the nannies; a generous timeout: this is
        # no test of the restart's speed, and a busy machine is slow at it.
        engine.client.restart(timeout=120)
        restarted = engine.client.run(_worker_settings)
    finally:
        engine.close()
    assert len(settings) == 2 and len(restarted) == 2
    assert set(settings.values()) == {(False, "1s", "1s", True)}
    assert set(restarted.values()) == {(False, "1s", "1s", True)}
    assert stealing is False
    # Outside the cluster's start, this process's settings are untouched.
    assert dask.config.get("distributed.admin.tick.interval") == before

    with dask.config.set({"distributed.admin.tick.interval": "50ms"}):
        engine = batch_engine.Dask(1, None, 5.0)
        try:
            settings = engine.client.run(_worker_settings)
        finally:
            engine.close()
    assert set(settings.values()) == {(False, "50ms", "1s", True)}


# --- nothing lost -----------------------------------------------------------------------

def test_resume_drops_a_partial_line_and_computes_only_the_missing(client, tmp_path):
    rows = cohort(12, seed=6)
    out = tmp_path / "results.csv"
    full = run_batch(rows, reps="9-10", scheduler=client, output=out)
    complete = out.read_bytes()
    # An interrupted run: header, 7 rows and half of the 8th.
    lines = complete.split(b"\n")
    out.write_bytes(b"\n".join(lines[:8]) + b"\n" + lines[8][:15])
    summary = []
    again = run_batch(rows, reps="9-10", scheduler=client, output=out, resume=True,
                      summary=summary)
    assert again == full
    assert (summary[0].computed, summary[0].resumed) == (24 - 7, 7)
    assert out.read_bytes() == complete
    # Nothing missing: nothing computed, file unchanged.
    summary.clear()
    assert run_batch(rows, reps="9-10", scheduler=client, output=out, resume=True,
                     summary=summary) == full
    assert summary[0].computed == 0 and out.read_bytes() == complete
    # More N on resume: only the new ones.
    summary.clear()
    more = run_batch(rows, reps="9-11", scheduler=client, output=out, resume=True,
                     summary=summary)
    assert summary[0].computed == 12 and len(more) == 36


def test_resume_with_other_options_is_refused(tmp_path, capsys):
    rows = cohort(3, seed=13)
    cohort_file = str(write(rows, tmp_path / "c.csv"))
    out = tmp_path / "r.csv"
    base = ["batch", cohort_file, "-o", str(out), "--workers", "0", "--method",
            "closed-form"]
    assert main(base + ["--reps", "1-12"]) == 0
    capsys.readouterr()
    complete = out.read_bytes()
    # All but the last row, as after an interruption.
    out.write_bytes(b"\n".join(complete.split(b"\n")[:36]) + b"\n")
    partial = out.read_bytes()
    # Fewer N: rows of N = 11, 12 would stay beside a 1-10 batch.
    assert main(base + ["--reps", "1-10", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot resume" in err
    assert "it has N = 11-12, which this batch (reps 1-10) does not ask for" in err
    # Another method: the file's rows have no simulated values.
    out.write_bytes(complete)
    assert main(["batch", cohort_file, "-o", str(out), "--workers", "0", "--reps", "1-12",
                 "--method", "both", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "computed with method closed-form, this batch asks for both" in err
    # Another cohort: ids the file has are not in it.
    other = str(write(cohort(3, seed=14), tmp_path / "other.csv"))
    assert main(["batch", other, "-o", str(out), "--workers", "0", "--reps", "1-12",
                 "--method", "closed-form", "--resume"]) == 2
    assert "ids not in this cohort" in capsys.readouterr().err
    assert out.read_bytes() == complete
    # The same options resume (and more N too: only they are computed).
    out.write_bytes(partial)
    assert main(base + ["--reps", "1-12", "--resume"]) == 0
    assert out.read_bytes() == complete
    assert main(base + ["--reps", "1-13", "--resume"]) == 0
    assert "3 computed, 36 from the earlier run" in capsys.readouterr().out


def test_an_interrupted_resume_leaves_only_complete_rows(tmp_path, monkeypatch):
    # In this process (workers=0), chunks of 2 rows, Ctrl-C in the 3rd chunk.
    rows = cohort(8, seed=11)
    out = tmp_path / "results.csv"
    full = run_batch(rows, reps=10, method="closed-form", workers=0, output=out)
    complete = out.read_bytes()
    lines = complete.split(b"\n")
    out.write_bytes(b"\n".join(lines[:3]) + b"\n" + lines[3][:9])   # 2 rows and a half
    monkeypatch.setattr(batch_engine, "MIN_CHUNK_ROWS", 2)
    monkeypatch.setattr(batch_engine, "CHUNKS_PER_WORKER", 100)
    monkeypatch.setitem(batch_engine.ROW_COST, "closed-form", 1.0)   # no larger chunks
    real, calls = batch_engine.compute_chunk, []

    def interrupted(*args):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args)
    monkeypatch.setattr(batch_engine, "compute_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_batch(rows, reps=10, method="closed-form", workers=0, output=out, resume=True)
    # The half line is gone; two chunks of two rows were appended whole.
    text = out.read_bytes()
    assert text.startswith(b"\n".join(lines[:3]) + b"\n") and text.endswith(b"\n")
    written, _ = batch_rows.read_results(out, RESULT_COLUMNS)     # every line a whole row
    assert len(written) == 2 + 4 and all(r.status == "ok" for r in written)
    monkeypatch.setattr(batch_engine, "compute_chunk", real)
    assert run_batch(rows, reps=10, method="closed-form", workers=0, output=out,
                     resume=True) == full
    assert out.read_bytes() == complete


def test_resume_refuses_another_header_and_output_is_not_overwritten(tmp_path, capsys):
    cohort_file = write(cohort(2, seed=7), tmp_path / "c.csv")
    out = tmp_path / "r.csv"
    out.write_text("id,reps,kg\nx,10,3\n")
    assert main(["batch", str(cohort_file), "-o", str(out), "--workers", "0",
                 "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot resume" in err and "header" in err
    assert main(["batch", str(cohort_file), "-o", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and "--resume" in err and "--force" in err
    assert out.read_text() == "id,reps,kg\nx,10,3\n"
    assert main(["batch", str(cohort_file), "-o", str(out), "--workers", "0", "--force",
                 "--method", "closed-form"]) == 0
    assert "wrote" in capsys.readouterr().out
    header, written = read_results(out)
    assert tuple(header) == RESULT_COLUMNS and len(written) == 2
    assert main(["batch", str(cohort_file), "-o", str(cohort_file), "--workers", "0"]) == 2
    assert "cohort file" in capsys.readouterr().err


def test_ctrl_c_before_any_row_says_so(tmp_path, monkeypatch, capsys):
    cohort_file = write(cohort(4, seed=12), tmp_path / "c.csv")
    out = tmp_path / "w.csv"

    def interrupted(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(batch_engine, "compute_chunk", interrupted)
    assert main(["batch", str(cohort_file), "-o", str(out), "--workers", "0",
                 "--method", "closed-form"]) == 2
    err = capsys.readouterr().err
    assert err == "nrm: interrupted; no row was finished\n", err
    assert "--resume" not in err


def test_a_ctrl_c_is_held_while_the_cluster_starts_and_a_third_goes_through():
    """The hold around the local cluster's start, in this process: two Ctrl-C
    wait for ``deliver()``, which raises the KeyboardInterrupt; a third goes
    through at once; an ignored SIGINT stays ignored."""
    def ctrl_c():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)                 # the handler runs in the main thread

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with batch_local.held_interrupt() as deliver:
            ctrl_c()
            ctrl_c()                     # held: no KeyboardInterrupt yet
            with pytest.raises(KeyboardInterrupt):
                deliver()
            deliver()                    # nothing held any more
        with pytest.raises(KeyboardInterrupt):
            with batch_local.held_interrupt():
                ctrl_c()
                ctrl_c()
                ctrl_c()                 # the third: at once
                pytest.fail("the third Ctrl-C was held")
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with batch_local.held_interrupt() as deliver:
            ctrl_c()
            deliver()                    # ignored, as before
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("how", ["Ctrl-C early", "Ctrl-C late", "SIGTERM"])
def test_a_signal_while_the_local_cluster_starts_is_one_clean_line(how, tmp_path):
    """A Ctrl-C in the terminal reaches the whole process group, also the fork
    server while it still imports its modules ("early": 0.05 s after it
    appears; "late": 0.3 s); SIGTERM reaches the command while the cluster
    starts (it needs no hold: the CLI's termination leaves no half-started
    cluster behind; this checks that it stays so). The command stops with its one line and exit code 2 (143):
    no traceback of the fork server's, no failure of a half-started cluster
    as the process exits (together some 57 lines before), no process left."""
    cohort_file = write(cohort(40, seed=16), tmp_path / "c.csv")
    proc = start(nrm_command("batch", str(cohort_file), "-o", str(tmp_path / "r.csv"),
                             "--workers", "2", "--method", "closed-form"),
                 start_new_session=True)
    try:
        me = psutil.Process(proc.pid)
        deadline = time.monotonic() + 60
        server = None
        while server is None and time.monotonic() < deadline and proc.poll() is None:
            for child in me.children(recursive=True):
                try:
                    if "forkserver" in " ".join(child.cmdline()):
                        server = child
                        break
                except psutil.Error:
                    pass
            time.sleep(0.005)
        assert server is not None, "the fork server never started"
        time.sleep(0.05 if how == "Ctrl-C early" else 0.3)
        if how == "SIGTERM":
            os.kill(proc.pid, signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)      # as a terminal's Ctrl-C does
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = err.decode()
    if how == "SIGTERM":
        assert proc.returncode == 143, err
        assert err == "nrm: terminated; no row was finished\n", err
    else:
        assert proc.returncode == 2, err
        assert err == "nrm: interrupted; no row was finished\n", err
    assert "Traceback" not in err and "Exception ignored" not in err, err
    _, alive = psutil.wait_procs([server], timeout=20)
    assert all(p.status() == psutil.STATUS_ZOMBIE for p in alive if p.is_running())


def _script_output(tmp_path, body):
    """Run a script of ``body`` (its main block, indented) in a fresh
    interpreter, after ``run_batch`` and one subject ``ROWS`` (Table 1's
    person 2) are defined; its stdout, stripped. The script must succeed."""
    script = tmp_path / "script.py"
    script.write_text(
        "import dask, multiprocessing, signal\n"
        "from nrm.frontends.batch import run_batch\n"
        "ROWS = [dict(id='a', M_max=119.82, T_fat=6.99, fit_min=0.58, shoulder_height=0.68,"
        " body_mass=60.0)]\n"
        "def handler():\n"
        "    return signal.getsignal(signal.SIGINT) is signal.default_int_handler\n"
        "if __name__ == '__main__':\n" + body)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout.strip()


@pytest.fixture(scope="module")
def two_batches_in_a_script(tmp_path_factory):
    """One fresh interpreter for the two tests below (its start and its
    local cluster's are the cost of each): a first batch inside a
    ``dask.config.set`` block (dask.distributed first imported there), a
    second batch after it, then a process of the fork server. Its stdout's
    lines: ``same <kg>``, ``default handler <bool>``."""
    out = _script_output(tmp_path_factory.mktemp("script"), (
        "    with dask.config.set({'distributed.admin.tick.interval': '50ms'}):\n"
        "        first = run_batch(ROWS, reps=10, method='closed-form', workers=1)\n"
        "    second = run_batch(ROWS, reps=10, method='closed-form', workers=1)\n"
        "    assert first == second and first[0].status == 'ok', (first, second)\n"
        "    print('same', first[0].closed_form_kg)\n"
        "    with multiprocessing.get_context('forkserver').Pool(1) as pool:\n"
        "        print('default handler', pool.apply(handler))\n"))
    return out.splitlines()


def test_processes_of_the_fork_server_after_a_batch_take_ctrl_c_as_usual(
        two_batches_in_a_script):
    """The fork server is the process's, not only the batch's: after a batch,
    a process another library (or the user) forks from it has Python's
    default SIGINT handler, not the ignored one the fork server started
    with."""
    out = two_batches_in_a_script
    assert len(out) == 2 and out[1] == "default handler True", out


def test_a_dask_config_block_around_the_first_batch_does_not_break_the_next(
        two_batches_in_a_script):
    """dask drops the settings of a module first imported inside a
    ``with dask.config.set(...)`` block as the block ends; the batch imports
    dask.distributed on first use, and the second batch of such a script
    failed with KeyError: 'distributed'."""
    out = two_batches_in_a_script
    assert len(out) == 2 and out[0].startswith("same 38.73"), out


@pytest.mark.parametrize("how", ["Ctrl-C", "SIGTERM", "SIGKILL"])
@pytest.mark.usefixtures("python_fmu_kind")     # long enough a batch to interrupt it
def test_interrupted_batch_resumes_with_no_row_lost_or_duplicated(how, tmp_path):
    rows = cohort(80, seed=8)
    cohort_file = write(rows, tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    total = 80 * 3
    # Its own process group, as a shell gives a command: Ctrl-C reaches the
    # whole group (the command and its workers).
    # The command's temporary folder, short: the fork server's socket is made
    # there (an AF_UNIX path has at most 107 bytes; under pytest-xdist a
    # tmp_path is one folder deeper and the command said "path too long").
    scratch = tempfile.mkdtemp(prefix="nrm-")
    env = dict(os.environ, TMPDIR=str(scratch))
    proc = start(nrm_command("batch", cohort_file, "-o", out, "--reps", "1-3",
                             "--workers", "2"), env=env, start_new_session=True)
    try:
        wait_for_rows(out, 1, proc)
        family = psutil.Process(proc.pid).children(recursive=True)
        assert proc.poll() is None, "the batch ended before it could be interrupted"
        if how == "Ctrl-C":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, getattr(signal, how))
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = err.decode()
    if how == "Ctrl-C":
        assert proc.returncode == 2
        assert err == f"nrm: interrupted; the finished rows are in {out}; continue with --resume\n"
    elif how == "SIGTERM":
        assert proc.returncode == 143, err
        assert err == f"nrm: terminated; the finished rows are in {out}; continue with --resume\n"
    else:
        assert proc.returncode == -signal.SIGKILL
        # multiprocessing's resource tracker cleans up after the killed
        # command without a "leaked semaphore objects" warning.
        assert "leaked" not in err and "resource_tracker" not in err, err
    # The worker processes go with the command; so do their FMU copies and
    # extractions, unless the command was killed outright.
    _, alive = psutil.wait_procs(family, timeout=20)
    assert not alive, f"left behind: {alive}"
    if how != "SIGKILL":
        assert set(os.listdir(scratch)) <= {"dask-scratch-space"}
    partial = data_lines(out)
    assert 0 < partial < total
    assert out.read_bytes().endswith(b"\n")
    before = as_pairs(read_results(out)[1])
    done = subprocess.run(nrm_command("batch", cohort_file, "-o", out, "--reps", "1-3",
                                      "--workers", "2", "--resume"),
                          capture_output=True, text=True, timeout=300,
                          env=dict(env, TMPDIR=str(tmp_path)))
    assert done.returncode == 0, done.stderr
    assert f"{total - partial} computed, {partial} from the earlier run" in done.stdout
    after = as_pairs(read_results(out)[1])          # asserts no duplicates
    assert set(after) == {(r["id"], n) for r in rows for n in (1, 2, 3)}
    assert all(after[k] == v for k, v in before.items())
    # Spot check against the plain API loop.
    sample = rows[::23]
    assert {k: v for k, v in after.items() if k[0] in {r["id"] for r in sample}} == \
        serial(sample, (1, 2, 3))
    shutil.rmtree(scratch, ignore_errors=True)


# --- errors and the terminal ---------------------------------------------------------------

def test_a_dead_scheduler_address_is_a_clear_error_within_the_timeout(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]         # nothing listens there once closed
    cohort_file = write(cohort(2, seed=9), tmp_path / "c.csv")
    out = tmp_path / "r.csv"
    t0 = time.monotonic()
    proc = subprocess.run(nrm_command("batch", cohort_file, "-o", out, "--scheduler",
                                      f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "30"),
                          capture_output=True, text=True, timeout=90)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1, proc.stderr
    # Nothing listens: the connection is refused, which is said at once, not
    # after the 30 s timeout. The command's start counts too: it took up to
    # 9 s on a loaded machine.
    assert f"no dask scheduler at tcp://127.0.0.1:{port}: the connection is refused" \
        in proc.stderr
    assert elapsed < 30 - 10, elapsed
    assert not out.exists()


def test_an_unreachable_host_is_said_in_the_systems_words_at_once(tmp_path):
    """A connection the system refuses at once for another reason than a closed
    port (the broadcast address: no route, or not permitted) is said as the
    system says it: no repr of dask's connector, no timeout that did not pass."""
    cohort_file = write(cohort(2, seed=9), tmp_path / "c.csv")
    proc = subprocess.run(nrm_command("batch", cohort_file, "-o", tmp_path / "r.csv",
                                      "--scheduler", "tcp://255.255.255.255:8786",
                                      "--scheduler-timeout", "30"),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("error: nrm batch: cannot reach 255.255.255.255:8786: "), \
        proc.stderr
    assert "object at 0x" not in proc.stderr and "within" not in proc.stderr, proc.stderr
    assert not (tmp_path / "r.csv").exists()


def test_a_silent_server_is_a_clear_error_within_the_timeout(tmp_path):
    # A socket that accepts connections (the kernel's backlog) and never answers.
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        cohort_file = write(cohort(2, seed=9), tmp_path / "c.csv")
        # A timeout of 1 s. It counts from the connection (seen in the listening socket's
        # backlog), not from the interpreter's start, which took 9 s on a
        # loaded machine.
        proc = subprocess.Popen(nrm_command("batch", cohort_file, "-o", tmp_path / "r.csv",
                                            "--scheduler", address, "--scheduler-timeout", "1"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            connected = None
            while connected is None and proc.poll() is None:
                if select.select([silent], [], [], 0.005)[0]:
                    connected = time.monotonic()
            _, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert connected is not None, f"the command never connected: {stderr}"
        elapsed = time.monotonic() - connected
    assert proc.returncode == 2
    assert stderr.count("\n") == 1, stderr
    assert f"no dask scheduler answers at {address} within 1 s" in stderr
    assert "does not answer" in stderr and "dashboard port" in stderr
    # It waited the timeout (less the few ms between its clock's start and
    # the connection), and not much longer.
    assert 1 - 0.1 <= elapsed < 1 + 5, elapsed
    assert not (tmp_path / "r.csv").exists()


def test_scheduler_addresses_that_cannot_work_are_named(tmp_path, capsys):
    cohort_file = str(write(cohort(2, seed=9), tmp_path / "c.csv"))
    out = str(tmp_path / "r.csv")

    def error(address, timeout="30"):
        assert main(["batch", cohort_file, "-o", out, "--scheduler", address,
                     "--scheduler-timeout", timeout]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        return err

    missing = str(tmp_path / "nosuch.json")
    assert f"scheduler file {missing} not found" in error(missing)
    assert "port is missing or out of range" in error("tcp://127.0.0.1:99999")
    assert "PORT in 1-65535" in error("127.0.0.1:0")
    # A refused connection fails at once, not after the 30 s timeout.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]        # nothing listens there once closed
    t0 = time.monotonic()
    assert "the connection is refused" in error(f"tcp://127.0.0.1:{port}")
    assert time.monotonic() - t0 < 25       # (dask's import included, slow on a busy machine)
    # A server that answers in another protocol (HTTP, as a dashboard does).
    http = socket.socket()
    http.bind(("127.0.0.1", 0))
    http.listen()

    def answer():
        conn, _ = http.accept()
        with conn:
            conn.recv(1024)
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
    server = threading.Thread(target=answer, daemon=True)
    server.start()
    try:
        err = error(f"tcp://127.0.0.1:{http.getsockname()[1]}")
    finally:
        http.close()
    assert "does not speak the dask protocol (is it the dashboard port?)" in err
    assert "MemoryError" not in err
    # A URL of another scheme (a dashboard's http://) is named at once.
    assert "http:// is not a dask scheduler's address" in error("http://127.0.0.1:8787")
    assert not os.path.exists(out)


def test_an_unknown_scheduler_host_is_named_as_such(monkeypatch, tmp_path, capsys):
    """A host name that does not resolve fails at once; the message says so
    instead of "no scheduler answers within the timeout". (The resolver is
    replaced: a name lookup on a machine without DNS may itself take long.)"""
    import socket as socket_module

    def no_such_host(address, timeout):
        raise OSError("Timed out trying to connect to tcp://nosuchhost.invalid:8786 after "
                      "3 s: [Errno -2] Name or service not known")
    monkeypatch.setattr(batch_remote, "_probe", no_such_host)
    cohort_file = str(write(cohort(2, seed=9), tmp_path / "c.csv"))
    assert main(["batch", cohort_file, "-o", str(tmp_path / "r.csv"), "--scheduler",
                 "tcp://nosuchhost.invalid:8786", "--scheduler-timeout", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "the host of tcp://nosuchhost.invalid:8786 could not be resolved" in err, err
    assert "within 3 s (" not in err.split("could not be resolved")[0]
    assert batch_remote.unknown_host(socket_module.gaierror(-2, "Name or service not known"))
    assert not batch_remote.unknown_host(ConnectionRefusedError("connection refused"))


def test_a_script_without_the_main_guard_gets_one_clear_error(tmp_path):
    # The worker processes import the script again; unguarded, it would start
    # a cluster in each of them (hundreds of lines of tracebacks).
    script = tmp_path / "script.py"
    script.write_text("from nrm.frontends.batch import run_batch\n"
                      "run_batch([dict(id='a', M_max=100, T_fat=10, fit_min=0.5, "
                      "shoulder_height=0.65, body_mass=70)], workers=2, "
                      "method='closed-form')\n")
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 1
    assert "RuntimeError: the local cluster's worker processes failed to start" in done.stderr
    assert "if __name__ == \"__main__\":" in done.stderr
    assert done.stderr.count("\n") < 20, done.stderr


def test_a_script_read_from_standard_input_runs_a_local_cluster(tmp_path):
    """``python -`` with the __main__ guard: the workers have no file to
    import again (its __file__ is "<stdin>"), which is no reason to refuse
    the batch; the script's __file__ is back afterwards."""
    script = ("import sys\n"
              "from nrm.frontends.batch import run_batch\n"
              "if __name__ == '__main__':\n"
              "    rows = run_batch([dict(id='a', M_max=100, T_fat=10, fit_min=0.5,"
              " shoulder_height=0.65, body_mass=70)], workers=1, method='closed-form')\n"
              "    print(rows[0].status, sys.modules['__main__'].__file__)\n")
    done = subprocess.run([sys.executable, "-"], input=script, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "ok <stdin>"


def test_progress_shows_the_cluster_start_on_a_terminal(tmp_path, monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    err = Tty()
    monkeypatch.setattr("sys.stderr", err)
    run_batch(cohort(2, seed=15), reps=10, method="closed-form", workers=2, progress=True)
    text = err.getvalue()
    assert text.index("nrm batch: starting 2 workers\u2026") < text.index("2/2 rows"), text
    assert text.endswith("\n")


def test_progress_bar_only_on_a_terminal(tmp_path):
    class Tty:
        def __init__(self, tty):
            self.text, self.tty = "", tty

        def isatty(self):
            return self.tty

        def write(self, s):
            self.text += s

        def flush(self):
            pass

    # The rate counts from the first chunk: a slow first one (the workers'
    # start, the FMU's first load) does not drag the estimate down.
    fresh = Tty(True)
    bar = Progress(200, stream=fresh, interval=0.0)
    t0 = bar.start
    bar.update(50, now=t0 + 10.0)             # the first chunk after 10 s
    bar.update(50, now=t0 + 12.0)             # the next 50 rows in 2 s: 25 rows/s
    assert fresh.text.endswith("100/200 rows, 25.0 rows/s, 00:04 left"), fresh.text
    bar.close()

    # Error rows of the cohort, written at once, count as done but not in the
    # rate (they made the first reading some 10,000 rows/s).
    errors = Tty(True)
    bar = Progress(200, stream=errors, interval=0.0)
    t0 = bar.start
    bar.update(12, now=t0 + 0.001, computed=False)
    assert errors.text.endswith("12/200 rows, 0.0 rows/s, ? left"), errors.text
    bar.update(38, now=t0 + 2.0)              # the first chunk: 38 rows in 2 s
    assert errors.text.endswith("50/200 rows, 19.0 rows/s, 00:07 left"), errors.text
    bar.close()

    shown, hidden = Tty(True), Tty(False)
    for stream in (shown, hidden):
        bar = Progress(200, stream=stream, interval=0.0)
        bar.start -= 10.0                     # 10 s ago
        bar.update(50)
        bar.close()
    assert hidden.text == ""
    # 50 rows in 10 s: 5 rows/s, 150 left take 30 s.
    assert "50/200 rows" in shown.text and "5.0 rows/s" in shown.text
    assert "00:30 left" in shown.text and shown.text.endswith("\n")

    # The command on a terminal shows it on stderr; through a pipe it is quiet.
    cohort_file = write(cohort(30, seed=10), tmp_path / "c.csv")
    master, slave = pty.openpty()
    proc = subprocess.Popen(nrm_command("batch", cohort_file, "-o", tmp_path / "a.csv",
                                        "--workers", "0"),
                            stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    seen = b""
    while True:
        ready, _, _ = select.select([master], [], [], 60)
        if not ready:
            break
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
    proc.wait(timeout=60)
    os.close(master)
    assert proc.returncode == 0
    assert b"30/30 rows" in seen and b"rows/s" in seen and b"left" in seen
    quiet = subprocess.run(nrm_command("batch", cohort_file, "-o", tmp_path / "b.csv",
                                       "--workers", "0"), capture_output=True, timeout=60)
    assert quiet.returncode == 0 and quiet.stderr == b""
    with open(tmp_path / "a.csv") as a, open(tmp_path / "b.csv") as b:
        assert list(csv.reader(a)) == list(csv.reader(b))


def test_resume_of_an_earlier_versions_results_says_so(tmp_path):
    """A results file written before the recording columns existed: one
    line saying it is an earlier nrm's, naming the missing columns."""
    from nrm.frontends.batch_rows import (
        FIT_COLUMNS, RECORDING_COLUMNS, RESULT_COLUMNS, read_results,
    )
    out = tmp_path / "old.csv"
    old = RESULT_COLUMNS + FIT_COLUMNS
    out.write_text(",".join(old) + "\n" + ",".join(["p1", "10"] + [""] * (len(old) - 2)) + "\n")
    with pytest.raises(ValueError, match=r"written by an earlier nrm, without the columns "
                                         + RECORDING_COLUMNS[0]) as e:
        read_results(out, old + RECORDING_COLUMNS)
    assert "\n" not in str(e.value)
