"""A progress line for long sweeps: done/total, running, elapsed and an ETA (no Ray, no rclpy)."""
from __future__ import annotations

import sys
import time
from typing import Optional, TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``75`` -> ``'1m15s'``; ``4000`` -> ``'1h06m'``."""
    s = int(round(max(seconds, 0.0)))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Reports a sweep's progress on a stream: a bar redrawn in place on a terminal, one line
    per finished job elsewhere (logs, CI).

    Parameters
    ----------
    total : int
        Jobs to run in this invocation (reused ones are not counted).
    label : str
        Printed before the bar (the sweep's name).
    stream : file, optional
        Default ``sys.stderr``.
    clock : callable, optional
        Seconds, monotonic (for tests).
    """

    WIDTH = 24

    def __init__(self, total: int, label: str = "sweep", stream: Optional[TextIO] = None, clock=time.monotonic):
        self.total, self.label = int(total), label
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.t0 = clock()
        self.done = 0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def eta(self) -> Optional[float]:
        """Seconds left at the mean pace so far; None before the first job ends."""
        if self.done == 0:
            return None
        return (self.clock() - self.t0) / self.done * (self.total - self.done)

    def line(self, note: str = "") -> str:
        filled = self.WIDTH * self.done // self.total if self.total else self.WIDTH
        eta = self.eta()
        text = (f"{self.label} [{'#' * filled}{'.' * (self.WIDTH - filled)}] {self.done}/{self.total} done, "
                f"{format_duration(self.clock() - self.t0)} elapsed, "
                f"ETA {'?' if eta is None else format_duration(eta)}")
        return text + (f"  {note}" if note else "")

    def finished(self, note: str = "") -> None:
        """One more job done; ``note`` says which (shown after the bar)."""
        self.done += 1
        end = "\n" if not self._tty or self.done == self.total else ""
        self.stream.write(("\r\x1b[2K" if self._tty else "") + self.line(note) + end)
        self.stream.flush()
