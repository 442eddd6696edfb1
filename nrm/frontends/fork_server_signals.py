"""The last module a local cluster's fork server imports (see
``WORKER_PRELOAD`` in :mod:`nrm.frontends.batch_local`).

The batch starts the fork server with SIGINT ignored, so that a Ctrl-C in
the terminal (which reaches the whole process group) does not interrupt
its imports with a traceback. The fork server hands the SIGINT handler it
finds after its imports to every process it forks, also to those of other
libraries or of the user's code in the same process; this module puts
Python's default handler back there when the process that started the
fork server had it (the environment variable says so), before the fork
server ignores SIGINT for itself. The cluster's workers ignore SIGINT
anyway (``dask_setup`` in :mod:`nrm.frontends.batch_work`).
"""

import os
import signal
import threading

#: Set (to "default") in the fork server's environment by the batch when the
#: starting process had Python's default SIGINT handler.
ENVIRONMENT = "NRM_FORK_SERVER_SIGINT"

if (os.environ.pop(ENVIRONMENT, None) == "default"
        and threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is signal.SIG_IGN):
    signal.signal(signal.SIGINT, signal.default_int_handler)
