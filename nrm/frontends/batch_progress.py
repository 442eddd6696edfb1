"""The batch's progress bar on a terminal: rows done, rate [rows/s], time left.

The bar itself is tqdm's (drawing, terminal width, refresh); what is the
batch's own is the rate it shows (:meth:`Progress.rate`): counted from the
first chunk that arrives, so that the workers' start and their first FMU
load do not drag the estimate down, and without the rows that needed no
worker (the row-level errors the client finds itself: a duplicate or
missing id, a line of too many cells, a recording that cannot be read;
a cell out of range is found by the worker that checks the row).
"""

import sys
import time

#: The progress bar's rate counts from the first chunk once this much later [s].
MIN_RATE_SPAN = 1.0
#: tqdm's line: the batch's rate and time left go in its postfix.
BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} rows{postfix}"


class Progress:
    """A one-line progress bar (tqdm): rows done, rate [rows/s] and time left.

    Shown on ``stream`` (default stderr) only if it is a terminal; at most
    every ``interval`` seconds.
    """

    def __init__(self, total, stream=None, interval=0.1):
        from tqdm import tqdm

        self.stream = sys.stderr if stream is None else stream
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.total = total
        self.done = 0
        self.interval = interval
        self.start = time.monotonic()
        self.first = None           # (time, rows) when the first chunk arrived
        self.skipped = 0            # rows that needed no worker (errors the client found)
        self._last = -float("inf")
        self._bar = tqdm(total=total, file=self.stream, desc="nrm batch", unit="rows",
                         bar_format=BAR_FORMAT, disable=not self.enabled, mininterval=0.0,
                         maxinterval=float("inf"), miniters=0, leave=True, delay=0.0,
                         **_screen(self.stream))

    def note(self, text):
        """A text shown until the first rows arrive (e.g. while the cluster starts)."""
        if self.enabled:
            self._bar.set_description_str(text, refresh=True)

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

    def postfix(self, now):
        """The bar's rate [rows/s] and time left, e.g. ``25.0 rows/s, 00:04 left``."""
        from tqdm import tqdm

        rate = self.rate(now)
        left = (tqdm.format_interval((self.total - self.done) / rate)
                if self.done and rate > 0 else "?")
        return f"{rate:.1f} rows/s, {left} left"

    def update(self, n, now=None, computed=True):
        """``n`` more rows done; ``computed=False`` for rows that needed no
        worker (a row-level error the client found): counted, but not in
        the rate."""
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
            self._bar.set_description_str("nrm batch", refresh=False)
            self._bar.set_postfix_str(self.postfix(now), refresh=False)
            self._bar.update(self.done - self._bar.n)
            self._bar.refresh()

    def close(self):
        self._bar.close()


def _screen(stream):
    """tqdm's ``ncols`` and ``nrows`` for a terminal that reports a size of 0
    (a fresh pseudo-terminal): 80 x 24 (tqdm would draw an empty bar, or
    none, as beyond the screen); nothing where the size is known."""
    import os
    try:
        size = os.get_terminal_size(stream.fileno())
    except (AttributeError, OSError, ValueError):
        return {}
    return {} if size.columns and size.lines else {"ncols": size.columns or 80,
                                                    "nrows": size.lines or 24}
