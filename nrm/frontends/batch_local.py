"""The local cluster of a batch: worker processes on this machine.

Started from a fork server that has imported the heavy modules once, with
dask's fine-grained diagnostics coarsened (:data:`LOCAL_CLUSTER_CONFIG`),
a Ctrl-C held while it starts, and the caller's main module hidden when
it has no file (:func:`start_local_cluster`).
"""

import contextlib
import logging
import os
import sys
import threading

from nrm.frontends.batch_work import describe
from nrm.limits import limit

#: Largest local cluster [worker processes] (``batch_workers``).
MAX_LOCAL_WORKERS = limit("batch_workers").hi


def hide_fileless_main():
    """A main module with no file (a script read by ``python -``, its
    ``__file__`` "<stdin>") cannot be run again in the worker processes,
    which the spawn and forkserver start methods do with the parent's main
    file: its ``__file__`` is hidden while the local cluster lives. Returns
    what :func:`restore_main` puts back (None: nothing hidden)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not isinstance(path, str) or os.path.isfile(path):
        return None
    try:
        del main.__file__
    except AttributeError:
        return None
    return main, path


def quiet_resource_tracker():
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


def restore_main(hidden):
    """Put back what :func:`hide_fileless_main` hid."""
    if hidden is not None:
        hidden[0].__file__ = hidden[1]


def importing_main():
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
                  "nrm.frontends.batch_work", "nrm.prediction", "nrm.experiments.mvc",
                  "nrm.frontends.fork_server_signals")


@contextlib.contextmanager
def fast_worker_start():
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
def quiet_diagnostics():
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


#: distributed's loggers that, when the scheduler goes away mid-batch, print
#: tens of lines of tracebacks (reconnection attempts, cancelled futures)
#: before the batch's own one-line message.
CLIENT_LOGGERS = ("distributed.client", "distributed.comm", "distributed.core",
                  "distributed.batched", "distributed.utils")


def quiet_client_logs():
    """Silence :data:`CLIENT_LOGGERS` below CRITICAL while the batch's client
    runs; returns the function that puts their levels back. A logger the
    user made more talkative than dask's defaults (INFO or DEBUG, to see
    the client's messages) is left as the user set it."""
    quieted = {}
    for name in CLIENT_LOGGERS:
        log = logging.getLogger(name)
        if log.level == logging.NOTSET or log.level >= logging.WARNING:
            quieted[log] = log.level
            log.setLevel(logging.CRITICAL)

    def restore():
        for log, level in quieted.items():
            if log.level == logging.CRITICAL:
                log.setLevel(level)
    return restore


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


def restore_dask_defaults():
    """Put back dask's default settings that have gone missing, keeping every
    setting there is. A caller's ``with dask.config.set(...)`` around the
    first batch of a process drops, as it ends, the whole ``distributed``
    section registered inside it (the batch imports dask.distributed on
    first use); the next batch would fail on the missing keys."""
    import dask

    for defaults in dask.config.defaults:
        dask.config.update(dask.config.config, defaults, priority="old")


@contextlib.contextmanager
def held_interrupt():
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


def start_local_cluster(workers):
    """A local cluster of ``workers`` processes (one thread each) and its
    client: ``(cluster, client, hidden)``, where ``hidden`` is for
    :func:`restore_main` once the cluster has stopped. A Ctrl-C while it
    starts is delivered once it has started (or failed); a worker process
    that is only re-importing the caller's main module stops quietly."""
    from dask.distributed import Client, LocalCluster

    if importing_main():
        # A worker process re-importing the script that called us at
        # its top level: stop here, quietly; the caller reports it.
        raise SystemExit(1)
    hidden = hide_fileless_main()
    quiet_resource_tracker()
    deliver = cluster = None
    try:
        # The fork server starts first (with SIGINT ignored), then a
        # Ctrl-C is held while the cluster starts.
        with fast_worker_start(), held_interrupt() as deliver, \
                quiet_diagnostics() as settings:
            cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True,
                dashboard_address=None, worker_dashboard_address=None,
                silence_logs=logging.CRITICAL, preload=["nrm.frontends.batch_work"],
                config=settings,        # the worker processes', restarts too
                # No dashboard; its HTTP server (always started) on any free
                # port, not 8787, which another cluster may hold.
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        deliver()            # a Ctrl-C while it started
        return cluster, Client(cluster), hidden
    except BaseException as e:
        restore_main(hidden)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()
        elif deliver is not None:
            deliver()        # a Ctrl-C meanwhile wins over the failure
        if cluster is not None or not isinstance(e, Exception) \
                or "failed to start" not in str(e):
            raise
        raise RuntimeError(
            f"the local cluster's worker processes failed to start ({describe(e)}); "
            "in a script, put the run_batch call under "
            "'if __name__ == \"__main__\":' (each worker process imports the "
            "script's main module again)") from None
