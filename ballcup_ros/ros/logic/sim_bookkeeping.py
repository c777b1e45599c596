"""The ``sim`` node's bookkeeping, without rclpy: the stamps it publishes (a clock that goes on
across resets and never runs backwards) and the command it applies (braked until the first valid
command after a reset, then the last valid one whenever a command is rejected)."""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

__all__ = ["SimClock", "CommandHold"]


class SimClock:
    """Stamps (ns) of the simulated robot: ``offset + steps * dt``.

    Parameters
    ----------
    dt : float
        s per control step.
    """

    def __init__(self, dt: float):
        self.dt_ns = int(round(dt * 1e9))
        self.offset_ns = 0

    def now_ns(self, steps: int) -> int:
        """The stamp after ``steps`` control steps since the last reset."""
        return self.offset_ns + steps * self.dt_ns

    def reset(self, steps: int) -> int:
        """A reset after ``steps`` steps: the next episode starts one period later (the clock
        never runs backwards); returns its start stamp."""
        self.offset_ns = self.now_ns(steps) + self.dt_ns
        return self.offset_ns

    def idle(self) -> None:
        """One period passes without a step (realtime, braked): time goes on."""
        self.offset_ns += self.dt_ns


class CommandHold:
    """The command the simulated arm applies.

    Parameters
    ----------
    n_joints : int
        Torques per command.
    """

    def __init__(self, n_joints: int):
        self.n_joints = int(n_joints)
        self.command: Optional[np.ndarray] = None    # last valid command since the last reset
        self.fresh = False                           # a command arrived since the last tick

    def fault(self, data) -> Optional[str]:
        """Why ``data`` is not a command (wrong length, non-finite), or None."""
        arr = np.asarray(data, dtype=float)
        if arr.shape != (self.n_joints,):
            return f"expected {self.n_joints} torques, got {arr.size}"
        if not math.isfinite(arr.sum()):
            return f"non-finite torque {arr.tolist()}"
        return None

    def receive(self, data) -> tuple[Optional[np.ndarray], Optional[str]]:
        """Take a command: ``(torques to apply or None while braked, fault or None)``. A rejected
        command leaves the last valid one in force."""
        fault = self.fault(data)
        if fault is None:
            self.command = np.asarray(data, dtype=float)
        if self.command is None:
            return None, fault
        self.fresh = True
        return self.command, fault

    def tick(self) -> tuple[Optional[np.ndarray], bool]:
        """A realtime tick: ``(torques or None while braked, whether the command is late)``."""
        if self.command is None:
            return None, False
        late = not self.fresh
        self.fresh = False
        return self.command, late

    def reset(self) -> None:
        self.command, self.fresh = None, False
