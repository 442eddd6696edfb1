"""The registry of processes a test starts at once: what a test leaves
running is killed and reaped, what has ended is only forgotten."""

import subprocess
import sys

from spawned import reap, spawned


def test_a_process_left_running_is_killed_and_reaped():
    done = spawned(subprocess.Popen([sys.executable, "-c", "pass"]))
    done.wait()
    hanging = spawned(subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"]))
    assert reap() == 1
    assert hanging.returncode is not None and hanging.returncode != 0
    assert reap() == 0
