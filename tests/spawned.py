"""Processes a test starts to run at once (engines, examples, packers): each
is registered here, and whatever is still running when the test ends (an
assertion failed before its turn to be waited for) is killed and reaped by
the ``reap_spawned`` fixture of tests/conftest.py."""

_running = []


def spawned(proc):
    """Register ``proc`` (a subprocess.Popen) for this test; returns it."""
    _running.append(proc)
    return proc


def reap():
    """Kill and wait for every registered process still running; forget all.
    Returns how many were still running."""
    left = 0
    while _running:
        proc = _running.pop()
        if proc.poll() is None:
            left += 1
            proc.kill()
            proc.wait()
    return left
