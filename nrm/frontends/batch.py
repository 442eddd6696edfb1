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
with dask's fine-grained diagnostics coarsened (:data:`LOCAL_CLUSTER_CONFIG`).

Chunks: the pending rows (one per subject and N) are cut into chunks of
whole subjects of about ``ceil(rows / (8 * workers))`` rows, at least 20
and at most 500, so that each worker gets about eight chunks (load
balance, progress) and each chunk holds at least about 0.1 s of work
against the few milliseconds dask spends per task. At most ``2 workers +
2`` chunks are in flight, so a huge cohort's recordings are not all held
in memory at once. A chunk whose worker dies is rerun elsewhere by dask;
a chunk that fails otherwise (or whose workers keep dying) is rerun
subject by subject, so that one poisonous subject costs only its own rows.

Nothing lost
------------
With ``output``, finished rows are appended as each chunk arrives: one
``write`` of the chunk's complete lines, then ``fsync``. An interrupted
batch (Ctrl-C, SIGTERM, SIGKILL) is continued with ``resume=True``: a
trailing partial line is dropped, rows are keyed by ``(id, reps)`` and only
the missing ones are computed. When every row of the batch is in the file,
it is rewritten once (atomically, temporary file and rename) in cohort
order.
"""

import contextlib
import csv
import io
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from nrm.frontends.batch_rows import (  # noqa: F401  (re-exported)
    FIT_COLUMNS, RECORDING_COLUMNS, RESULT_COLUMNS, BatchRow, _cell, _columns, _lines,
    _read_results, _rewrite_sorted, _row_of, _Writer,
)
from nrm.limits import is_number, limit

# The batch's limits are entries of the table of allowed values
# (nrm.limits, docs/limits.md); these names are the table's values.
#: Largest cohort one batch takes [subjects] (the table's ``batch_subjects``).
MAX_SUBJECTS = limit("batch_subjects").hi
#: Largest number of repetitions N a batch computes (``batch_reps``); each
#: subject's simulated runs must also stay within ``simulation_steps``.
MAX_REPS = limit("batch_reps").hi
#: Largest number of result rows (subjects x N) of one batch (``batch_rows``);
#: the API returns them all as a list, about 200 bytes each.
MAX_ROWS = limit("batch_rows").hi
#: Largest local cluster [worker processes] (``batch_workers``).
MAX_LOCAL_WORKERS = limit("batch_workers").hi
#: Default wait for an external scheduler to answer (and to have a worker) [s]
#: (``scheduler_timeout``; at most its upper bound).
SCHEDULER_TIMEOUT = limit("scheduler_timeout").default
#: Chunk rule: about this many chunks per worker ...
CHUNKS_PER_WORKER = 8
#: ... of at least this many rows (subject x N) ...
MIN_CHUNK_ROWS = 20
#: ... and at most this many.
MAX_CHUNK_ROWS = 500
#: A message cell is cut to this many characters.
MAX_MESSAGE = 400

METHODS = ("both", "closed-form", "simulate")
COHORT_COLUMNS = ("id", "M_max", "T_fat", "fit_min", "shoulder_height", "body_mass")
OPTIONAL_COLUMNS = ("T_s", "T_rec", "mvc_csv")
THETA_COLUMNS = ("M_max", "T_fat", "fit_min", "T_s")
UNITS = {"M_max": "N.m", "T_fat": "s", "fit_min": "", "T_s": "s", "shoulder_height": "m",
         "body_mass": "kg", "T_rec": "s"}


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


# --- the cohort ------------------------------------------------------------------

@dataclass(frozen=True)
class _Item:
    """A subject ready to compute (or its row-level error)."""

    order: int
    id: str
    subject: object = None        # Subject; None with a recording or an error
    recording: object = None      # path of the MVC recording to fit first
    body: tuple = ()              # (shoulder_height, body_mass, overrides) for the fit
    fit_options: tuple = ()       # (name, value) pairs for fit_recording
    error: str | None = None
    line: int | None = None       # the cohort file's line (None: an API cohort)


def read_recording(path):
    """Read an MVC recording for the batch (the one place that does).

    Parameters
    ----------
    path : str or Path
        A device export or a ``time_s,moment_Nm`` CSV, read as ``nrm mvc
        fit`` reads it (delimiter, decimal mark, columns and units from the
        header; time [s], moment [N.m]).

    Returns
    -------
    nrm.experiments.recording.RawRecording
        The samples as recorded; the contraction is detected (onset,
        baseline, release) and fitted on the worker.
    """
    from nrm.experiments.recording import read_recording as read
    return read(path)


def _one_line(text, limit=MAX_MESSAGE):
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


#: Cohort column -> its entry in the table of allowed values.
_ENTRY_OF = {"M_max": "M_max", "T_fat": "T_fat", "fit_min": "fit_min", "T_s": "T_s",
             "T_rec": "T_rec", "shoulder_height": "h_S", "body_mass": "m_P"}
#: The T_rec column replaces Table 2's 10 T_fat (an empty cell keeps it):
#: the FMU's 0 = derive is no value here.
_T_REC_EMPTY = " (an empty cell: Table 2's 10 T_fat)"


def _column_range(name):
    """(whether a number is allowed in cohort column ``name``, the allowed
    values as text), from the table of allowed values."""
    entry = limit(_ENTRY_OF[name])
    if name == "T_rec":
        return (lambda x: x != 0 and entry.contains(x),
                entry.allowed().removeprefix("0 or ") + _T_REC_EMPTY)
    return entry.contains, entry.allowed()


def _number(row, name, required=True):
    """The number in a cohort cell (None if empty and not ``required``);
    ValueError with a row-level message naming the column and the table's
    allowed values. A text cell is read as a float (``nan``, ``inf`` and
    ``1e309`` too: the range check refuses them); a value from an API
    dict is taken as :class:`~nrm.subject.Subject` takes it: any real
    number (numpy's too, any size), not bool. The range is checked by
    ``Subject`` (or here, for ``T_rec``), from the same table."""
    value = row.get(name)
    if isinstance(value, str):
        value = value.strip()
    if value is None or value == "":
        if required:
            raise ValueError(f"{name} is missing")
        return None
    contains, allowed = _column_range(name)
    unit = limit(_ENTRY_OF[name]).unit_text()
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"{name} = {_one_line(value, 40)!r} is not a number; "
                             f"allowed: {allowed}") from None
        if not math.isfinite(number) or not contains(number):
            # As typed: 1e309, not the inf it overflows to; -3, not -3.0.
            raise ValueError(f"{name} = {_one_line(value, 40)}{unit} is out of "
                             f"range; allowed: {allowed}")
        return number
    if not is_number(value):
        raise ValueError(f"{name} = {_one_line(repr(value), 40)} is not a number; "
                         f"allowed: {allowed}")
    return value


def _item_of(order, row, base):
    """A cohort row (a dict of cells) -> an _Item, never raising."""
    from nrm.subject import Subject

    ident = row.get("id")
    ident = "" if ident is None else str(ident).strip()
    try:
        if ident == "":
            raise ValueError("id is missing")
        h = _number(row, "shoulder_height")
        m = _number(row, "body_mass")
        overrides = {}
        t_rec = _number(row, "T_rec", required=False)
        if t_rec is not None:
            contains, allowed = _column_range("T_rec")
            if not contains(t_rec):     # a number from an API cohort
                raise ValueError(f"T_rec = {_one_line(repr(t_rec), 40)} s is out of range; "
                                 f"allowed: {allowed}")
            overrides["T_rec"] = float(t_rec)
        mvc = row.get("mvc_csv")
        mvc = "" if mvc is None else str(mvc).strip()
        if mvc:
            given = [c for c in THETA_COLUMNS
                     if row.get(c) is not None and str(row.get(c)).strip()]
            if given:
                raise ValueError(f"give either {', '.join(THETA_COLUMNS)} or mvc_csv, not "
                                 f"both ({', '.join(given)} given with mvc_csv)")
            # The anthropometrics are checked now, theta after the fit.
            Subject(M_max=100.0, T_fat=10.0, fit_min=0.5, shoulder_height=h, body_mass=m,
                    overrides=overrides)
            path = Path(mvc)
            if not path.is_absolute():
                path = base / path
            return _Item(order, ident, recording=str(path), body=(h, m, overrides),
                         line=row.get("_line"))
        kwargs = {name: _number(row, name) for name in ("M_max", "T_fat", "fit_min")}
        t_s = _number(row, "T_s", required=False)
        if t_s is not None:
            kwargs["T_s"] = t_s
        subject = Subject(shoulder_height=h, body_mass=m, overrides=overrides, **kwargs)
        return _Item(order, ident, subject=subject)
    except ValueError as e:
        where = f"cohort line {row['_line']}: " if "_line" in row else ""
        return _Item(order, ident, error=_one_line(f"{where}{e}"))


def _read_cohort_file(path):
    path = Path(path)
    if path.suffix.lower() in (".xlsx", ".xls", ".xlsm", ".ods"):
        raise ValueError(f"cohort {path} is a spreadsheet workbook; save the cohort as CSV "
                         f"(comma-separated, header {','.join(COHORT_COLUMNS)}); its "
                         "recordings (mvc_csv) may be .xlsx")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:   # a spreadsheet's BOM
            text = f.read()
    except UnicodeDecodeError:
        raise ValueError(f"cohort {path} is not UTF-8 text") from None
    except OSError as e:
        raise ValueError(f"cohort = {str(path)!r} cannot be read: {e.strerror}") from None
    reader = csv.reader(io.StringIO(text, newline=""))   # \n, \r\n or \r line ends
    try:
        header = [c.strip() for c in next(reader)]
    except StopIteration:
        raise ValueError(f"cohort {path} is empty; it needs the header "
                         f"{','.join(COHORT_COLUMNS)}") from None
    except csv.Error as e:
        raise ValueError(f"cohort {path}: {e}") from None
    missing = [c for c in COHORT_COLUMNS if c not in header]
    unknown = [c for c in header if c not in COHORT_COLUMNS + OPTIONAL_COLUMNS]
    dup = sorted({c for c in header if header.count(c) > 1})
    if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
        sep = "';'" if ";" in header[0] else "tabs"
        raise ValueError(f"cohort {path}: its columns are separated by {sep}; the cohort "
                         f"is comma-separated: {','.join(COHORT_COLUMNS)}")
    if missing or unknown or dup:
        what = "; ".join(x for x in (
            f"missing column(s) {', '.join(missing)}" if missing else "",
            f"unknown column(s) {', '.join(unknown)}" if unknown else "",
            f"repeated column(s) {', '.join(dup)}" if dup else "") if x)
        raise ValueError(f"cohort {path}: {what}; columns: {','.join(COHORT_COLUMNS)} "
                         f"and optionally {','.join(OPTIONAL_COLUMNS)}")
    rows = []
    try:
        for cells in reader:
            if not any(c.strip() for c in cells):
                continue                  # blank line
            if len(cells) > len(header):
                rows.append({"id": cells[0] if cells else "", "_error": f"cohort line "
                             f"{reader.line_num}: {len(cells)} cells for {len(header)} columns"})
                continue
            rows.append(dict(zip(header, cells), _line=reader.line_num))
    except csv.Error as e:
        raise ValueError(f"cohort {path}, line {reader.line_num}: {e}") from None
    return rows, path.parent, "mvc_csv" in header


def _load_cohort(cohort):
    """Cohort -> (items, has_recordings)."""
    from nrm.subject import Subject

    if isinstance(cohort, (str, os.PathLike)):
        rows, base, has_mvc = _read_cohort_file(cohort)
    else:
        try:
            entries = list(cohort)
        except TypeError:
            raise ValueError("cohort must be a CSV path or a list of dicts or Subjects") from None
        rows, base, has_mvc = [], Path.cwd(), False
        for i, entry in enumerate(entries):
            if isinstance(entry, Subject):
                rows.append({"id": str(i + 1), "_subject": entry})
            elif isinstance(entry, dict):
                row = dict(entry)
                row.setdefault("id", str(i + 1))
                unknown = [k for k in row if k not in COHORT_COLUMNS + OPTIONAL_COLUMNS]
                if unknown:
                    raise ValueError(f"cohort[{i}]: unknown key(s) {', '.join(map(str, unknown))}; "
                                     f"keys: {','.join(COHORT_COLUMNS + OPTIONAL_COLUMNS)}")
                has_mvc = has_mvc or bool(str(row.get("mvc_csv") or "").strip())
                rows.append(row)
            else:
                raise ValueError(f"cohort[{i}] is a {type(entry).__name__}; allowed: a dict "
                                 "of cohort columns or a Subject")
    if len(rows) > MAX_SUBJECTS:
        raise ValueError(f"the cohort has {len(rows)} subjects; allowed: at most {MAX_SUBJECTS}")
    if not rows:
        where = f"cohort {cohort}" if isinstance(cohort, (str, os.PathLike)) else "the cohort"
        raise ValueError(f"{where} has no subjects; allowed: 1 to {MAX_SUBJECTS} rows "
                         "under the header")
    items = []
    for order, row in enumerate(rows):
        if "_subject" in row:
            items.append(_Item(order, row["id"], subject=row["_subject"]))
        elif "_error" in row:
            items.append(_Item(order, str(row["id"]).strip(), error=row["_error"]))
        else:
            items.append(_item_of(order, row, base))
    # Duplicate ids: every occurrence is an error, reported once per (id, N).
    seen = {}
    for item in items:
        seen.setdefault(item.id, []).append(item)
    out = []
    for ident, group in seen.items():
        if len(group) == 1:
            out.append(group[0])
            continue
        where = ", ".join(f"#{g.order + 1}" for g in group)
        what = "id is missing" if ident == "" else f"id {ident!r} is not unique"
        out.append(_Item(group[0].order, ident,
                         error=f"{what}: cohort rows {where} (the rows are not computed)"))
    out.sort(key=lambda it: it.order)
    return out, has_mvc


def parse_reps(reps):
    """N as an int, a sequence of ints, or a text like ``"10"``, ``"1-20"`` or
    ``"5,10,12-15"`` -> a sorted tuple of distinct ints in [1, MAX_REPS]."""
    import numbers

    allowed = f"whole numbers in [1, {MAX_REPS}], e.g. 10, 1-20 or 5,10,12-15"
    if isinstance(reps, str):
        values = set()
        for part in reps.split(","):
            lo, sep, hi = part.strip().partition("-")
            try:
                a = int(lo)
                b = int(hi) if sep else a
            except ValueError:
                raise ValueError(f"reps = {reps!r} is not understood; allowed: {allowed}") from None
            if b < a:
                raise ValueError(f"reps = {reps!r}: {part.strip()} is an empty range; "
                                 f"allowed: {allowed}")
            # Bounds before expanding: "1-1000000000" must not build a huge list;
            # a set holds at most MAX_REPS values however many parts repeat.
            if a < 1 or b > MAX_REPS:
                raise ValueError(f"reps = {reps!r} is out of range; allowed: {allowed}")
            values.update(range(a, b + 1))
    elif isinstance(reps, numbers.Integral):
        values = [reps]
    else:
        try:
            source = iter(reps)
        except TypeError:
            raise ValueError(f"reps = {reps!r} is not understood; allowed: {allowed}") from None
        values = set()
        for v in source:            # checked one by one: range(1, 10**9) stops early
            if (isinstance(v, bool) or not isinstance(v, numbers.Integral)
                    or not 1 <= v <= MAX_REPS):
                raise ValueError(f"reps = {reps!r} is out of range; allowed: {allowed}")
            values.add(int(v))
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not 1 <= v <= MAX_REPS:
            raise ValueError(f"reps = {reps!r} is out of range; allowed: {allowed}")
    if not values:
        raise ValueError(f"reps = {reps!r} is empty; allowed: {allowed}")
    return tuple(sorted({int(v) for v in values}))


#: Table 1's ranges of theta (the nine persons' extremes) and assumed ranges of
#: the anthropometrics (``nrm paper``'s calibrated h_S span 0.60-0.72 m).
TABLE1_RANGES = {"M_max": (42.69, 285.06), "T_fat": (1.77, 37.40), "fit_min": (0.05, 0.70),
                 "shoulder_height": (0.58, 0.74), "body_mass": (50.0, 100.0)}


def random_cohort(n, seed=0):
    """``n`` random subjects, uniform in :data:`TABLE1_RANGES`, as cohort dicts
    (ids ``s1``, ``s2``, ...; T_s = 0.11 s), reproducible by ``seed``."""
    import random

    rng = random.Random(seed)
    return [dict({"id": f"s{i + 1}", "T_s": 0.11},
                 **{k: rng.uniform(lo, hi) for k, (lo, hi) in TABLE1_RANGES.items()})
            for i in range(n)]


def write_cohort(rows, path):
    """Write cohort dicts as a cohort CSV (floats exactly, by repr)."""
    columns = [c for c in COHORT_COLUMNS + OPTIONAL_COLUMNS if any(c in r for r in rows)]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for r in rows:
            writer.writerow([_cell(r.get(c)) for c in columns])


# --- the work on a worker ----------------------------------------------------------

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


def _error_rows(ident, reps, message, fit=()):
    fit = dict(zip(FIT_COLUMNS, fit)) if fit else {}
    return [BatchRow(ident, n, None, None, "error", _one_line(message), **fit) for n in reps]


#: The message of a row whose computation raised (not a row-level error of the
#: subject's values): such rows are computed again on resume.
FAILED_PREFIX = "computing this subject failed:"


def _infrastructure(e):
    """Whether a chunk's exception is the cluster's failure, not the subject's:
    a worker killed (dask's KilledWorker), a cancelled task, a lost
    connection or scheduler (OSError: CommClosedError, TimeoutError), no memory."""
    from concurrent.futures import CancelledError
    return (isinstance(e, (CancelledError, OSError, MemoryError))
            or type(e).__name__ in ("KilledWorker", "FutureCancelledError",
                                    "FuturesCancelledError", "CommClosedError"))


def _describe(e):
    if isinstance(e, ValueError):
        return str(e)
    return f"{type(e).__name__}: {e}"


def _compute_item(item, reps, method, fmu, recording):
    """The rows of one subject for the given N (never raises)."""
    from nrm.prediction import predict
    from nrm.subject import Subject

    if item.error:
        return _error_rows(item.id, reps, item.error)
    subject, fit, mvc_duration, notes = item.subject, (), 20.0, []
    if recording is not None:
        where = f"cohort line {item.line}: " if item.line else ""
        if isinstance(recording, str):          # the recording could not be read
            return _error_rows(item.id, reps, where + recording)
        from nrm.experiments.recording import fit_recording
        try:
            fitted = fit_recording(recording, **dict(item.fit_options))   # detection, fit
        except Exception as e:
            _raise_if_interrupted()
            return _error_rows(item.id, reps, f"{where}MVC fit of {item.recording} failed: "
                               f"{_describe(e)}")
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
            return _error_rows(item.id, reps, f"{where}fitted parameters: {e}", fit)
    session = None
    if method != "closed-form":
        try:
            session = _session_of(*fmu)
        except Exception as e:
            _raise_if_interrupted()
            return _error_rows(item.id, reps, f"the FMU could not be loaded: {_describe(e)}",
                               fit)
    fitted_cells = dict(zip(FIT_COLUMNS, fit)) if fit else {}
    rows = []
    for n in reps:
        try:
            p = predict(subject, n, method=method, mvc_duration=mvc_duration, session=session,
                        fit=result if fit else None)
        except Exception as e:
            _raise_if_interrupted()      # a Ctrl-C/SIGTERM inside the FMU is no row
            rows.append(BatchRow(item.id, n, None, None, "error", _one_line(_describe(e)),
                                 **fitted_cells))
            continue
        extra = {} if not fit else dict(
            reliable=not (notes or p.warnings), notes=_one_line("; ".join(fitted.notes)),
            **{f"{k}_{end}_kg": None if ci is None else ci[i] for k, ci in (
                ("closed_form", p.closed_form_kg_ci), ("simulated", p.simulated_kg_ci))
               for i, end in enumerate(("lo", "hi"))})
        rows.append(BatchRow(item.id, n, p.closed_form_kg, p.simulated_kg, "ok",
                             _one_line("; ".join(notes + list(p.warnings))), **fitted_cells,
                             **extra))
    return rows


def _compute_chunk(work, method, sha, data, scratch=None):
    """Run on a worker: ``work`` is a list of (item, reps, recording).

    In the main thread (``workers=0``) a Ctrl-C or SIGTERM is watched: one
    that lands inside an FMU call comes back as that call's ``FmuError``,
    which must stop the batch, not become the subject's error row."""
    fmu = (sha, data, scratch)
    rows = []
    with _watch_signals():
        for item, reps, recording in work:
            with _subject_lock:         # one subject at a time per process
                rows.extend(_compute_item(item, reps, method, fmu, recording))
            _raise_if_interrupted()
    return rows


#: What the SIGINT/SIGTERM handlers raised while a chunk ran in the main thread.
_interrupts = []


@contextlib.contextmanager
def _watch_signals():
    """Wrap the Python handlers of SIGINT and SIGTERM (the CLI's raises its
    ``_Terminated``) so that a signal is remembered even when the exception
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


def _raise_if_interrupted():
    """Raise the exception of a signal caught meanwhile (KeyboardInterrupt,
    the CLI's termination) instead of going on."""
    cli = sys.modules.get("nrm.frontends.cli")
    if cli is not None and getattr(cli, "_TERMINATED", None):
        cli._check_terminated()
    if _interrupts:
        raise _interrupts[0].with_traceback(None)


def dask_setup(worker):
    """dask's preload hook, run as each worker of the local cluster starts: the
    worker ignores SIGINT. A Ctrl-C in the terminal reaches the whole process
    group; the command then stops the cluster itself, instead of every worker
    printing its own KeyboardInterrupt."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)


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


def _worker_version():
    import nrm
    return nrm.__version__


# --- progress ----------------------------------------------------------------------

class Progress:
    """A one-line progress bar: rows done, rate [rows/s] and time left.

    Writes to ``stream`` (default stderr) only if it is a terminal.
    """

    def __init__(self, total, stream=None, width=28, interval=0.1):
        self.stream = sys.stderr if stream is None else stream
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.total = total
        self.done = 0
        self.width = width
        self.interval = interval
        self.start = time.monotonic()
        self.first = None           # (time, rows) when the first chunk arrived
        self.skipped = 0            # rows that needed no computing (cohort errors)
        self._last = 0.0
        self._shown = False

    def note(self, text):
        """A line shown until the first rows arrive (e.g. while the cluster starts)."""
        if self.enabled:
            self.stream.write("\r" + text + "\x1b[K")
            self.stream.flush()
            self._shown = True

    def begin(self):
        """The computing starts now (the cluster is up): the rate counts from here."""
        self.start = time.monotonic()

    def rate(self, now):
        """Rows per second: since the first chunk arrived (so that the workers'
        start and first FMU load do not count), or since the start until a
        second chunk has come at least ``MIN_RATE_SPAN`` seconds later."""
        if self.first is not None and now - self.first[0] >= MIN_RATE_SPAN:
            return (self.done - self.first[1]) / (now - self.first[0])
        return (self.done - self.skipped) / max(now - self.start, 1e-9)

    def text(self, now=None):
        now = time.monotonic() if now is None else now
        rate = self.rate(now)
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(frac * self.width))
        bar = "#" * filled + "." * (self.width - filled)
        if self.done and rate > 0:
            left = _clock((self.total - self.done) / rate)
        else:
            left = "?"
        return (f"nrm batch [{bar}] {self.done}/{self.total} rows  {rate:.1f} rows/s  "
                f"{left} left")

    def update(self, n, now=None, computed=True):
        """``n`` more rows done; ``computed=False`` for rows that needed no
        computing (a cohort row's error): counted, but not in the rate."""
        now = time.monotonic() if now is None else now
        self.done += n
        if not computed:
            self.skipped += n
        elif self.first is None:
            self.first = (now, self.done)
        if not self.enabled:
            return
        if now - self._last >= self.interval or self.done >= self.total:
            self._last = now
            self.stream.write("\r" + self.text(now) + "\x1b[K")
            self.stream.flush()
            self._shown = True

    def close(self):
        if self.enabled and self._shown:
            self.stream.write("\n")
            self.stream.flush()


#: The progress bar's rate counts from the first chunk once this much later [s].
MIN_RATE_SPAN = 1.0


def _clock(seconds):
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


# --- engines -----------------------------------------------------------------------

def _default_workers():
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class _Serial:
    """In-process engine (``workers=0``): the chunks one after another."""

    workers = 1

    def run(self, chunks, method, fmu, on_rows, reader):
        for work in chunks:
            on_rows(_compute_chunk(_with_recordings(work, reader), method, *fmu))

    def close(self):
        pass


class _Dask:
    """A dask.distributed client on a local cluster or an existing scheduler."""

    def __init__(self, workers, scheduler, timeout):
        import logging
        from dask.distributed import Client

        _restore_dask_defaults()
        self.cluster = None
        self.scratch = None
        self.own_client = True
        self.timeout = timeout
        if scheduler is not None and not isinstance(scheduler, (str, os.PathLike)):
            self.client = scheduler          # a Client of the caller's
            self.own_client = False
        elif scheduler is not None:
            where = str(scheduler)
            self.client = _connect(where, timeout,
                                   lambda client, left: self._check_workers(where, left,
                                                                            client))
        else:
            from dask.distributed import LocalCluster
            if _importing_main():
                # A worker process re-importing the script that called us at
                # its top level: stop here, quietly; the caller reports it.
                raise SystemExit(1)
            self.hidden_main = _hide_fileless_main()
            _quiet_resource_tracker()
            deliver = None
            try:
                # The fork server starts first (with SIGINT ignored), then a
                # Ctrl-C is held while the cluster starts.
                with _fast_worker_start(), _held_interrupt() as deliver, \
                        _quiet_diagnostics() as settings:
                    self.cluster = LocalCluster(
                        n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=None, worker_dashboard_address=None,
                        silence_logs=logging.CRITICAL, preload=["nrm.frontends.batch"],
                        config=settings,        # the worker processes', restarts too
                        # No dashboard; its HTTP server (always started) on any free
                        # port, not 8787, which another cluster may hold.
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            except Exception as e:
                if deliver is not None:
                    deliver()        # a Ctrl-C meanwhile wins over the failure
                if "failed to start" not in str(e):
                    raise
                raise RuntimeError(
                    f"the local cluster's worker processes failed to start ({_describe(e)}); "
                    "in a script, put the run_batch call under "
                    "'if __name__ == \"__main__\":' (each worker process imports the "
                    "script's main module again)") from None
            try:
                deliver()            # a Ctrl-C while it started
            except BaseException:
                with contextlib.suppress(Exception):
                    self.cluster.close()
                raise
            try:
                self.client = Client(self.cluster)
            except BaseException:
                self.cluster.close()
                raise
            # The workers' FMU copies and extractions: deleted in close().
            self.scratch = tempfile.mkdtemp(prefix="nrm-batch-")
        try:
            if self.cluster is None and not self.own_client:
                self._check_workers("the scheduler", timeout)
            self.workers = max(1, len(self.client.scheduler_info()["workers"]))
        except BaseException:
            self.close()
            raise

    def _check_workers(self, where, timeout, client=None):
        client = self.client if client is None else client
        try:
            client.wait_for_workers(1, timeout=timeout)
        except Exception:
            raise RuntimeError(f"the dask scheduler at {where} has no workers after "
                               f"{self.timeout:g} s; start some with 'dask worker "
                               f"{client.scheduler.address}'") from None
        import nrm
        try:
            versions = client.run(_worker_version)
        except Exception as e:
            raise RuntimeError(f"the workers of {where} cannot run nrm (install nrm "
                               f"{nrm.__version__} there): {_describe(e)}") from None
        other = sorted({v for v in versions.values() if v != nrm.__version__})
        if other:
            raise RuntimeError(f"the workers of {where} have nrm {', '.join(other)}, this "
                               f"is nrm {nrm.__version__}; install the same version")

    def run(self, chunks, method, fmu, on_rows, reader):
        from dask.distributed import as_completed

        window = 2 * self.workers + 2
        pending = {}                   # future -> work
        done = as_completed()
        token = os.urandom(4).hex()
        count = [0]

        def submit(work):
            count[0] += 1
            future = self.client.submit(_compute_chunk, work, method, *fmu, self.scratch,
                                        pure=False, key=f"nrm-batch-{token}-{count[0]}")
            pending[future] = work
            done.add(future)

        source = iter(chunks)
        for work in source:
            submit(_with_recordings(work, reader))
            if len(pending) >= window:
                break
        stop = threading.Event()
        threading.Thread(target=self._watch, args=(stop,), name="nrm-batch-watch",
                         daemon=True).start()
        try:
            for future in done:
                work = pending.pop(future)
                try:
                    rows = future.result()
                except Exception as e:
                    # A lost connection or a cancelled task is nobody's subject; a
                    # chunk whose workers died may hold one that kills them.
                    lost = _infrastructure(e) and type(e).__name__ != "KilledWorker"
                    if len(work) > 1 and not lost:      # rerun subject by subject
                        for single in work:
                            submit([single])
                        continue
                    item, reps, _ = work[0]
                    if _infrastructure(e):   # not the subject's fault: stop, resume later
                        which = f"subject {item.id!r}" + (" and others" if len(work) > 1 else "")
                        raise RuntimeError(
                            f"the dask cluster failed while computing {which} "
                            f"({_one_line(_describe(e), 160)}); the finished rows are kept: "
                            "continue with resume (--resume)") from None
                    rows = _error_rows(item.id, reps, f"{FAILED_PREFIX} {_describe(e)}")
                future.release()
                on_rows(rows)
                for work in source:
                    submit(_with_recordings(work, reader))
                    break
        finally:
            stop.set()
            for future in pending:
                try:
                    future.cancel()
                except Exception:      # the client is gone with its scheduler
                    break

    def _watch(self, stop, poll=1.0):
        """While the batch runs: when the cluster has had no worker for the
        scheduler timeout, say so once on stderr (the batch keeps waiting for
        one; the finished rows are safe); again after workers came back and
        went."""
        since, said = None, False
        while not stop.wait(poll):
            try:
                count = len(self.client.nthreads())
            except Exception:                   # closing, or the scheduler is gone
                continue
            if count:
                since, said = None, False
                continue
            since = time.monotonic() if since is None else since
            if not said and time.monotonic() - since >= self.timeout and not stop.is_set():
                said = True
                tty = getattr(sys.stderr, "isatty", lambda: False)()
                sys.stderr.write(("\n" if tty else "")
                                 + f"nrm batch: no workers for {self.timeout:g} s; waiting "
                                 "\u2014 start a worker, or Ctrl-C and --resume later\n")
                sys.stderr.flush()

    def close(self):
        _restore_main(getattr(self, "hidden_main", None))
        if self.cluster is None:     # an existing cluster's workers: free the FMU sessions
            try:                     # (a local cluster's teardown hook does it there)
                self.client.run(dask_teardown, None, on_error="ignore", callback_timeout=5)
            except Exception:
                pass
        try:
            if self.own_client:
                self.client.close()
        finally:
            try:
                if self.cluster is not None:
                    self.cluster.close()
            finally:
                if self.scratch is not None:
                    shutil.rmtree(self.scratch, ignore_errors=True)


def _hide_fileless_main():
    """A main module with no file (a script read by ``python -``, its
    ``__file__`` "<stdin>") cannot be run again in the worker processes,
    which the spawn and forkserver start methods do with the parent's main
    file: its ``__file__`` is hidden while the local cluster lives. Returns
    what :func:`_restore_main` puts back (None: nothing hidden)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not isinstance(path, str) or os.path.isfile(path):
        return None
    try:
        del main.__file__
    except AttributeError:
        return None
    return main, path


def _quiet_resource_tracker():
    """Start multiprocessing's resource tracker (which the cluster's worker
    processes use) without its "leaked semaphore objects" warning: after a
    SIGKILL of this process it unlinks them itself, and the warning, on the
    user's terminal, asks nothing of anyone. Its other messages stay; a
    tracker already running is left as it is."""
    from multiprocessing import resource_tracker
    tracker = resource_tracker._resource_tracker
    if getattr(tracker, "_fd", None) is not None:
        return
    option = "ignore:resource_tracker:UserWarning"
    sys.warnoptions.append(option)     # the tracker inherits -W options
    try:
        tracker.ensure_running()
    finally:
        sys.warnoptions.remove(option)


def _restore_main(hidden):
    if hidden is not None:
        hidden[0].__file__ = hidden[1]


def _importing_main():
    """Whether this process is a new worker process importing the parent's main
    module (as the spawn and forkserver start methods do)."""
    import multiprocessing
    main = sys.modules.get("__main__")
    return (getattr(multiprocessing.current_process(), "_inheriting", False)
            or getattr(main, "__name__", "__main__") == "__mp_main__")


#: Modules a local cluster's fork server imports once for all its workers.
#: The last one puts back the SIGINT handler that :func:`_start_fork_server`
#: kept from the fork server during the imports, for the processes it forks.
WORKER_PRELOAD = ("distributed", "numpy", "scipy.optimize", "fmpy.fmi2",
                  "nrm.frontends.batch", "nrm.prediction", "nrm.experiments.mvc",
                  "nrm.frontends.fork_server_signals")


@contextlib.contextmanager
def _fast_worker_start():
    """Start the local workers from a fork server that has imported dask,
    numpy, scipy, fmpy and nrm once (instead of dask's default, spawn, where
    every worker process imports them anew: about 1 s each). Left alone
    where the platform has no fork server or the user configured another
    method."""
    import multiprocessing

    import dask
    key = "distributed.worker.multiprocessing-method"
    if (dask.config.get(key) != "spawn"
            or "forkserver" not in multiprocessing.get_all_start_methods()):
        yield
        return
    with dask.config.set({key: "forkserver"}):
        from distributed.utils import get_mp_context
        get_mp_context().set_forkserver_preload(list(WORKER_PRELOAD))
        _start_fork_server()
        yield


def _start_fork_server():
    """Start the fork server now, with SIGINT ignored, which it inherits: it is
    in the terminal's process group, and a Ctrl-C while it imports its
    modules would print its KeyboardInterrupt traceback (it ignores SIGINT
    itself only once they are imported). Its last import,
    :mod:`nrm.frontends.fork_server_signals`, puts the default handler back
    for the processes it forks when this process had it (the workers then
    ignore SIGINT through :func:`dask_setup`). A Ctrl-C in the few
    milliseconds of the start is lost. Left to multiprocessing outside the
    main thread, or when the fork server already runs."""
    import signal
    from multiprocessing import forkserver

    from nrm.frontends.fork_server_signals import ENVIRONMENT

    if threading.current_thread() is not threading.main_thread():
        return
    current = signal.getsignal(signal.SIGINT)
    if current is None:                  # a handler not set from Python: leave it
        return
    default = current is signal.default_int_handler
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    if default:
        os.environ[ENVIRONMENT] = "default"
    try:
        forkserver.ensure_running()
    finally:
        os.environ.pop(ENVIRONMENT, None)
        signal.signal(signal.SIGINT, previous)


#: dask's settings for a local cluster's scheduler, nanny and worker processes.
#: Their defaults wake each process's event loop every 10-20 ms (the
#: worker's sampling profiler, the tick that measures the loop's lag) and
#: every 100-500 ms (memory and system monitors); in a worker, each wake-up
#: takes the interpreter lock from the thread computing the subjects. On a
#: 2-core machine, warm 2-worker clusters gave a median marginal throughput
#: of 1.43x the single-process loop with dask's defaults and 1.75x with
#: these settings (so the defaults cost about 18 %; benchmarks/bench_batch.py
#: ``--dask-defaults`` compares the two on cold clusters). The batch has no
#: dashboard to feed the profiler; the memory limits are still watched, once
#: a second; a blocked event loop is still reported (after
#: ``distributed.admin.tick.limit``). Work stealing is off: the chunks are
#: queued at the scheduler, which hands them to the workers as they free
#: up, and moving a queued chunk to another worker gains nothing. The
#: scheduler and nannies take the settings as they start; the workers get
#: them as the nannies' ``config`` argument, so that a worker restarted
#: after a crash has them too. An existing cluster's settings are its own.
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.profile.interval": "1s",
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing": False,
}


@contextlib.contextmanager
def _quiet_diagnostics():
    """:data:`LOCAL_CLUSTER_CONFIG` while the local cluster starts; yields the
    settings it applies, for the workers' ``config``. A key that the user's
    dask configuration (a config file, an environment variable,
    ``dask.config.set``) sets to another value than dask's default is left
    as the user set it."""
    import dask

    defaults = dask.config.defaults
    ours = {}
    for key, value in LOCAL_CLUSTER_CONFIG.items():
        user = dask.config.get(key, None)
        default = _default_of(defaults, key)
        if user is None or user == default:
            ours[key] = value
    with dask.config.set(ours):
        yield ours


def _default_of(defaults, key):
    """The value of a dotted dask key in dask's own defaults (None if absent)."""
    import dask
    merged = {}
    for d in defaults:
        dask.config.update(merged, d)
    node = merged
    for part in key.split("."):
        if not isinstance(node, dict):
            return None
        node = node.get(part, node.get(part.replace("-", "_")))
    return node


def _restore_dask_defaults():
    """Put back dask's default settings that have gone missing, keeping every
    setting there is. A caller's ``with dask.config.set(...)`` around the
    first batch of a process drops, as it ends, the whole ``distributed``
    section registered inside it (the batch imports dask.distributed on
    first use); the next batch would fail on the missing keys."""
    import dask

    for defaults in dask.config.defaults:
        dask.config.update(dask.config.config, defaults, priority="old")


@contextlib.contextmanager
def _held_interrupt():
    """Hold a Ctrl-C (SIGINT) that comes while the local cluster starts (a
    second or two) until it has started: interrupted half-way, dask leaves
    a half-started cluster that fails again, with a traceback, as the
    process exits. Yields ``deliver()``, which hands a held Ctrl-C to the
    handler it would have reached (Python's KeyboardInterrupt, or a
    handler of the caller's); call it once the start has ended, either way.
    Held only when SIGINT has a handler set from Python (an ignored one
    stays ignored), and only in the main thread. A third Ctrl-C goes
    through at once (a start that hangs can still be interrupted)."""
    import signal

    count, previous = [0], None

    def hold(signum, frame):
        count[0] += 1
        if count[0] >= 3:
            count[0] = 0
            previous(signum, frame)

    def deliver():
        if count[0]:
            count[0] = 0
            previous(signal.SIGINT, None)

    if (threading.current_thread() is threading.main_thread()
            and callable(signal.getsignal(signal.SIGINT))):
        previous = signal.signal(signal.SIGINT, hold)
    try:
        yield deliver
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def _unknown_host(e):
    """Whether a connection failed because the host name could not be resolved."""
    import socket
    text = str(e)
    return isinstance(e, socket.gaierror) or any(
        s in text for s in ("Name or service not known", "nodename nor servname",
                            "getaddrinfo failed", "No address associated with hostname",
                            "Temporary failure in name resolution"))


def _scheduler_address(address):
    """``tcp://HOST:PORT``, ``HOST:PORT`` or a scheduler file -> the address to
    connect to; a missing file or a port out of range is a ValueError at once."""
    import json

    if "://" not in address:
        host, sep, port = address.rpartition(":")
        if not (sep and port.isdigit()):          # not HOST:PORT: a scheduler file
            path = Path(address)
            if not path.is_file():
                raise ValueError(f"scheduler file {address} not found; allowed: "
                                 "tcp://HOST:PORT or a dask scheduler file")
            try:
                found = json.loads(path.read_text())["address"]
            except (OSError, ValueError, KeyError, TypeError):
                raise ValueError(f"scheduler file {address} is not a dask scheduler file "
                                 "(no address in it)") from None
            return _scheduler_address(str(found))
        address = "tcp://" + address
    scheme, _, rest = address.partition("://")
    if scheme in ("http", "https"):
        raise ValueError(f"scheduler = {address!r}: {scheme}:// is not a dask scheduler's "
                         "address (a dashboard's URL?); allowed: tcp://HOST:PORT (the "
                         "scheduler's port, 8786 by default) or a dask scheduler file")
    _, sep, port = rest.rpartition(":")
    if scheme in ("tcp", "tls") and not (sep and port.isdigit() and 1 <= int(port) <= 65535):
        raise ValueError(f"scheduler = {address!r}: the port is missing or out of range; "
                         "allowed: tcp://HOST:PORT with PORT in 1-65535")
    return address


async def _probe(address, timeout):
    """One dask handshake with the scheduler at ``address``, within ``timeout``
    (distributed's own connect retries a refused port until its timeout and
    waits for the handshake's answer without one)."""
    import asyncio

    from distributed.comm.addressing import parse_address
    from distributed.comm.registry import get_backend

    scheme, loc = parse_address(address)
    connector = get_backend(scheme).get_connector()
    try:
        comm = await asyncio.wait_for(connector.connect(loc, deserialize=True), timeout)
    except asyncio.TimeoutError:
        raise TimeoutError(f"no answer in {timeout:g} s") from None
    except OSError as e:
        if "refused" in str(e).lower():
            raise ConnectionRefusedError("connection refused") from None
        raise
    try:
        await asyncio.wait_for(comm.write(comm.handshake_info()), timeout)
        answer = await asyncio.wait_for(comm.read(), timeout)
        if not isinstance(answer, dict):
            raise ValueError(answer)
    except asyncio.TimeoutError:
        raise TimeoutError("a server accepts the connection but does not answer; is it "
                           "the dashboard port or another service?") from None
    except Exception:
        raise _NotDask() from None
    finally:
        comm.abort()


class _NotDask(Exception):
    pass


def _bounded(task, seconds):
    """``task()`` in a daemon thread, waiting at most ``seconds``: returns its
    result or raises its exception; ``None, True`` if it is still running
    (its later result, a Client, is then closed)."""
    box, lock = {}, threading.Lock()

    def target():
        try:
            value, error = task(), None
        except BaseException as e:            # noqa: BLE001 - handed to the caller
            value, error = None, e
        with lock:
            if box.get("abandoned"):
                if value is not None:
                    with contextlib.suppress(Exception):
                        value.close()
                return
            box["value"], box["error"] = value, error

    thread = threading.Thread(target=target, name="nrm-batch-connect", daemon=True)
    thread.start()
    thread.join(seconds)
    with lock:
        if "error" not in box:
            box["abandoned"] = True
            return None, True
    if box["error"] is not None:
        raise box["error"]
    return box["value"], False


def _connect(address, timeout, check):
    """A Client of the scheduler at ``address`` (URL or scheduler file), checked
    by ``check(client, seconds_left)``; the whole connection takes at most
    ``timeout`` (plus about a second) whatever the other side does."""
    import asyncio

    given = address
    address = _scheduler_address(address)
    deadline = time.monotonic() + timeout
    stage = ["connect"]

    def connect():
        from dask.distributed import Client
        if address.startswith("tcp://"):      # (TLS needs the user's security config)
            asyncio.run(_probe(address, timeout))
        stage[0] = "client"
        client = Client(address, timeout=max(deadline - time.monotonic(), 0.5))
        try:
            stage[0] = "check"
            check(client, max(deadline - time.monotonic(), 0.1))
        except BaseException:
            client.close()
            raise
        return client

    advice = "start one with 'dask scheduler', or leave out the scheduler for a local cluster"
    try:
        client, late = _bounded(connect, timeout + 1.0)
    except ConnectionRefusedError:
        raise OSError(f"no dask scheduler at {given}: the connection is refused; "
                      f"{advice}") from None
    except _NotDask:
        raise OSError(f"the server at {given} does not speak the dask protocol (is it "
                      "the dashboard port?); give the scheduler's address, "
                      "tcp://HOST:8786 by default") from None
    except (OSError, TimeoutError) as e:
        if _unknown_host(e):
            raise OSError(f"the host of {given} could not be resolved ({_one_line(e, 120)}); give "
                          "the scheduler's host name or IP address") from None
        raise OSError(f"no dask scheduler answers at {given} within {timeout:g} s "
                      f"({_one_line(e, 120)}); {advice}") from None
    except (RuntimeError, ValueError):
        raise
    except Exception as e:
        raise ValueError(f"scheduler = {given!r} cannot be used: {_describe(e)}; allowed: "
                         "tcp://HOST:PORT or a dask scheduler file") from None
    if late:
        if stage[0] == "check":
            raise RuntimeError(f"the dask scheduler at {given} answers, but its workers "
                               f"did not within {timeout:g} s")
        raise OSError(f"no dask scheduler answers at {given} within {timeout:g} s (a "
                      "server accepts the connection but does not answer; is it the "
                      f"dashboard port or another service?); {advice}")
    return client


def _with_recordings(work, reader):
    """Read each subject's recording on the client, so workers need no files;
    an unreadable one becomes its message."""
    out = []
    for item, reps in work:
        recording = None
        if item.recording is not None and not item.error:
            try:
                recording = reader(item.recording)
            except Exception as e:   # one bad recording never stops the batch
                text = (e.strerror if isinstance(e, OSError) and e.strerror else str(e)
                        if isinstance(e, (OSError, ValueError)) else
                        f"{type(e).__name__}: {e} (an unexpected error reading it)")
                recording = f"mvc_csv {item.recording} cannot be read: {text}"
        out.append((item, reps, recording))
    return out


def chunk_rows(rows, workers):
    """The chunk size rule: about ``CHUNKS_PER_WORKER`` chunks per worker,
    each of ``MIN_CHUNK_ROWS`` to ``MAX_CHUNK_ROWS`` rows (subject x N)."""
    target = math.ceil(rows / (CHUNKS_PER_WORKER * max(1, workers)))
    return max(MIN_CHUNK_ROWS, min(MAX_CHUNK_ROWS, target))


def _chunks(todo, size):
    work, n = [], 0
    for item, reps in todo:
        work.append((item, reps))
        n += len(reps)
        if n >= size:
            yield work
            work, n = [], 0
    if work:
        yield work


# --- the batch ---------------------------------------------------------------------

def run_batch(cohort, reps=10, method="both", workers=None, scheduler=None, output=None,
              resume=False, force=False, progress=False, fmu=None,
              scheduler_timeout=SCHEDULER_TIMEOUT, recording_reader=None, summary=None,
              recording_options=None):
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
        another method (seen in the columns its ok rows fill) is refused
        (ValueError); more N than then is fine (only they are computed).
    force : bool
        Overwrite an existing ``output`` (without it, and without
        ``resume``, an existing file is an error).
    progress : bool
        Show a progress bar on stderr if it is a terminal.
    fmu : str or Path, optional
        The LumbarExtensor FMU (default: :func:`nrm.fmi.cache.fmu_path`,
        i.e. ``NRM_FMU`` or the built cache); its bytes go to the workers.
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
        this at its top level.

    Notes
    -----
    In a script, call this under ``if __name__ == "__main__":``: the local
    cluster's worker processes import the script's main module again, and
    an unguarded call would start a cluster in each of them (it is refused
    with a RuntimeError saying so).
    """
    started = time.monotonic()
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
    items, has_fit = _load_cohort(cohort)
    if len(items) * len(reps) > MAX_ROWS:
        raise ValueError(f"{len(items)} subjects x {len(reps)} values of N = "
                         f"{len(items) * len(reps)} rows; allowed: at most {MAX_ROWS}")
    columns = _columns(has_fit)
    reader = recording_reader or read_recording
    options = dict(recording_options or {})
    unknown = sorted(set(options) - {"sheet", "contraction", "filter_hz"})
    if unknown:
        raise ValueError(f"recording_options: unknown key(s) {', '.join(map(str, unknown))}; "
                         "allowed: sheet, contraction, filter_hz")
    if options.get("sheet") is not None and recording_reader is None:
        def reader(path, sheet=options["sheet"]):      # of the workbooks only
            from nrm.experiments.recording import read_recording as read
            return read(path, sheet=sheet if str(path).lower().endswith(".xlsx") else None)
    fit_options = tuple((k, options[k]) for k in ("contraction", "filter_hz")
                        if options.get(k) is not None)
    if fit_options:
        from dataclasses import replace
        items = [replace(it, fit_options=fit_options) if it.recording else it for it in items]

    existing = []
    fresh = True
    if output is not None:
        output = Path(output)
        if isinstance(cohort, (str, os.PathLike)) and _same_file(output, cohort):
            raise ValueError(f"output = {str(output)!r} is the cohort file; give another file")
        if output.is_dir():
            raise ValueError(f"output = {str(output)!r} is a folder; give a file name")
        if not output.parent.is_dir():
            raise ValueError(f"output = {str(output)!r}: folder {output.parent} does not exist")
        if output.exists():
            if resume:
                existing, length = _read_results(output, columns)
                fresh = length == 0
                _check_resume(output, existing, items, reps, method)
            elif not force:
                raise ValueError(f"output = {str(output)!r} exists; continue it with resume "
                                 "(--resume) or overwrite it with force (--force)")

    # Rows whose computation failed for a reason not the subject's (an older
    # run's infrastructure failure) are computed again.
    done = {(r.id, r.reps): r for r in existing
            if not (r.status == "error" and r.message.startswith(FAILED_PREFIX))}
    todo = []
    for item in items:
        missing = tuple(n for n in reps if (item.id, n) not in done)
        if missing:
            todo.append((item, missing))
    total = sum(len(m) for _, m in todo)

    # Row-level errors found while reading the cohort need no worker.
    bad = [(it, m) for it, m in todo if it.error]
    todo = [(it, m) for it, m in todo if not it.error]
    new_rows = []
    writer = engine = None
    bar = Progress(total) if progress else Progress(total, stream=_Quiet())
    try:
        if todo:          # first the FMU and the cluster: a failure leaves no file
            data = sha = None
            if method != "closed-form":
                import hashlib
                if fmu is None:
                    from nrm.fmi.cache import fmu_path
                    fmu = fmu_path()
                data = Path(fmu).read_bytes()
                sha = hashlib.sha256(data).hexdigest()
            if workers == 0:
                engine = _Serial()
            else:
                count = None if scheduler is not None else (workers or _default_workers())
                if count is not None:
                    bar.note(f"nrm batch: starting {count} worker{'s' if count != 1 else ''}"
                             "\u2026")
                elif isinstance(scheduler, (str, os.PathLike)):
                    bar.note(f"nrm batch: connecting to {scheduler}\u2026")
                engine = _Dask(count, scheduler, float(scheduler_timeout))
            engine.chunk = chunk_rows(total, engine.workers)
            bar.begin()
        if output is not None and (todo or bad or fresh):
            writer = _Writer(output, columns, fresh, truncate=force)

        def on_rows(rows, computed=True):
            if writer is not None:
                writer.append(rows)
            new_rows.extend(rows)
            bar.update(len(rows), computed=computed)

        if bad:
            on_rows([r for it, m in bad for r in _error_rows(it.id, m, it.error)],
                    computed=False)
        if todo:
            engine.run(_chunks(todo, engine.chunk), method, (sha, data), on_rows, reader)
    finally:
        bar.close()
        try:
            if engine is not None:
                engine.close()
        finally:
            if writer is not None:
                writer.close()

    for row in new_rows:
        done[(row.id, row.reps)] = row
    ordered = [done[(it.id, n)] for it in items for n in reps if (it.id, n) in done]
    keys = {(it.id, n) for it in items for n in reps}
    others = [r for r in existing if (r.id, r.reps) not in keys]
    # Rewritten in cohort order when rows were added, or when a resume finds
    # every row there but not in that order (or with duplicates, partial lines).
    if output is not None and (new_rows or existing != ordered + others):
        _rewrite_sorted(output, columns, ordered + others)
    if summary is not None:
        summary.append(BatchSummary(
            rows=len(ordered), computed=len(new_rows), resumed=len(ordered) - len(new_rows),
            errors=sum(r.status == "error" for r in ordered),
            workers=0 if engine is None or isinstance(engine, _Serial) else engine.workers,
            chunk_rows=getattr(engine, "chunk", 0) if engine else 0,
            seconds=time.monotonic() - started))
    return ordered


def _ranges(numbers):
    """Sorted ints as a --reps text: 1-3,7."""
    out, numbers = [], sorted(numbers)
    for n in numbers:
        if out and n == out[-1][1] + 1:
            out[-1][1] = n
        else:
            out.append([n, n])
    return ",".join(f"{a}-{b}" if b > a else f"{a}" for a, b in out)


def _check_resume(output, existing, items, reps, method):
    """Refuse to resume ``output`` if its rows come from another batch: ids not
    in this cohort, N this batch does not ask for, or another method (seen in
    the columns its ok rows fill). More N than before is fine: only they are
    computed."""
    what = []
    ids = {it.id for it in items}
    strangers = sorted({r.id for r in existing} - ids)
    if strangers:
        shown = ", ".join(strangers[:3]) + (f" and {len(strangers) - 3} more"
                                            if len(strangers) > 3 else "")
        what.append(f"it has rows of ids not in this cohort ({shown})")
    other = {r.reps for r in existing} - set(reps)
    if other:
        what.append(f"it has N = {_ranges(other)}, which this batch (reps {_ranges(reps)}) "
                    "does not ask for")
    filled = {("closed-form" if r.simulated_kg is None else
               "simulate" if r.closed_form_kg is None else "both")
              for r in existing if r.status == "ok"}
    if filled - {method}:
        what.append(f"its rows were computed with method {', '.join(sorted(filled))}, this "
                    f"batch asks for {method}")
    if what:
        raise ValueError(f"cannot resume {output}: {'; '.join(what)}; resume with the same "
                         "cohort and options, or give another output file (or --force)")


class _Quiet:
    def isatty(self):
        return False


def _same_file(a, b):
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False
