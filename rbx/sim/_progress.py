"""A dependency-free progress display for long sweeps and fits."""

from __future__ import annotations

import sys
import time


def _fmt_time(s: float) -> str:
    if s != s or s == float("inf"):
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class Progress:
    """Report ``done/total``, the rate and the time left on stderr.

    On a terminal the line is redrawn in place; otherwise a line is printed at
    most every ``interval`` seconds (and at the end), so logs stay short.

    Example::

        with rbx.sim.Progress(total=n, desc="sweep", unit="traj") as bar:
            for chunk in chunks:
                ...
                bar.update(len(chunk))
    """

    def __init__(
        self, total: int, *, desc: str = "", unit: str = "it", interval: float = 2.0, stream=None
    ):
        self.total = int(total)
        self.desc = desc
        self.unit = unit
        self.interval = interval
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self.start = time.perf_counter()
        self._last = -float("inf")
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, n: int = 1):
        """Advance by ``n`` units and redraw if due."""
        self.done += int(n)
        now = time.perf_counter()
        if now - self._last >= (0.1 if self._tty else self.interval) or self.done >= self.total:
            self._last = now
            self._draw(now)

    def _draw(self, now: float, end: str | None = None):
        elapsed = now - self.start
        rate = self.done / elapsed if elapsed > 0 else float("nan")
        left = (self.total - self.done) / rate if rate and rate == rate else float("nan")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        line = (
            f"{self.desc}: {self.done}/{self.total} {self.unit} ({pct:5.1f}%) "
            f"{rate:,.0f} {self.unit}/s, elapsed {_fmt_time(elapsed)}, left {_fmt_time(left)}"
        )
        if self._tty:
            self.stream.write("\r" + line + ("\n" if end else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self):
        """Draw the final line."""
        if self._tty:
            self._draw(time.perf_counter(), end="\n")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
