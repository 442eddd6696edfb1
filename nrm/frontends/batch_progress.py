"""The batch's progress bar on a terminal: rows done, rate [rows/s], time left."""

import sys
import time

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
