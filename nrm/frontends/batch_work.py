"""The work of a batch on a worker: one chunk of subjects, their rows.

Each worker process keeps one FMU session per FMU (by its bytes' sha256),
created on first use and reused for every subject it computes, one subject
at a time (:func:`compute_chunk`), for the worker's whole life. On a
cluster a chunk travels as one pickled blob each way (:func:`pack_work`,
:func:`compute_packed`, :func:`unpack_rows`): dask walks a task's
arguments element by element looking for its own keys and futures, which
cost the client about as much CPU per subject as the native FMU's 10-RM
itself; a blob is one element. The module is also the local cluster's
dask preload (:func:`dask_setup`, :func:`dask_teardown`).
"""

import contextlib
import functools
import operator
import pickle
import shutil
import tempfile
import threading
from pathlib import Path

from nrm.frontends.batch_cohort import checked, plain_subject
from nrm.frontends.batch_rows import (
    FIT_COLUMNS, NO_FIT, ROW_FIELDS, BatchRow, error_rows, lines_of, one_line, row_of,
    with_options_note,
)
from nrm.frontends.termination import check_terminated

_subject_lock = threading.Lock()
_sessions = {}          # FMU sha256 -> FmuSession, one per worker process


def _session_of(sha, data, scratch=None):
    """This process's FMU session for the FMU with these bytes (created once).

    ``scratch``: a folder for the FMU's copy and extraction (a local
    cluster's, which the command deletes after the cluster has stopped);
    default: the system's temporary folder (deleted as the session closes).
    """
    session = _sessions.get(sha)
    if session is None:
        from nrm.fmi.session import FmuSession
        folder = tempfile.mkdtemp(prefix="nrm-batch-fmu-", dir=scratch)
        previous = tempfile.tempdir
        try:
            path = Path(folder) / "LumbarExtensor.fmu"
            path.write_bytes(data)
            if scratch is not None:
                tempfile.tempdir = scratch      # fmpy extracts with mkdtemp()
            session = FmuSession(path, instance_name="nrm-batch")
        finally:         # the session has extracted the archive: the file can go
            tempfile.tempdir = previous
            shutil.rmtree(folder, ignore_errors=True)
        _sessions[sha] = session
    return session

def infrastructure(e):
    """Whether a chunk's exception is the cluster's failure, not the subject's:
    a worker killed (dask's KilledWorker), a cancelled task, a lost
    connection or scheduler (OSError: CommClosedError, TimeoutError), no
    memory, or a worker of another build (:func:`other_build`)."""
    from concurrent.futures import CancelledError
    return (isinstance(e, (CancelledError, OSError, MemoryError)) or other_build(e)
            or type(e).__name__ in ("KilledWorker", "FutureCancelledError",
                                    "FuturesCancelledError", "CommClosedError"))


class OtherBuild(RuntimeError):
    """A chunk's task asked for another :data:`PROTOCOL` than this worker's."""


def other_build(e):
    """Whether a chunk's exception says that its worker runs another build of
    nrm: this build's :class:`OtherBuild`, or an older build's
    ``compute_packed`` refusing the task's arguments (Python's own
    ``compute_packed() takes ...`` / ``got an unexpected keyword``), which
    no subject can cause. Such a worker joined after the check of the
    workers (:func:`worker_version`)."""
    return (type(e).__name__ == "OtherBuild"
            or (isinstance(e, TypeError) and str(e).startswith("compute_packed()")))


def describe(e):
    """An exception as one message: a ValueError's text, else its type and text."""
    if isinstance(e, ValueError):
        return str(e)
    return f"{type(e).__name__}: {e}"


def _compute_item(item, reps, method, fmu, recording):
    """The rows of one subject for the given N (never raises)."""
    predict, Subject = _api()
    subject = plain_subject(item)       # a file row of allowed numbers: no new Item
    if subject is None:
        item = checked(item)
        if item.error:
            return error_rows(item.id, reps, item.error)
        subject = item.subject
    fit, mvc_duration, notes = (), 20.0, []
    if recording is not None:
        where = f"cohort line {item.line}: " if item.line else ""
        if isinstance(recording, str):          # the recording could not be read
            return error_rows(item.id, reps, where + recording)
        from nrm.experiments.recording import fit_recording
        try:
            fitted = fit_recording(recording, **dict(item.fit_options))   # detection, fit
        except Exception as e:
            raise_if_interrupted()
            return error_rows(item.id, reps, f"{where}MVC fit of {item.recording} failed: "
                               f"{describe(e)}")
        result = fitted.fit
        fit = result.theta
        notes = [f"fit: {w}" for w in fitted.warnings]
        mvc_duration = round(fitted.duration, 2)     # the contraction [s]
        h, m, overrides = item.body
        try:
            subject = Subject(M_max=result.M_max, T_fat=result.T_fat, fit_min=result.fit_min,
                              T_s=result.T_s, shoulder_height=h, body_mass=m,
                              overrides=overrides)
        except ValueError as e:
            return error_rows(item.id, reps, f"{where}fitted parameters: {e}", fit)
    session = None
    if method != "closed-form":
        try:
            session = _session_of(*fmu)
        except Exception as e:
            raise_if_interrupted()
            return error_rows(item.id, reps, f"the FMU could not be loaded: {describe(e)}",
                               fit)
    fitted_cells = dict(zip(FIT_COLUMNS, fit)) if fit else {}
    rows = []
    for n in reps:
        try:
            p = predict(subject, n, method=method, mvc_duration=mvc_duration, session=session,
                        fit=result if fit else None)
        except Exception as e:
            raise_if_interrupted()      # a Ctrl-C/SIGTERM inside the FMU is no row
            rows.append(BatchRow(item.id, n, None, None, "error", one_line(describe(e)),
                                 **fitted_cells))
            continue
        message = one_line("; ".join(notes + list(p.warnings))) if notes or p.warnings else ""
        if not fit:
            rows.append(row_of((item.id, n, p.closed_form_kg, p.simulated_kg, "ok", message)
                               + NO_FIT))
            continue
        extra = dict(
            reliable=not (notes or p.warnings), notes=one_line("; ".join(fitted.notes)),
            **{f"{k}_{end}_kg": None if ci is None else ci[i] for k, ci in (
                ("closed_form", p.closed_form_kg_ci), ("simulated", p.simulated_kg_ci))
               for i, end in enumerate(("lo", "hi"))})
        rows.append(BatchRow(item.id, n, p.closed_form_kg, p.simulated_kg, "ok", message,
                             **fitted_cells, **extra))
    return rows


@functools.lru_cache(maxsize=None)
def _api():
    """(predict, Subject), imported on a worker's first subject (not by the
    client, which imports this module without numpy), then looked up once
    per subject instead of imported again."""
    from nrm.prediction import predict
    from nrm.subject import Subject
    return predict, Subject


def compute_chunk(work, method, sha, data, scratch=None, noted=""):
    """Run on a worker: ``work`` is a list of (item, reps, recording); the rows
    of a subject with a recording carry ``noted`` (the recording options,
    :func:`~nrm.frontends.batch_rows.options_note`) first in their notes.

    In the main thread (``workers=0``) a Ctrl-C or SIGTERM is watched: one
    that lands inside an FMU call comes back as that call's ``FmuError``,
    which must stop the batch, not become the subject's error row."""
    fmu = (sha, data, scratch)
    rows = []
    with watch_signals():
        for item, reps, recording in work:
            with _subject_lock:         # one subject at a time per process
                rows.extend(noted_rows(_compute_item(item, reps, method, fmu, recording),
                                   item, noted))
            raise_if_interrupted()
    return rows


def noted_rows(rows, item, noted):
    """``rows`` of ``item``, with ``noted`` (the recording options) first in
    their notes when the item has a recording."""
    if noted and item.recording:
        return [with_options_note(r, noted) for r in rows]
    return rows


#: A result row's fields as a tuple, in the order :func:`compute_packed` sends them.
_row_cells = operator.attrgetter(*ROW_FIELDS)


def pack_work(work):
    """A chunk (a list of (item, reps, recording)) as one blob for a worker."""
    return pickle.dumps(work, protocol=pickle.HIGHEST_PROTOCOL)


def compute_packed(blob, method, sha, data, scratch=None, noted="", columns=None, *,
                   protocol=None):
    """Run on a worker: :func:`compute_chunk` of the chunk packed in ``blob``.
    Its rows come back as one blob (:func:`unpack_rows`) of plain tuples and,
    with ``columns``, their lines of the results file, made here so that
    the client only writes them. ``protocol``: the client's
    :data:`PROTOCOL`; another one is :class:`OtherBuild`."""
    if protocol != PROTOCOL:
        raise OtherBuild(f"this worker's nrm batch protocol is {PROTOCOL}, the task's "
                         f"{protocol}")
    rows = compute_chunk(pickle.loads(blob), method, sha, data, scratch, noted)
    text = lines_of(rows, columns) if columns is not None else None
    return pickle.dumps(([_row_cells(r) for r in rows], text),
                        protocol=pickle.HIGHEST_PROTOCOL)


def unpack_rows(blob):
    """(the :class:`BatchRow` s, their lines or None) that :func:`compute_packed` sent."""
    cells, text = pickle.loads(blob)
    return list(map(row_of, cells)), text


#: What the SIGINT/SIGTERM handlers raised while a chunk ran in the main thread.
_interrupts = []


@contextlib.contextmanager
def watch_signals():
    """Wrap the Python handlers of SIGINT and SIGTERM (the CLI's raises its
    ``Terminated``) so that a signal is remembered even when the exception
    its handler raised was swallowed by an FMU call. Main thread only."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for number in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(number)
        if callable(handler):

            def remember(signum, frame, handler=handler):
                try:
                    handler(signum, frame)
                except BaseException as e:      # KeyboardInterrupt, _Terminated
                    _interrupts.append(e)
                    raise
            previous[number] = signal.signal(number, remember)
    _interrupts.clear()
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        _interrupts.clear()


def raise_if_interrupted():
    """Raise the exception of a signal caught meanwhile (KeyboardInterrupt,
    the CLI's termination) instead of going on."""
    check_terminated()
    if _interrupts:
        raise _interrupts[0].with_traceback(None)


def dask_setup(worker):
    """dask's preload hook, run as each worker of the local cluster starts: the
    worker ignores SIGINT. A Ctrl-C in the terminal reaches the whole process
    group; the command then stops the cluster itself, instead of every worker
    printing its own KeyboardInterrupt.

    The objects the worker has made by then (some 88 000: dask's, numpy's,
    scipy's, fmpy's, nrm's) are left out of the cyclic garbage collector's
    walks (``gc.freeze``), as the client leaves its own out while a batch
    runs (:func:`nrm.frontends.batch.frozen_heap`): each full collection
    walked them all, about 65 ms once per 12 000 native subjects, some
    5 us per subject. The worker lives for one batch; what is frozen
    stays until it exits."""
    import gc
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    gc.freeze()


def dask_teardown(worker):
    """dask's hook as a local cluster's worker closes: free its FMU sessions and
    delete their extraction folders (workers forked from the fork server
    leave without running ``atexit``)."""
    if not _subject_lock.acquire(timeout=5.0):    # a subject is still being computed
        return
    try:
        while _sessions:
            _, session = _sessions.popitem()
            session.close()
    finally:
        _subject_lock.release()


#: The form of a chunk's task and result (:func:`compute_packed`): a client
#: sends chunks only to workers of the same nrm version and protocol. Raise
#: it whenever the task's arguments or the result blob change.
PROTOCOL = 4


def worker_version():
    """This worker's (nrm version, :data:`PROTOCOL`), checked against the client's
    (a worker of an older build of this version returns the version alone)."""
    import nrm
    return nrm.__version__, PROTOCOL
