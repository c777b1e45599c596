"""Joint states by name: map a JointState's (name, position, velocity) onto a fixed joint
order, as a real driver may list its joints in any order (no rclpy)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["JointStateMapper"]


class JointStateMapper:
    """Maps JointState messages onto a fixed joint order, by name (no rclpy)."""

    def __init__(self, joint_names):
        self.joint_names = list(joint_names)
        self._names, self._index = None, None
        self._in_order = False          # the message lists exactly our joints, in our order

    def __call__(self, msg_names, position, velocity):
        """Return ``(q, qd)`` arrays (7,) or raise ValueError naming the fault.

        They may share memory with ``position`` and ``velocity`` (no copy when the joints
        are in order); do not modify them."""
        names = msg_names if type(msg_names) is list else list(msg_names)
        if names != self._names:
            missing = [n for n in self.joint_names if n not in names]
            if missing:
                raise ValueError(f"joints {missing} missing (message has {names})")
            self._index = np.array([names.index(n) for n in self.joint_names])
            self._in_order = names == self.joint_names
            self._names = list(names)
        pos, vel = np.asarray(position, dtype=float), np.asarray(velocity, dtype=float)
        if pos.shape != (len(names),) or vel.shape != (len(names),):
            raise ValueError(f"{len(names)} names but {pos.size} positions and {vel.size} velocities")
        # the usual case needs no reordering (fancy indexing costs ~2 us per array)
        q, qd = (pos, vel) if self._in_order else (pos[self._index], vel[self._index])
        # any nan or inf makes the sum non-finite (Python's sum: ~5x faster than ndarray.sum())
        if not (math.isfinite(sum(q.tolist())) and math.isfinite(sum(qd.tolist()))):
            raise ValueError("non-finite position or velocity")
        return q, qd
