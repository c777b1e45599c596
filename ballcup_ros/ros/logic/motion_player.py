"""The ``dmp`` node's motion state machine: one active motion (a movement or a goto_start),
answered one joint state at a time with the trajectory's sample at that state's stamp.

The sample of a state is index ``k = round((stamp - first stamp) / dt)``: lost states (realtime)
skip samples instead of stretching the movement; a repeated or reordered state (``k`` not past
the last one answered) gets no answer. After the trajectory the final posture is held for the
settle ticks; then the motion is done. Stamps running backwards abort the motion.

A movement of a perceptually coupled DMP has a reference *source*
(:class:`ballcup_ros.task.coupled.CoupledDMPSource`, the direct path's own): its samples are
computed tick by tick from the observation of the answered state, the same calls as the
direct episode loop makes, so lockstep answers are bit for bit the direct references.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

__all__ = ["Motion", "Sample", "MotionPlayer"]


@dataclass
class Motion:
    """The active motion.

    Attributes
    ----------
    kind : str
        "movement" or "goto_start".
    motion_id : int
    t : ndarray, (m,)
        s from the motion's start.
    q, qd, qdd : ndarray, (m, n_joints)
        rad, rad/s, rad/s^2.
    n_ticks : int
        Samples answered before the motion is done: ``m`` plus the settle ticks.
    weights_seq : int
    weights_hash : str
        The weights the motion runs (movements), for the done record.
    source : reference source, optional
        Computes the samples from observations (a coupled movement); ``q`` etc. are then its
        open-loop part, used only for the length.
    """

    kind: str
    motion_id: int
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    n_ticks: int
    weights_seq: int
    weights_hash: str
    source: Any = None
    hold: np.ndarray = field(init=False)
    k: int = 0                       # next sample index
    first: Optional[int] = None      # ns, stamp of the first answered state
    last: Optional[int] = None       # ns, stamp of the last answered state

    def __post_init__(self):
        self.hold = self.q[-1].copy()

    def record(self, **extra) -> dict:
        """The ``/dmp/done`` record of this motion."""
        out = {"kind": self.kind, "motion_id": self.motion_id, "weights_seq": self.weights_seq,
               "weights_hash": self.weights_hash, **extra}
        if self.source is not None:
            out.update(self.source.info())
        return out


@dataclass
class Sample:
    """The reference answering one state: ``q``, ``qd``, ``qdd`` as lists (n_joints,) and the
    time from the motion's start ``elapsed`` (s)."""

    q: list
    qd: list
    qdd: list
    elapsed: float


class MotionPlayer:
    """At most one motion at a time, answered by state stamps.

    Parameters
    ----------
    dt : float
        s, the trajectories' sample period (the control period).
    settle_ticks : int
        Ticks of holding the final posture after the trajectory, before the motion is done.
    """

    def __init__(self, dt: float, settle_ticks: int):
        self.dt = float(dt)
        self.dt_ns = int(round(self.dt * 1e9))
        self.settle_ticks = int(settle_ticks)
        self.motion: Optional[Motion] = None
        self.motion_id = 0
        self.done: Optional[dict] = None     # the record of the motion the last answer finished

    @property
    def active(self) -> bool:
        return self.motion is not None

    def begin(self, kind: str, traj, weights_seq: int = 0, weights_hash: str = "", source=None) -> Motion:
        """Start a motion on ``traj = (t, q, qd, qdd)`` (or, with a reference ``source``
        begun by the caller, its samples); returns it (its id is the next one)."""
        t, q, qd, qdd = traj
        self.motion_id += 1
        self.motion = Motion(kind, self.motion_id, t, q, qd, qdd, len(t) + self.settle_ticks,
                             weights_seq, weights_hash, source)
        return self.motion

    @property
    def wants_observation(self) -> bool:
        """The active motion's samples depend on the observation (a coupled movement)."""
        return self.motion is not None and self.motion.source is not None

    def answer(self, stamp_ns: int, observation=None) -> Optional[Sample]:
        """The sample for the state stamped ``stamp_ns``, or None (no motion, or the state was
        answered already). When the answer is the motion's last tick, the motion ends and
        :attr:`done` holds its record; otherwise :attr:`done` is None. ``observation``
        (:class:`ballcup_ros.task.runner.Observation`) feeds a coupled movement's source; the
        ticks before it that had no state (lost, or a driver slower than the DMP) are stepped
        with None (the source holds its last perception)."""
        self.done = None
        m = self.motion
        if m is None:
            return None
        if m.first is None:
            m.first = stamp_ns
        k = int(round((stamp_ns - m.first) / self.dt_ns))
        if k < m.k:
            return None
        if m.source is not None:
            last = min(k, m.n_ticks - 1)     # a state past the end answers the final tick
            while m.source.k < last:         # ticks whose states the robot did not send
                m.source.tick(None)
            q, qd, qdd = m.source.tick(observation)
            sample = Sample(q.tolist(), qd.tolist(), qdd.tolist(), k * self.dt)
        elif k < len(m.t):
            sample = Sample(m.q[k].tolist(), m.qd[k].tolist(), m.qdd[k].tolist(), k * self.dt)
        else:
            zero = [0.0] * len(m.hold)
            sample = Sample(m.hold.tolist(), zero, zero, k * self.dt)
        m.k, m.last = k + 1, stamp_ns
        if m.k >= m.n_ticks:
            self.motion = None
            self.done = m.record(ticks=m.n_ticks, first_stamp_ns=m.first, last_stamp_ns=stamp_ns)
        return sample

    def ran_backwards(self, stamp_ns: int, previous_ns: Optional[int]) -> bool:
        """True when an answered motion sees a stamp earlier than the previous state's."""
        return (self.motion is not None and self.motion.first is not None
                and previous_ns is not None and stamp_ns < previous_ns)

    def jumped(self, stamp_ns: int, previous_ns: Optional[int], limit_ns: int) -> bool:
        """True when an answered motion sees a stamp more than ``limit_ns`` after the previous
        state's (a clock jump, or states lost for that long)."""
        return (self.motion is not None and self.motion.first is not None
                and previous_ns is not None and stamp_ns - previous_ns > limit_ns)

    def abort(self, reason: str) -> dict:
        """End the active motion; returns its ``/dmp/done`` record with ``aborted``."""
        m, self.motion = self.motion, None
        return m.record(ticks=m.k, first_stamp_ns=m.first, last_stamp_ns=m.last, aborted=reason)
