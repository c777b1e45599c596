"""The ``dmp`` node's view of the ball and the cup for a perceptually coupled movement: the
recent ``/ball/pose`` and ``/cup/pose`` samples by stamp, and the pair that goes with a joint
state (no rclpy).

Two ways to pair them with the joint state of stamp ``s``:

``same_stamp``
    the lockstep sim stamps the poses of a tick with the tick's joint state stamp: the pair of
    stamp ``s`` exactly (the state waits for it: DDS does not order the three topics), which
    keeps the ROS path bit for bit the direct one;
``latest``
    a real arm: motion capture runs at its own rate on its own stamps, a few ms late: the
    newest sample of each stream stamped at or before ``s``; none, or one more than
    ``max_age`` before ``s``, is a fault the node reports (it aborts the motion).
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Optional

import numpy as np

__all__ = ["SYNC_MODES", "PoseBuffer", "PerceptionJoin"]

SYNC_MODES = ("same_stamp", "latest")


class PoseBuffer:
    """The last ``keep`` samples of one pose stream: stamp (ns) -> (x, y, z, qw, qx, qy, qz)."""

    def __init__(self, keep: int = 200):
        self.keep = int(keep)
        self._by_stamp: OrderedDict[int, tuple] = OrderedDict()
        self.newest: Optional[int] = None

    def add(self, stamp_ns: int, pose: tuple) -> None:
        self._by_stamp[stamp_ns] = pose
        if len(self._by_stamp) > self.keep:
            self._by_stamp.popitem(last=False)
        if self.newest is None or stamp_ns > self.newest:
            self.newest = stamp_ns

    def at(self, stamp_ns: int) -> Optional[tuple]:
        """The sample stamped ``stamp_ns`` exactly, or None."""
        return self._by_stamp.get(stamp_ns)

    def until(self, stamp_ns: int) -> Optional[tuple[int, tuple]]:
        """The newest sample stamped at or before ``stamp_ns``: (stamp, pose), or None."""
        best = None
        for s in reversed(self._by_stamp):
            if s <= stamp_ns and (best is None or s > best):
                best = s
                if s == self.newest or s == stamp_ns:
                    break
        return None if best is None else (best, self._by_stamp[best])

    def clear(self) -> None:
        self._by_stamp.clear()
        self.newest = None


class PerceptionJoin:
    """Ball and cup poses for a joint state.

    Parameters
    ----------
    sync : str
        "same_stamp" or "latest" (module docstring).
    max_age : float
        s: in "latest", a pose stamped this long before the state is too old.
    keep : int
        Samples kept per stream.
    with_cup : bool
        Pair the cup's samples too (False: the cup comes from the arm's kinematics, only the
        ball is looked up; the lookup's cup entries are None).
    """

    def __init__(self, sync: str = "same_stamp", max_age: float = 0.1, keep: int = 200, with_cup: bool = True):
        if sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {SYNC_MODES}, got {sync!r}")
        self.sync = sync
        self.max_age_ns = int(round(float(max_age) * 1e9))
        self.ball, self.cup = PoseBuffer(keep), PoseBuffer(keep)
        self.with_cup = bool(with_cup)

    def lookup(self, stamp_ns: int) -> Optional[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]]:
        """``(ball_pos (3,), cup_pos (3,), cup_quaternion (4,) w x y z, (ball stamp, cup stamp))``
        for the state of ``stamp_ns``, or None when its samples are not here (yet); without
        ``with_cup`` the cup's entries are None."""
        buffers = (self.ball, self.cup) if self.with_cup else (self.ball,)
        if self.sync == "same_stamp":
            found = [(stamp_ns, buf.at(stamp_ns)) for buf in buffers]
        else:
            found = [buf.until(stamp_ns) for buf in buffers]
            if any(f is None for f in found):
                return None
        if any(pose is None for _, pose in found):
            return None
        (sb, b), (sc, c) = found if self.with_cup else (found[0], (None, None))
        if c is None:
            return np.array(b[:3]), None, None, (sb, None)
        return np.array(b[:3]), np.array(c[:3]), np.array(c[3:]), (sb, sc)

    def too_old(self, stamp_ns: int, poses=None) -> Optional[str]:
        """In "latest": why the poses for ``stamp_ns`` are unusable (older than ``max_age``,
        or none), else None. ``poses``: :meth:`lookup` of this stamp, when the caller has it
        (the control tick then scans the buffers once)."""
        if poses is None:
            poses = self.lookup(stamp_ns)
        names = ("/ball/pose", "/cup/pose") if self.with_cup else ("/ball/pose",)
        if poses is None:
            missing = [n for n, buf in zip(names, (self.ball, self.cup)) if buf.until(stamp_ns) is None]
            return f"no {missing[0] if missing else names[0]} sample stamped before the joint state's {stamp_ns} ns"
        for name, sample_ns in zip(names, poses[3]):
            age = stamp_ns - sample_ns
            if age > self.max_age_ns:
                return (f"the latest {name} is {age * 1e-9:.3f} s older than the joint state "
                        f"(coupling.max_age {self.max_age_ns * 1e-9} s)")
        return None
