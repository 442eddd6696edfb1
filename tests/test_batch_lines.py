"""Where a batch's rows are checked and written: on the workers.

A cohort row that gives theta is checked on the worker that computes it,
and the worker makes the rows' lines of the results file; the client
writes them as they come and, at the end, puts the chunks' lines in
cohort order without formatting a row again where the chunks allow it.
None of this may change a row, a message or a byte of the results file:
a batch on 2 local workers must give exactly what the in-process batch
(``workers=0``) gives, and the file must be the rows' own lines.
"""

import csv
import io
import random

import pytest

from batch_support import cohort, write
from nrm.frontends.batch import run_batch
from nrm.frontends.batch_rows import lines_of, result_columns

#: Rows whose cells the table refuses, each with what its message must say.
BAD = [({"M_max": "nan"}, "M_max = nan"), ({"fit_min": "1.5"}, "fit_min = 1.5"),
       ({"T_fat": "seven"}, "is not a number"), ({"body_mass": ""}, "body_mass is missing")]


def _cohort_with_errors(tmp_path, duplicate):
    """60 subjects with the BAD rows spread among them (and, with
    ``duplicate``, one id twice: an error the client finds itself)."""
    rows = cohort(60, seed=31)
    for k, (cells, _) in enumerate(BAD):
        rows[7 + 13 * k].update(cells)
    if duplicate:
        rows[41]["id"] = rows[28]["id"]
    return write(rows, tmp_path / "cohort.csv"), rows


@pytest.mark.parametrize("duplicate", [False, True], ids=["row-errors", "and-a-duplicate-id"])
def test_two_workers_give_the_in_process_rows_and_file(tmp_path, duplicate):
    path, rows = _cohort_with_errors(tmp_path, duplicate)
    here = run_batch(path, reps=(1, 3), workers=0, output=tmp_path / "serial.csv")
    there = run_batch(path, reps=(1, 3), workers=2, output=tmp_path / "cluster.csv")
    assert there == here
    serial_bytes = (tmp_path / "serial.csv").read_bytes()
    assert (tmp_path / "cluster.csv").read_bytes() == serial_bytes
    # The file is the returned rows' own lines, in cohort order then N.
    columns = result_columns(False)
    assert serial_bytes.decode() == ",".join(columns) + "\n" + lines_of(here, columns)
    errors = {r.id: r.message for r in here if r.status == "error"}
    for k, (_, said) in enumerate(BAD):
        assert said in errors[rows[7 + 13 * k]["id"]]
    if duplicate:
        assert "is not unique" in errors[rows[28]["id"]]
    assert sum(r.status == "ok" for r in here) == 2 * (60 - len(BAD) - 2 * duplicate)


def test_the_chunks_lines_are_put_in_cohort_order_or_not_used(tmp_path):
    """The end's rewrite takes the lines the chunks were written with, in the
    cohort order of their first rows, only when they hold exactly the rows
    in that order; otherwise it formats the rows again."""
    from nrm.frontends import batch

    path, _ = _cohort_with_errors(tmp_path, duplicate=False)
    rows = run_batch(path, reps=(1, 2), workers=0)
    columns = result_columns(False)
    items = batch.load_cohort(path)[0]
    chunks = [rows[i:i + 14] for i in range(0, len(rows), 14)]    # 7 subjects each
    blocks = [(chunk, lines_of(chunk, columns)) for chunk in chunks]
    random.Random(5).shuffle(blocks)                              # as they arrived
    assert batch._sorted_text(blocks, items, rows) == lines_of(rows, columns)
    # A block whose rows are spread over the cohort cannot be placed whole.
    spread = [rows[0], rows[-1]]
    rest = [(chunk, lines_of(chunk, columns)) for chunk in [rows[1:-1]]]
    assert batch._sorted_text(rest + [(spread, lines_of(spread, columns))], items,
                              rows) is None
    # Rows missing from the blocks, or in another order within one, neither.
    assert batch._sorted_text(blocks[1:], items, rows) is None
    swapped = [(rows[1::-1] + rows[2:], lines_of(rows, columns))]
    assert batch._sorted_text(swapped, items, rows) is None
    assert batch._sorted_text([], items, rows) is None
    # The lines parse back to the rows' cells.
    parsed = list(csv.reader(io.StringIO(lines_of(rows, columns))))
    assert [(c[0], int(c[1])) for c in parsed] == [(r.id, r.reps) for r in rows]


def test_a_dropped_block_or_a_partial_join_is_not_used(tmp_path):
    from nrm.frontends import batch

    path, _ = _cohort_with_errors(tmp_path, duplicate=False)
    rows = run_batch(path, reps=(1,), method="closed-form", workers=0)
    columns = result_columns(False)
    items = batch.load_cohort(path)[0]
    blocks = [(rows[i:i + 9], lines_of(rows[i:i + 9], columns)) for i in range(0, 60, 9)]
    assert batch._sorted_text(blocks, items, rows) == lines_of(rows, columns)
    assert batch._sorted_text(blocks[:-1], items, rows) is None      # the last one missing
    assert batch._sorted_text(blocks, items, rows[:-1]) is None      # a row more than asked


@pytest.mark.parametrize("workers", [0, 2])
def test_the_recording_options_note_is_on_every_row_of_a_recording(tmp_path, workers):
    """The note naming the recording options leads the notes of every row of a
    subject with a recording (fitted, unreadable, or failing), and of no
    other row, in-process and on the workers alike."""
    from nrm.experiments.mvc import emulate_mvc
    from nrm.subject import Subject

    person = Subject(M_max=119.82, T_fat=6.99, fit_min=0.58, T_s=0.11,
                     shoulder_height=0.68, body_mass=60.0)
    emulate_mvc(person, noise=1.0, seed=4).to_csv(tmp_path / "p.csv")
    (tmp_path / "flat.csv").write_text("time_s,moment_Nm\n0,1\n0.01,1\n0.02,1\n")
    rows = [dict(id="fitted", mvc_csv="p.csv"), dict(id="gone", mvc_csv="missing.csv"),
            dict(id="flat", mvc_csv="flat.csv"),
            dict(id="plain", M_max=120.0, T_fat=7.0, fit_min=0.58, T_s=0.11)]
    for r in rows:
        r.update(shoulder_height=0.68, body_mass=60.0)
    path = write(rows, tmp_path / "cohort.csv",
                 ["id", "M_max", "T_fat", "fit_min", "T_s", "shoulder_height", "body_mass",
                  "mvc_csv"])
    out = run_batch(path, reps=(1, 2), method="closed-form", workers=workers,
                    output=tmp_path / "results.csv", recording_options={"contraction": 1})
    by_id = {}
    for r in out:
        by_id.setdefault(r.id, []).append(r)
    assert [r.status for r in by_id["fitted"]] == ["ok", "ok"]
    assert [r.status for r in by_id["gone"] + by_id["flat"]] == ["error"] * 4
    for ident in ("fitted", "gone", "flat"):
        assert all(r.notes.startswith("recording options: contraction=1")
                   for r in by_id[ident]), by_id[ident]
    assert all("recording options" not in r.notes for r in by_id["plain"])
    assert (tmp_path / "results.csv").read_text().count("recording options: contraction=1") \
        == 6


def test_a_cohort_of_bad_rows_needs_no_fmu_and_no_worker(tmp_path):
    """When no row can be computed the rows are checked at once: their error
    rows, with no FMU read and no cluster started."""
    rows = cohort(3, seed=32)
    for r, cells in zip(rows, BAD):
        r.update(cells[0])
    path = write(rows, tmp_path / "cohort.csv")
    summary = []
    out = run_batch(path, reps=10, workers=2, fmu=tmp_path / "no-such.fmu", summary=summary,
                    output=tmp_path / "results.csv")
    assert [r.status for r in out] == ["error"] * 3
    assert [said in r.message for r, (_, said) in zip(out, BAD)] == [True] * 3
    assert summary[0].workers == 0
    assert (tmp_path / "results.csv").read_text().count("\n") == 4


def _refused_on_one_worker(preload, cohort_path, folder):
    """The RuntimeError's text of a batch (``results.csv`` in ``folder``) on a
    cluster of one worker started with the dask preload text ``preload``."""
    from dask.distributed import Client, LocalCluster

    from nrm.frontends import batch_local

    script = folder / "worker_preload.py"
    script.write_text(preload)
    with batch_local.fast_worker_start():
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=50,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               preload=[str(script)])
    with cluster, Client(cluster) as client:
        with pytest.raises(RuntimeError) as caught:
            run_batch(cohort_path, reps=1, method="closed-form", scheduler=client,
                      output=folder / "results.csv")
    return str(caught.value)


PRELOAD = """
import nrm.frontends.batch_work as work

def dask_setup(worker):
    {patch}
"""


@pytest.mark.parametrize("patch, shown", [
    ("work.worker_version = lambda: __import__('nrm').__version__", "batch protocol 1"),
    ("work.PROTOCOL = work.PROTOCOL + 1", "batch protocol 5")],
    ids=["an-older-build", "another-protocol"])
def test_workers_of_another_batch_protocol_are_refused_before_any_chunk(tmp_path, patch,
                                                                         shown):
    """A worker whose nrm has the same version but sends or reads a chunk in
    another form would fail every row: the batch refuses its cluster at once."""
    import nrm
    from nrm.frontends.batch_work import PROTOCOL

    assert PROTOCOL == 4
    path = write(cohort(4, seed=33), tmp_path / "cohort.csv")
    said = _refused_on_one_worker(PRELOAD.format(patch=patch), path, tmp_path)
    assert f"have nrm {nrm.__version__} ({shown})" in said, said
    assert f"this is nrm {nrm.__version__} (batch protocol 4); another build of the same " \
        "version, whose batch tasks differ: install this nrm there" in said, said
    assert said.startswith("the workers tcp://127.0.0.1:"), said
    assert not (tmp_path / "results.csv").exists()


OLDER_TASKS = """
import nrm.frontends.batch_work as work


def compute_packed(blob, method, sha, data, scratch=None):     # an older build's form
    raise AssertionError("not reached: the arguments do not fit")


def dask_setup(worker):
    work.compute_packed = compute_packed
"""


@pytest.mark.parametrize("form", ["older", "newer"])
def test_a_worker_of_another_build_during_the_batch_stops_it_rows_kept(tmp_path, form):
    """A worker that joined after the check (here: one that answers the check
    as this build but takes its tasks in another form) fails no subject: the
    batch stops with one message, and nothing is written as a row's error."""
    path = write(cohort(6, seed=34), tmp_path / "cohort.csv")
    said = _refused_on_one_worker(
        OLDER_TASKS if form == "older" else
        PRELOAD.format(patch="work.PROTOCOL = work.PROTOCOL + 1; work.worker_version = "
                       "lambda: (__import__('nrm').__version__, work.PROTOCOL - 1)"),
        path, tmp_path)
    out = tmp_path / "results.csv"
    assert said.startswith("a worker of another build of nrm joined the dask cluster "
                           "during the batch ("), said
    assert "continue with --resume" in said and "\n" not in said
    assert out.read_text().count("\n") == 1           # the header; no row became an error


SWALLOWED = """
import gc, os, signal, sys
from nrm.frontends import batch_rows
from nrm.frontends.batch import run_batch

armed = []


def swallow(phase, info):        # as dask's GC diagnosis: its exceptions are ignored
    if phase == "start" and armed:
        armed.clear()
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):    # the handler runs here, its KeyboardInterrupt is lost
            pass


append = batch_rows.ResultWriter.append


def first_then_collect(self, rows, text=None):
    append(self, rows, text)
    if not hasattr(first_then_collect, "done"):
        first_then_collect.done = True
        armed.append(1)
        gc.collect()             # in the main thread, like a collection there
        print("swallowed", not armed, flush=True)


if __name__ == "__main__":
    gc.callbacks.append(swallow)
    batch_rows.ResultWriter.append = first_then_collect
    try:
        run_batch(sys.argv[1], reps=(1, 2, 3), method="simulate", workers=2,
                  output=sys.argv[2])
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        sys.exit(3)
    print("completed", flush=True)
"""


def test_a_ctrl_c_whose_exception_was_swallowed_still_stops_the_batch(tmp_path):
    """A Ctrl-C landing in code that ignores exceptions (a local scheduler's
    garbage-collection callback in the command's main thread) stops the
    batch at the next chunk, instead of being lost."""
    import subprocess
    import sys

    from batch_support import REPO, data_lines

    script = tmp_path / "swallowed.py"
    script.write_text(SWALLOWED)
    path = write(cohort(300, seed=35), tmp_path / "cohort.csv")
    out = tmp_path / "results.csv"
    run = subprocess.run([sys.executable, str(script), str(path), str(out)], cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert "swallowed True" in run.stdout, run.stdout + run.stderr
    assert run.returncode == 3 and "interrupted" in run.stdout, run.stdout + run.stderr
    assert 0 < data_lines(out) < 900
