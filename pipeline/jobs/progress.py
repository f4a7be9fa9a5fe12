"""Progress reporting: a one-line bar with ETA on a terminal, plain log lines otherwise."""
from __future__ import annotations

import sys
import time
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``seconds`` → ``"1h02m"``, ``"3m07s"`` or ``"12s"``."""
    s = int(round(max(0.0, seconds)))
    if s >= 3600:
        return f"{s // 3600}h{(s % 3600) // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class Progress:
    """``update(done, failed)`` after each finished item of ``total``.

    On a TTY the bar is redrawn in place; otherwise one line is logged every
    ``log_every_s`` seconds and at the end. ETA = elapsed / done × remaining.
    """

    def __init__(self, total: int, label: str = "render", stream: TextIO | None = None,
                 log_every_s: float = 10.0, width: int = 30, enabled: bool = True, unit: str = "frames"):
        self.total, self.label, self.width, self.unit = int(total), label, width, unit
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.log_every_s, self.enabled = log_every_s, enabled
        self.t0 = time.perf_counter()
        self._last_log = -1e9
        self.done = self.failed = 0

    def line(self) -> str:
        elapsed = time.perf_counter() - self.t0
        n = self.done + self.failed
        frac = n / self.total if self.total else 1.0
        eta = elapsed / n * (self.total - n) if n else float("nan")
        eta_s = format_duration(eta) if n else "?"
        fail = f", {self.failed} failed" if self.failed else ""
        if self.tty:
            filled = int(round(frac * self.width))
            return (f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {n}/{self.total}{fail} "
                    f"{format_duration(elapsed)} elapsed, ETA {eta_s}")
        return f"{self.label}: {n}/{self.total} {self.unit}{fail}, {format_duration(elapsed)} elapsed, ETA {eta_s}"

    def update(self, done: int, failed: int = 0) -> None:
        self.done, self.failed = done, failed
        if not self.enabled:
            return
        finished = done + failed >= self.total
        now = time.perf_counter()
        if self.tty:
            self.stream.write("\r" + self.line() + ("\n" if finished else ""))
            self.stream.flush()
        elif finished or now - self._last_log >= self.log_every_s:
            self._last_log = now
            self.stream.write(self.line() + "\n")
            self.stream.flush()
