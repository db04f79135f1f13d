"""A progress bar with rate and ETA on stderr (for ``stabmon build-table``).

On a terminal the bar redraws in place at most every ``min_interval`` s; on a
pipe or file it prints a plain line at most every ``log_interval`` s, so logs
stay readable.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def format_duration(seconds: float) -> str:
    """'1:02:03' / '2:03' style duration [s -> text]."""
    if not seconds == seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """Counts finished items; ``already`` items (resumed) do not enter the rate."""

    def __init__(
        self,
        total: int,
        *,
        already: int = 0,
        label: str = "conditions",
        stream: TextIO | None = None,
        enabled: bool = True,
        min_interval: float = 0.25,
        log_interval: float = 10.0,
        width: int = 30,
    ):
        self.total = int(total)
        self.done = int(already)
        self.start_done = int(already)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval = min_interval if self.tty else log_interval
        self.width = width
        self.t0 = time.monotonic()
        self._last = -1e9
        self._last_done = -1
        self.render(force=True)

    def rate(self) -> float:
        """Items per second finished in this session."""
        dt = time.monotonic() - self.t0
        return (self.done - self.start_done) / dt if dt > 0 else 0.0

    def eta_s(self) -> float:
        r = self.rate()
        left = self.total - self.done
        if left <= 0:
            return 0.0
        return left / r if r > 0 else float("inf")

    def text(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        bar = "#" * fill + "." * (self.width - fill)
        elapsed = time.monotonic() - self.t0
        return (
            f"[{bar}] {self.done}/{self.total} {self.label} {100 * frac:5.1f}% "
            f"{self.rate():.1f}/s elapsed {format_duration(elapsed)} ETA {format_duration(self.eta_s())}"
        )

    def update(self, n: int = 1) -> None:
        self.done += n
        self.render(force=self.done >= self.total)

    def render(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.min_interval:
            return
        if not self.tty and self._last_done == self.done and self._last > 0:
            return  # nothing new for a log line
        self._last = now
        self._last_done = self.done
        if self.tty:
            self.stream.write("\r" + self.text())
        else:
            self.stream.write(self.text() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        self.render(force=True)
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
