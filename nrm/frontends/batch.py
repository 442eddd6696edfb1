"""Cohort batches: the N-RM of many subjects on a dask.distributed cluster.

:func:`run_batch` predicts the N-RM of every subject of a cohort (a CSV
file, or a list of dicts or :class:`~nrm.subject.Subject`) for one or more
N, by the closed form (eq. 21), the iterative simulation through the FMU,
or both, exactly as :func:`nrm.prediction.predict` does for one subject.

Engine
------
By default the batch starts a local dask cluster of worker *processes*,
one thread each, as many as the machine has cores (``workers`` overrides),
and stops it at the end. With ``scheduler`` (``tcp://HOST:PORT`` or a
dask scheduler file) the same batch runs on an existing cluster started
with ``dask scheduler`` and ``dask worker``; its workers need ``nrm`` (the
same version) installed, but neither the FMU nor the cohort's files: the
client sends the LumbarExtensor FMU's bytes with every chunk (about 170
kB) and reads the MVC recordings itself. Each worker process writes the
FMU to a temporary folder once, extracts and instantiates it once and
reuses that instance (``fmi2Reset`` / saved FMU states) for every subject
it computes; a worker with more than one thread computes one subject at a
time (a per-process lock around each subject). The local cluster starts
with dask's fine-grained diagnostics coarsened
(:data:`nrm.frontends.batch_local.LOCAL_CLUSTER_CONFIG`).

Chunks: the pending rows (one per subject and N) are cut into chunks of
whole subjects of about ``ceil(rows / (8 * workers))`` rows, at least 20
and at most 500 for rows of the Python FMU's cost (six times as many for
the native FMU's, :data:`~nrm.frontends.batch_engine.ROW_COST`), so that
each worker gets about eight chunks (load balance, progress) and each chunk
holds at least about 0.1 s of work against the few milliseconds dask spends
per task. Each worker's first chunk is a quarter of that (the first rows
come early), and the last ones shrink to the rows left over ``2 workers``
(the workers end together). A chunk goes to its worker as one pickled blob
and its rows come back as one (dask would otherwise walk every subject of
the task's arguments). At most ``2 workers + 2`` chunks are in flight, so a
huge cohort's recordings are not all held in memory at once. A chunk whose
worker dies is rerun elsewhere by dask; a chunk that fails otherwise (or
whose workers keep dying) is rerun subject by subject, so that one
poisonous subject costs only its own rows.

Nothing lost
------------
With ``output``, finished rows are appended as each chunk arrives: one
``write`` of the chunk's complete lines (made on the worker), then
``fsync``. An interrupted batch (Ctrl-C, SIGTERM, SIGKILL) is continued
with ``resume=True``: a trailing partial line is dropped, rows are keyed
by ``(id, reps)`` and only the missing ones are computed. When every row
of the batch is in the file, it is rewritten once (atomically, temporary
file and rename) in cohort order, from the lines already written where
they are in that order chunk by chunk.

In a script
-----------
Call :func:`run_batch` under ``if __name__ == "__main__":``: the local
cluster's worker processes import the script's main module again, and an
unguarded call would start a cluster in each of them (it is refused with a
RuntimeError saying so).

Parts
-----
This module runs a batch; its parts live beside it: the cohort
(:mod:`~nrm.frontends.batch_cohort`), the result rows, their file and the
resume (:mod:`~nrm.frontends.batch_rows`), the work on a worker
(:mod:`~nrm.frontends.batch_work`), the engines
(:mod:`~nrm.frontends.batch_engine`) on a local cluster
(:mod:`~nrm.frontends.batch_local`) or an existing one
(:mod:`~nrm.frontends.batch_remote`), and the progress bar
(:mod:`~nrm.frontends.batch_progress`).
"""

import contextlib
import gc
import operator
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

from nrm.frontends.batch_cohort import (  # the batch's API, re-exported
    COHORT_COLUMNS, MAX_REPS, MAX_SUBJECTS, OPTIONAL_COLUMNS, TABLE1_RANGES, THETA_COLUMNS,
    UNITS, checked, load_cohort, parse_reps, random_cohort, read_recording, write_cohort,
)
from nrm.frontends.batch_engine import (
    CHUNKS_PER_WORKER, MAX_CHUNK_ROWS, MIN_CHUNK_ROWS, Dask, Serial, chunk_rows, chunks_of,
    default_workers, first_chunk_rows,
)
from nrm.frontends.batch_local import LOCAL_CLUSTER_CONFIG, MAX_LOCAL_WORKERS
from nrm.frontends.batch_progress import Progress
from nrm.frontends.batch_remote import SCHEDULER_TIMEOUT
from nrm.frontends.batch_rows import (
    FAILED_PREFIX, FIT_COLUMNS, MAX_MESSAGE, RECORDING_COLUMNS, RESULT_COLUMNS, BatchRow,
    ResultWriter, check_resume, error_rows, lines_of, options_note, read_results, result_columns,
    rewrite_sorted, same_file,
)
from nrm.frontends.batch_work import noted_rows
from nrm.limits import limit

__all__ = [
    "BatchRow", "BatchSummary", "CHUNKS_PER_WORKER", "COHORT_COLUMNS", "FAILED_PREFIX",
    "FIT_COLUMNS", "LOCAL_CLUSTER_CONFIG", "MAX_CHUNK_ROWS", "MAX_LOCAL_WORKERS", "MAX_MESSAGE",
    "MAX_REPS", "MAX_ROWS", "MAX_SUBJECTS", "METHODS", "MIN_CHUNK_ROWS", "OPTIONAL_COLUMNS",
    "Progress", "RECORDING_COLUMNS", "RESULT_COLUMNS", "SCHEDULER_TIMEOUT", "TABLE1_RANGES",
    "THETA_COLUMNS", "UNITS", "chunk_rows", "parse_reps", "random_cohort", "read_recording",
    "run_batch", "write_cohort",
]

#: Largest number of result rows (subjects x N) of one batch (``batch_rows``);
#: the API returns them all as a list, about 200 bytes each.
MAX_ROWS = limit("batch_rows").hi

METHODS = ("both", "closed-form", "simulate")


@dataclass(frozen=True)
class BatchSummary:
    """What one :func:`run_batch` call did (see ``run_batch(..., summary=...)``)."""

    rows: int
    computed: int
    resumed: int
    errors: int
    workers: int
    chunk_rows: int
    seconds: float


def run_batch(cohort, reps=10, method="both", workers=None, scheduler=None, output=None,
              resume=False, force=False, progress=False, fmu=None,
              scheduler_timeout=SCHEDULER_TIMEOUT, recording_reader=None, summary=None,
              fmu_kind=None, recording_options=None):
    """Predict the N-RM of every subject of a cohort, on a dask cluster.

    Parameters
    ----------
    cohort : str, Path or list
        A CSV file with the columns ``id,M_max,T_fat,fit_min,shoulder_height,
        body_mass`` (M_max [N.m], T_fat [s], fit_min in (0, 1), shoulder
        height h_S [m], body mass m_P [kg]) and optionally ``T_s`` [s]
        (default 0.11), ``T_rec`` [s] (replaces Table 2's 10 T_fat) and
        ``mvc_csv`` (a ``time_s,moment_Nm`` recording to fit first, instead
        of M_max, T_fat, fit_min, T_s; relative to the cohort file's
        folder); or a list of dicts with those keys (``id`` defaults to
        the position, from 1) or of :class:`~nrm.subject.Subject`. At most
        :data:`MAX_SUBJECTS` subjects, at least one; ids must be unique.
        Each row's numbers are checked as :class:`~nrm.subject.Subject`
        checks them, against the table of allowed values (numpy numbers
        are numbers, bool is not); a row outside it gets ``status=error``.
    reps : int, sequence of int or str
        N: one number, several, or a text like ``"1-20"`` or ``"5,10"``;
        each in [1, :data:`MAX_REPS`]. One row per subject and N. A
        simulated row whose run would exceed the table's
        ``simulation_steps`` (a tiny T_fat or T_rec makes the FMU's grid
        fine) gets ``status=error`` naming that limit, before any work.
    method : {"both", "closed-form", "simulate"}
        As :func:`nrm.prediction.predict`.
    workers : int, optional
        Worker processes of the local cluster (default: the machine's
        cores); 0 computes in this process without dask. Not with
        ``scheduler``.
    scheduler : str, Path or distributed.Client, optional
        An existing dask cluster: ``tcp://HOST:PORT``, a scheduler file,
        or a connected Client (left open).
    output : str or Path, optional
        Results CSV, written as rows arrive (see the module notes).
    resume : bool
        Continue ``output`` from an earlier, interrupted run: compute only
        the rows missing there. Give the same cohort and options as then: a
        file with rows of ids not in the cohort, of N not asked for, or of
        another method (seen in the columns its ok rows fill) or other
        ``recording_options`` (the notes of its recordings' rows start with
        them) is refused (ValueError); more N than then is fine.
    force : bool
        Overwrite an existing ``output`` (without it, and without
        ``resume``, an existing file is an error).
    progress : bool
        Show a progress bar on stderr if it is a terminal.
    fmu : str or Path, optional
        The LumbarExtensor FMU, of either kind (default:
        :func:`nrm.fmi.cache.fmu_path` of ``fmu_kind``, i.e. ``NRM_FMU`` or
        the built cache); its bytes go to the workers.
    fmu_kind : {"native", "python"}, optional
        The kind of the default FMU (default ``NRM_FMU_KIND``, else
        native); not with ``fmu``.
    scheduler_timeout : float
        How long the connection to ``scheduler`` may take in all (its answer,
        a worker, the version check) [s]. While the batch runs, a cluster
        that has had no worker this long is said once on stderr; the batch
        keeps waiting for a worker (Ctrl-C keeps the finished rows).
    recording_reader : callable, optional
        ``path -> MvcRecording`` for ``mvc_csv`` (default
        :func:`read_recording`).
    summary : list, optional
        If given, a :class:`BatchSummary` is appended to it.
    recording_options : dict, optional
        For every ``mvc_csv`` recording, as ``nrm mvc fit`` takes them:
        ``sheet`` (of the .xlsx workbooks; read by the default reader),
        ``contraction`` (the K-th of several) and ``filter_hz`` (the
        device's declared low-pass cut-off [Hz]); see
        :func:`nrm.experiments.recording.fit_recording`.

    Returns
    -------
    list of BatchRow
        One row per subject and N, in cohort order then N (including rows
        found in ``output`` when resuming).

    Raises
    ------
    ValueError
        A bad argument, cohort file (header), scheduler address (a missing
        scheduler file, a port out of range), or ``output`` that exists
        (without ``resume`` or ``force``), has another header or, with
        ``resume``, rows of another batch.
    OSError
        The scheduler refuses the connection, does not speak the dask
        protocol, or does not answer within ``scheduler_timeout``.
    RuntimeError
        An external cluster without workers (or of another nrm version); a
        local cluster whose workers cannot start, e.g. when a script calls
        this at its top level (see the module notes: in a script, call this
        under ``if __name__ == "__main__":``).
    """
    started = time.monotonic()
    with frozen_heap() as keep:   # the objects so far are not the cyclic GC's to walk
        reps, workers, scheduler_timeout = _checked(method, reps, workers, scheduler,
                                                    scheduler_timeout, resume, force)
        _check_fmu_kind(fmu_kind, fmu)
        with collector_paused():      # the items are made to stay, not to be walked
            items, has_fit = _cohort_items(cohort, reps)
        columns = result_columns(has_fit)
        reader, items, noted = _recording_choices(recording_options, recording_reader, items)
        if output is not None:
            output = Path(output)
            existing, fresh = _earlier_rows(output, cohort, columns, (resume, force), items, reps,
                                            (method, noted))
        else:
            existing, fresh = [], True
        done, todo, bad = _pending(items, reps, existing)
        new_rows, blocks = [], []
        engine = _compute(todo, bad, (new_rows, blocks), method, (fmu, fmu_kind), workers,
                          scheduler, float(scheduler_timeout), progress, reader,
                          (output, columns, fresh, force), noted, keep)
        ordered = _finish(output, columns, items, reps, existing, done, (new_rows, blocks))
        if summary is not None:
            summary.append(_summary(ordered, new_rows, engine, started))
        return ordered


@contextlib.contextmanager
def frozen_heap():
    """The objects of this process so far left out of the cyclic garbage
    collector's walks while a batch runs (``gc.freeze``), and given back
    after it (``gc.unfreeze``); nothing if the process has frozen objects
    of its own already (a server that froze them before it forked).

    A batch keeps a cohort's items and rows, some 100 000 small objects
    that outlive the collector's young generations; each of its full
    collections then also walked the 90 000 objects that numpy, scipy
    and dask leave behind. With a dict per cohort row that made the
    client's time per row about 1.5 times as long (16.4 against 10.9 us);
    with a row's cells in one tuple, 1.00-1.27 times
    (``benchmarks/bench_batch_rows.py``, 12 000 and 36 000 rows). Cycles
    made during the batch are still collected (but see ``keep()``); those
    among the frozen objects are collected after it. Objects another
    thread freezes while the batch runs are given back with the batch's.

    Yields ``keep()``, which leaves the objects made since out too: the
    cohort's items and what the cluster's start made (dask's modules,
    imported then), once the cluster is up, and each chunk's rows as they
    arrive. Without it the collector's walks of a 36 000-subject batch on
    2 workers took 0.47 s of the client's time, with it 0.09-0.14 s.
    Nothing when this did not freeze. Its cost: ``gc.freeze`` takes every
    object alive at that moment, also the dask client's in other threads
    (its futures, the frames and tracebacks of its coroutines, a chunk's
    result bytes), and one of them that becomes cyclic garbage afterwards
    is held until the batch ends. Measured after a batch of 300 chunks of
    300 rows on 2 workers: 20 000 such objects of some 14 MB (every
    chunk's result bytes among them), against 1 400 of 3 MB without
    ``keep()`` per chunk (whose collector's walks took 0.49 s there, with
    it 0.14 s): some 60 objects and 37 kB more per chunk; a batch of
    1 000 000 rows in chunks of 500 (2 000 chunks) would hold of the order
    of 120 000 objects and 75 MB until it ends. The rows and lines
    themselves hold no cycle."""
    if gc.get_freeze_count():
        yield lambda: None
        return
    gc.freeze()
    try:
        yield gc.freeze
    finally:
        gc.unfreeze()


@contextlib.contextmanager
def collector_paused():
    """No cyclic garbage collection while a cohort's items are made: they all
    stay, so each collection started meanwhile (in a cohort of 36 000
    rows, inside :func:`frozen_heap`: one full one and some 20 of the
    middle generation, about 14 ms of the 0.14 s its items take) would
    only walk them again; collected as before afterwards (a caller that
    disabled the collector keeps it disabled). The collector's switch is
    the process's: another thread that turns it off meanwhile finds it on
    again after."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _check_fmu_kind(fmu_kind, fmu):
    """``fmu_kind`` checked (ValueError): a known kind, and not with ``fmu``."""
    if fmu_kind is not None:
        from nrm.fmi.kinds import check_kind
        check_kind(fmu_kind)
        if fmu is not None:
            raise ValueError(f"fmu_kind = {fmu_kind!r}: the kind is the given fmu's; "
                             "allowed: fmu_kind=None with fmu")


def _cohort_items(cohort, reps):
    """:func:`load_cohort`'s (items, has_fit), with at most :data:`MAX_ROWS` rows
    for ``reps`` (ValueError)."""
    items, has_fit = load_cohort(cohort)
    if len(items) * len(reps) > MAX_ROWS:
        raise ValueError(f"{len(items)} subjects x {len(reps)} values of N = "
                         f"{len(items) * len(reps)} rows; allowed: at most {MAX_ROWS}")
    return items, has_fit


def _summary(ordered, new_rows, engine, started):
    """The :class:`BatchSummary` of a batch that began at ``started`` (monotonic)."""
    return BatchSummary(
        rows=len(ordered), computed=len(new_rows), resumed=len(ordered) - len(new_rows),
        errors=sum(r.status == "error" for r in ordered),
        workers=0 if engine is None or isinstance(engine, Serial) else engine.workers,
        chunk_rows=getattr(engine, "chunk", 0) if engine else 0,
        seconds=time.monotonic() - started)


def _recording_choices(recording_options, recording_reader, items):
    """``recording_options`` checked (ValueError naming an unknown key, or
    ``contraction`` / ``filter_hz`` outside the table's ``recording_contraction``
    / ``filter_hz``): (the reader of the recordings, the items with their fit
    options, the options' note that the rows of recordings carry, "" if none)."""
    options = dict(recording_options or {})
    unknown = sorted(set(options) - {"sheet", "contraction", "filter_hz"})
    if unknown:
        raise ValueError(f"recording_options: unknown key(s) {', '.join(map(str, unknown))}; "
                         "allowed: sheet, contraction, filter_hz")
    for key, entry in (("contraction", "recording_contraction"), ("filter_hz", "filter_hz")):
        if options.get(key) is not None:   # the table's entries, as fit_recording and the CLI
            options[key] = limit(entry).check(options[key], key)
    reader = recording_reader or read_recording
    if options.get("sheet") is not None and recording_reader is None:
        def reader(path, sheet=options["sheet"]):      # of the workbooks only
            from nrm.experiments.recording import read_recording as read
            return read(path, sheet=sheet if str(path).lower().endswith(".xlsx") else None)
    fit_options = tuple((k, options[k]) for k in ("contraction", "filter_hz")
                        if options.get(k) is not None)
    if fit_options:
        items = [replace(it, fit_options=fit_options) if it.recording else it for it in items]
    return reader, items, options_note(options)


def _checked(method, reps, workers, scheduler, scheduler_timeout, resume, force):
    """The arguments checked (ValueError naming one): (reps, workers, timeout)."""
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is unknown; allowed: {', '.join(METHODS)}")
    reps = parse_reps(reps)
    if scheduler is not None and workers is not None:
        raise ValueError(f"workers = {workers!r}: the number of workers is the cluster's when a "
                         "scheduler is given; allowed: workers=None with scheduler")
    if workers is not None:         # the table's batch_workers (0: in this process)
        workers = limit("batch_workers").check(workers, "workers")
    scheduler_timeout = limit("scheduler_timeout").check(scheduler_timeout, "scheduler_timeout")
    if resume and force:
        raise ValueError("resume and force exclude each other")
    return reps, workers, scheduler_timeout


def _earlier_rows(output, cohort, columns, flags, items, reps, asked):
    """``output`` checked (``flags`` is (resume, force), ``asked`` (method,
    recording options' note)): (the rows an earlier run left there, whether
    the file is new or empty)."""
    resume, force = flags
    if isinstance(cohort, (str, os.PathLike)) and same_file(output, cohort):
        raise ValueError(f"output = {str(output)!r} is the cohort file; give another file")
    if output.is_dir():
        raise ValueError(f"output = {str(output)!r} is a folder; give a file name")
    if not output.parent.is_dir():
        raise ValueError(f"output = {str(output)!r}: folder {output.parent} does not exist")
    if not output.exists():
        return [], True
    if not resume:
        if not force:
            raise ValueError(f"output = {str(output)!r} exists; continue it with resume "
                             "(--resume) or overwrite it with force (--force)")
        return [], True
    existing, length = read_results(output, columns)
    check_resume(output, existing, items, reps, *asked)
    return existing, length == 0


def _pending(items, reps, existing):
    """(the rows kept by key, the subjects to compute with their missing N,
    the subjects whose row-level error needs no worker). A cohort file's
    rows still to be checked (:func:`~nrm.frontends.batch_cohort.checked`)
    go to the workers, which check them, unless every subject has an error
    the cohort shows (a recording is read only as its chunk goes out):
    then they are checked here, and the batch needs neither the FMU nor a
    worker."""
    # Rows whose computation failed for a reason not the subject's (an older
    # run's infrastructure failure) are computed again.
    done = {(r.id, r.reps): r for r in existing
            if not (r.status == "error" and r.message.startswith(FAILED_PREFIX))}
    if not done:            # a new batch: every subject, every N
        todo = [(item, reps) for item in items]
    else:
        todo = []
        for item in items:
            missing = tuple(n for n in reps if (item.id, n) not in done)
            if missing:
                todo.append((item, missing))
    if not any(not it.error and not (it.cells and checked(it).error) for it, _ in todo):
        todo = [(checked(it), m) for it, m in todo]
    bad = [(it, m) for it, m in todo if it.error]
    return done, [(it, m) for it, m in todo if not it.error], bad


def _fmu_bytes(method, fmu, fmu_kind):
    """(sha256, bytes) of the FMU the workers simulate (None, None: closed form
    only): ``fmu``, else the cached one of ``fmu_kind``."""
    if method == "closed-form":
        return None, None
    import hashlib
    if fmu is None:
        from nrm.fmi.cache import fmu_path
        fmu = fmu_path(kind=fmu_kind)
    data = Path(fmu).read_bytes()
    return hashlib.sha256(data).hexdigest(), data


def _row_cost(method, data):
    """A row's relative compute time (``ROW_COST``) for the FMU bytes ``data``."""
    from nrm.frontends.batch_engine import ROW_COST
    if data is None:
        return ROW_COST["closed-form"]
    import io
    from nrm.fmi.cache import fmu_kind_of
    return ROW_COST[fmu_kind_of(io.BytesIO(data))]


def _engine(workers, scheduler, timeout, bar):
    """This process (``workers=0``) or a dask cluster, saying on the bar what starts."""
    if workers == 0:
        return Serial()
    count = None if scheduler is not None else (workers or default_workers())
    if count is not None:
        bar.note(f"nrm batch: starting {count} worker{'s' if count != 1 else ''}\u2026")
    elif isinstance(scheduler, (str, os.PathLike)):
        bar.note(f"nrm batch: connecting to {scheduler}\u2026")
    return Dask(count, scheduler, timeout)


def _compute(todo, bad, into, method, fmu, workers, scheduler, timeout, progress, reader,
             results, noted="", keep=lambda: None):
    """Compute the pending rows into ``into`` = (the new rows, the blocks): the
    rows as they arrive, and with a results file each arrival's (rows, their
    lines) as it was appended there (``results`` is (output, columns,
    fresh, force); ``fmu`` is (path or None, kind or None)); the rows of
    recordings carry ``noted`` (the recording options) first in their
    notes; ``keep()`` after each arrival (:func:`frozen_heap`: the rows
    kept are not walked again); returns the engine."""
    new_rows, blocks = into
    output, columns, fresh, force = results
    total = sum(len(m) for _, m in todo) + sum(len(m) for _, m in bad)
    writer = engine = None
    bar = Progress(total) if progress else Progress(total, stream=_Quiet())
    try:
        if todo:          # first the FMU and the cluster: a failure leaves no file
            fmu = _fmu_bytes(method, *fmu)
            engine = _engine(workers, scheduler, timeout, bar)
            keep()        # the cohort's items, what the cluster's start made (dask's modules)
            cost = _row_cost(method, fmu[1])
            engine.chunk = chunk_rows(total, engine.workers, cost)
            engine.first_chunk = first_chunk_rows(engine.chunk, cost)
            bar.begin()
        if output is not None and (todo or bad or fresh):
            writer = ResultWriter(output, columns, fresh, truncate=force)

        def on_rows(rows, text=None, computed=True):
            if writer is not None and rows:
                text = lines_of(rows, columns) if text is None else text
                writer.append(rows, text)
                blocks.append((rows, text))
            new_rows.extend(rows)
            keep()
            bar.update(len(rows), computed=computed)

        if bad:
            on_rows([r for it, m in bad for r in noted_rows(error_rows(it.id, m, it.error),
                                                            it, noted)], computed=False)
        if todo:
            engine.run(chunks_of(todo, engine.chunk, engine.workers, engine.first_chunk),
                       method, fmu, on_rows, reader, noted,
                       columns if output is not None else None)
    finally:
        bar.close()
        try:
            if engine is not None:
                engine.close()
        finally:
            if writer is not None:
                writer.close()
    return engine


def _finish(output, columns, items, reps, existing, done, computed):
    """All rows of the batch in cohort order, then N; the results file
    rewritten so when rows were added, or when a resume finds every row
    there but not in that order (or with duplicates, partial lines).
    ``computed``: (the new rows, the blocks :func:`_compute` appended)."""
    new_rows, blocks = computed
    for row in new_rows:
        done[(row.id, row.reps)] = row
    ordered = [done[(it.id, n)] for it in items for n in reps if (it.id, n) in done]
    keys = {(it.id, n) for it in items for n in reps}
    others = [r for r in existing if (r.id, r.reps) not in keys]
    if output is not None and (new_rows or existing != ordered + others):
        rewrite_sorted(output, columns, ordered + others,
                       None if existing else _sorted_text(blocks, items, ordered))
    return ordered


def _sorted_text(blocks, items, ordered):
    """The lines of ``ordered`` from the lines the blocks were appended with,
    when the blocks, in the cohort order of their first rows, hold exactly
    those rows in that order (a chunk's rows are whole subjects in cohort
    order, then N): no row formatted twice. None when they do not (say, a
    block of row-level errors spread over the cohort): then the rows are
    formatted again."""
    if not blocks:
        return None
    order = {it.id: it.order for it in items}
    blocks = sorted(blocks, key=lambda block: order[block[0][0].id])
    joined = [row for rows, _ in blocks for row in rows]
    if len(joined) != len(ordered) or not all(map(operator.is_, joined, ordered)):
        return None
    return "".join(text for _, text in blocks)


class _Quiet:
    def isatty(self):
        return False
