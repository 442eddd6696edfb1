"""The engines of a batch: this process, or a dask cluster (local or existing).

An engine runs the chunks of a batch and hands each chunk's rows back as
they arrive. Chunks: the pending rows (one per subject and N) are cut into
chunks of whole subjects (:func:`chunk_rows`); with dask, at most ``2
workers + 2`` chunks are in flight; a chunk that fails is rerun subject by
subject, and a cluster's failure stops the batch (the finished rows are
kept for a resume).
"""

import math
import os
import shutil
import sys
import tempfile
import threading
import time

from nrm.frontends.batch_local import (
    quiet_client_logs, restore_dask_defaults, restore_main, start_local_cluster,
)
from nrm.frontends.batch_remote import connect
from nrm.frontends.batch_rows import FAILED_PREFIX, error_rows
from nrm.frontends.batch_work import (
    compute_chunk, compute_packed, dask_teardown, describe, infrastructure, noted_rows,
    other_build, raise_if_interrupted, watch_signals,
    PROTOCOL, pack_work, unpack_rows, worker_version,
)

#: Chunk rule: about this many chunks per worker ...
CHUNKS_PER_WORKER = 8
#: ... of at least this many rows (subject x N) ...
MIN_CHUNK_ROWS = 20
#: ... and at most this many: bounds for rows of the Python FMU's cost (a
#: simulated 10-RM, about 2 ms); cheaper rows make proportionally larger
#: chunks (ROW_COST), so that a chunk's fixed cost (scheduling, transfer)
#: stays small against its work.
MAX_CHUNK_ROWS = 500
#: Each worker's first chunk is this fraction of the others (1 / this), at
#: least MIN_CHUNK_ROWS / cost rows (:func:`first_chunk_rows`).
FIRST_CHUNK_SHARE = 4
#: A row's compute time relative to a simulated row through the Python FMU,
#: by the FMU kind simulating it ("closed-form": no FMU). Measured
#: (benchmarks/bench_fmu_kinds.py): the native FMU's 10-RM takes about a
#: sixth of the Python FMU's, the closed form about a hundredth.
ROW_COST = {"python": 1.0, "native": 1 / 6, "closed-form": 1 / 100}


def default_workers():
    """The local cluster's default size: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class Serial:
    """In-process engine (``workers=0``): the chunks one after another."""

    workers = 1

    def run(self, chunks, method, fmu, on_rows, reader, noted="", columns=None):
        for work in chunks:
            on_rows(compute_chunk(with_recordings(work, reader), method, *fmu, None, noted))

    def close(self):
        pass


class Dask:
    """A dask.distributed client on a local cluster or an existing scheduler."""

    def __init__(self, workers, scheduler, timeout):
        import dask.distributed  # noqa: F401  (imported before the connection's clock starts)

        restore_dask_defaults()
        self.restore_logs = quiet_client_logs()     # restored in close()
        self.cluster = None
        self.scratch = None
        self.own_client = True
        self.timeout = timeout
        if scheduler is not None and not isinstance(scheduler, (str, os.PathLike)):
            self.client = scheduler          # a Client of the caller's
            self.own_client = False
        elif scheduler is not None:
            where = str(scheduler)
            self.client = connect(where, timeout,
                                  lambda client, left: self._check_workers(where, left, client))
        else:
            self.cluster, self.client, self.hidden_main = start_local_cluster(workers)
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
            versions = client.run(worker_version)
        except Exception as e:
            raise RuntimeError(f"the workers of {where} cannot run nrm (install nrm "
                               f"{nrm.__version__} there): {describe(e)}") from None
        ours = (nrm.__version__, PROTOCOL)
        odd = {w: v for w, v in versions.items() if tuple(_listed(v)) != ours}
        if odd:
            named = ", ".join(sorted(odd)[:3]) + (" and others" if len(odd) > 3 else "")
            other = sorted({_shown(v) for v in odd.values()})
            same = all(_listed(v)[0] == nrm.__version__ for v in odd.values())
            raise RuntimeError(
                f"the workers {named} of {where} have nrm {', '.join(other)}, this is nrm "
                f"{_shown(ours)}; " + ("another build of the same version, whose batch tasks "
                                      "differ: install this nrm there" if same else
                                      "install the same version"))

    def run(self, chunks, method, fmu, on_rows, reader, noted="", columns=None):
        from dask.distributed import as_completed

        window = 2 * self.workers + 2
        pending = {}                   # future -> work
        done = as_completed()
        token = os.urandom(4).hex()
        count = [0]

        def submit(work):
            count[0] += 1
            future = self.client.submit(compute_packed, pack_work(work), method, *fmu,
                                        self.scratch, noted, columns, protocol=PROTOCOL,
                                        pure=False,
                                        key=f"nrm-batch-{token}-{count[0]}")
            pending[future] = work
            done.add(future)

        source = iter(chunks)
        for work in source:
            submit(with_recordings(work, reader))
            if len(pending) >= window:
                break
        stop = threading.Event()
        threading.Thread(target=self._watch, args=(stop,), name="nrm-batch-watch",
                         daemon=True).start()
        # A Ctrl-C or SIGTERM whose exception was swallowed where it landed (a
        # local scheduler's garbage-collection callback runs in this thread and
        # ignores exceptions) is raised again as the next chunk arrives.
        with watch_signals():
            try:
                for future in done:
                    raise_if_interrupted()
                    work = pending.pop(future)
                    try:
                        rows, text = unpack_rows(future.result())
                    except Exception as e:
                        rows, text = _failed(e, work, noted), None
                        if rows is None:                    # rerun subject by subject
                            for single in work:
                                submit([single])
                            continue
                    future.release()
                    on_rows(rows, text)
                    for work in source:
                        submit(with_recordings(work, reader))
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
        restore_main(getattr(self, "hidden_main", None))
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
                try:
                    if self.scratch is not None:
                        shutil.rmtree(self.scratch, ignore_errors=True)
                finally:
                    restore = getattr(self, "restore_logs", None)
                    if restore is not None:
                        restore()


def _failed(e, work, noted):
    """The rows of a chunk ``work`` whose task raised ``e``: None when the
    chunk is to be rerun subject by subject (a chunk of several whose
    failure may be one subject's: a chunk whose workers died may hold one
    that kills them), else the one subject's error rows; RuntimeError when
    the failure is the cluster's (a lost connection, a cancelled task, a
    worker of another build): the batch stops, the finished rows kept."""
    lost = infrastructure(e) and type(e).__name__ != "KilledWorker"
    if len(work) > 1 and not lost:
        return None
    item, reps, _ = work[0]
    said = " ".join(describe(e).split())
    if other_build(e):
        raise RuntimeError(f"a worker of another build of nrm joined the dask cluster during "
                           f"the batch ({said}); stop it or install this nrm there; the "
                           "finished rows are kept: continue with --resume") from None
    if infrastructure(e):   # not the subject's fault: stop, resume later
        which = f"subject {item.id!r}" + (" and others" if len(work) > 1 else "")
        raise RuntimeError(f"the dask cluster failed while computing {which} ({said}); the "
                           "finished rows are kept: continue with --resume") from None
    return noted_rows(error_rows(item.id, reps, f"{FAILED_PREFIX} {describe(e)}"), item, noted)


def _listed(version):
    """A worker's :func:`worker_version` answer as a list (an older worker's: the
    version text alone)."""
    return [version] if isinstance(version, str) else list(version)


def _shown(version):
    """A worker's :func:`worker_version` answer as text, e.g. ``0.1.0 (batch protocol 2)``."""
    parts = _listed(version)
    return f"{parts[0]} (batch protocol {parts[1] if len(parts) > 1 else 1})"


def with_recordings(work, reader):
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


def chunk_rows(rows, workers, cost=1.0):
    """The chunk size rule: about ``CHUNKS_PER_WORKER`` chunks per worker,
    each of ``MIN_CHUNK_ROWS / cost`` to ``MAX_CHUNK_ROWS / cost`` rows
    (subject x N), where ``cost`` is a row's compute time relative to the
    Python FMU's (see :data:`ROW_COST`). :func:`chunks_of` starts below it
    and ends below it (:func:`first_chunk_rows`, the guided end)."""
    target = math.ceil(rows / (CHUNKS_PER_WORKER * max(1, workers)))
    return max(math.ceil(MIN_CHUNK_ROWS / cost), min(math.ceil(MAX_CHUNK_ROWS / cost), target))


def first_chunk_rows(size, cost=1.0):
    """The rows of each worker's first chunk for chunks of ``size`` rows: a
    quarter of them, at least ``MIN_CHUNK_ROWS / cost`` (at most ``size``),
    so that the first rows, and the progress bar's rate, come early."""
    return min(size, max(math.ceil(MIN_CHUNK_ROWS / cost), math.ceil(size / FIRST_CHUNK_SHARE)))


def chunks_of(todo, size, workers=1, first=None):
    """``todo`` ((item, reps) pairs) in chunks of whole subjects, each cut when it
    has reached its target of rows (subject x N):

    * the first ``workers`` chunks: ``first`` rows (default ``size``), one
      small chunk per worker, so that rows arrive early;
    * then ``size`` rows;
    * near the end (guided), the rows left divided by ``2 workers``, but not
      below ``first``: the chunks shrink as the batch ends, so that the
      workers finish at about the same time instead of one of them computing
      a last whole chunk alone.

    Every subject is in exactly one chunk, in order."""
    first = size if first is None else max(1, min(first, size))
    workers = max(1, workers)
    left = sum(len(reps) for _, reps in todo)
    work, n, count = [], 0, 0
    target = first
    for item, reps in todo:
        work.append((item, reps))
        n += len(reps)
        if n >= target:
            yield work
            left -= n
            count += 1
            work, n = [], 0
            target = first if count < workers else max(
                first, min(size, math.ceil(left / (2 * workers))))
    if work:
        yield work
