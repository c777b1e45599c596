"""The operator in the loop of a real arm's reset (no rclpy).

A real arm has no ``/sim/reset``: after ``/dmp/goto_start`` someone has to untangle the string
and let the ball hang still. :class:`OperatorConfirmation` asks on stderr and waits for a line on
stdin - a terminal or a pipe (``yes '' | ros2 run ballcup_ros learner ...`` confirms every
reset). When stdin is closed or at its end nobody can confirm: it refuses
(:class:`OperatorAbsent`) unless the run is *unattended*, where it waits a set time and says
that it assumed a still ball.
"""
from __future__ import annotations

import select
import sys
import time
from typing import Callable, Optional, TextIO

__all__ = ["OperatorAbsent", "OperatorConfirmation"]


class OperatorAbsent(RuntimeError):
    """Nobody can confirm the reset (stdin closed or at its end) and the run is not unattended."""


class OperatorConfirmation:
    """Ask the operator to settle the ball; called once per reset of a real arm.

    Parameters
    ----------
    stream : text stream, optional
        Where the confirmations come from (default ``sys.stdin``).
    unattended : bool
        No operator: never ask, wait ``wait`` s and assume the ball hangs still (without it, a
        closed stdin is refused).
    wait : float
        s to let the ball settle by itself in an unattended run.
    log : callable
        ``log(text)`` for the prompt and notes (default: a line on stderr).
    should_stop : callable, optional
        Polled while waiting (every 0.2 s): True ends the wait with KeyboardInterrupt.
    sleep : callable
        ``sleep(seconds)``; a test may pass a fake.
    """

    PROMPT = "untangle the string, let the ball hang still, then press Enter"

    def __init__(self, stream: Optional[TextIO] = None, unattended: bool = False, wait: float = 10.0,
                 log: Optional[Callable[[str], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None, sleep: Callable[[float], None] = time.sleep):
        if not wait >= 0:
            raise ValueError(f"wait must be >= 0 s, got {wait!r}")
        self.stream = sys.stdin if stream is None else stream
        self.unattended, self.wait = bool(unattended), float(wait)
        self.log = log if log is not None else (lambda text: print(f"[learner] {text}", file=sys.stderr, flush=True))
        self.should_stop = should_stop
        self.sleep = sleep
        self.confirmed = 0           # resets the operator confirmed
        self.assumed = 0             # resets an unattended run assumed settled
        self._ended = False          # stdin reached its end once: never ask again

    def __call__(self) -> None:
        """Return when the ball may be taken to hang still; OperatorAbsent when nobody can say so."""
        if not self._ended and not self.unattended:
            _discard_typed_ahead(self.stream)       # an Enter pressed during the movement
            self.log(self.PROMPT)
            line = self._readline()
            if line is not None:
                self.confirmed += 1
                return
            self._ended = True
        if not self.unattended:
            raise OperatorAbsent("stdin is closed or at its end: nobody can confirm that the ball hangs "
                                 "still after goto_start (confirm each reset with Enter on a terminal or "
                                 "a pipe, or set unattended:=true to wait unattended_wait s instead)")
        self.log(f"unattended: waiting {self.wait:.1f} s, then assuming the ball hangs still")
        self._pause(self.wait)
        self.assumed += 1

    def _readline(self) -> Optional[str]:
        """One line from the stream (``None`` at its end or when it is closed)."""
        stream = self.stream
        if stream is None or getattr(stream, "closed", False):
            return None
        try:
            fileno = stream.fileno()
        except (OSError, ValueError, AttributeError):
            fileno = None                   # an in-memory stream: read it directly
        while fileno is not None:
            if self.should_stop is not None and self.should_stop():
                raise KeyboardInterrupt("stopped while waiting for the operator")
            try:
                ready, _, _ = select.select([fileno], [], [], 0.2)
            except (OSError, ValueError):
                return None
            if ready:
                break
        try:
            line = stream.readline()
        except (OSError, ValueError):
            return None
        return line if line else None

    def _pause(self, seconds: float) -> None:
        slept = 0.0
        while slept < seconds:
            if self.should_stop is not None and self.should_stop():
                raise KeyboardInterrupt("stopped while waiting for the ball to settle")
            step = min(0.2, seconds - slept)
            self.sleep(step)
            slept += step


def _discard_typed_ahead(stream) -> None:
    """On a terminal, drop input typed before the prompt: a confirmation must come after it."""
    try:
        import termios
        if stream is not None and not getattr(stream, "closed", False) and stream.isatty():
            termios.tcflush(stream.fileno(), termios.TCIFLUSH)
    except (ImportError, OSError, ValueError, AttributeError):
        pass
