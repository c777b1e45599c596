"""Safety limits of the arm (no ROS): joint position, velocity and torque limits from the URDF.

Three places use them:

* :func:`check_trajectory` / :func:`check_dmp` - a whole reference (a DMP rollout is
  deterministic, so the full movement is known before it starts) is checked against the
  position limits shrunk by a margin, the velocity limits and, optionally, the feed-forward
  torque limits. The ``dmp`` node refuses ``/dmp/start`` for a DMP that fails (the learner
  records the episode as *rejected*); :class:`ballcup_ros.task.episode.DirectRobot` raises
  :class:`TrajectoryRejected` alike, so both transports give the same answer.
* :class:`ReferenceGuard` - the ``torque`` node's last line of defence on any reference it is
  sent (from the ``dmp`` node or anyone else): positions are stopped short of the limits
  (``margin`` inside), velocities clipped at the limits; the joint's velocity and
  acceleration references are zeroed where its position was stopped.
* the torque limits saturate every command (``InverseDynamics.saturate``; MuJoCo's motors
  clip again at ``actuatorfrcrange``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ballcup_ros.robot.description import JointLimits, joint_limits

__all__ = ["SafetyLimits", "Violation", "TrajectoryRejected", "check_trajectory", "check_dmp",
           "ReferenceGuard", "StateGuard", "LimitCheck", "DEFAULT_POSITION_MARGIN"]

#: rad kept free between a reference and each joint's position limit
DEFAULT_POSITION_MARGIN = 0.05


@dataclass(frozen=True)
class SafetyLimits:
    """The limits a reference must respect.

    Attributes
    ----------
    names : tuple of str
        Joint names, in the order of every vector here.
    lower, upper : ndarray, (n,)
        Allowed reference positions (rad): the URDF limits moved ``margin`` inwards.
    velocity : ndarray, (n,)
        Allowed speed per joint (rad/s): the URDF velocity limit times ``velocity_fraction``.
    effort : ndarray, (n,)
        Torque limits (N m) of the URDF.
    margin : float
        rad between the URDF position limits and ``lower``/``upper``.
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    margin: float

    @classmethod
    def from_urdf(cls, urdf_path=None, margin: float = DEFAULT_POSITION_MARGIN,
                  velocity_fraction: float = 1.0) -> "SafetyLimits":
        """Limits of the URDF (default: the package's) with a position ``margin`` (rad, >= 0)
        and ``velocity_fraction`` in (0, 1] of the velocity limits."""
        if not margin >= 0:
            raise ValueError(f"margin must be >= 0 rad, got {margin!r}")
        if not 0 < velocity_fraction <= 1:
            raise ValueError(f"velocity_fraction must be in (0, 1], got {velocity_fraction!r}")
        lim: JointLimits = joint_limits(urdf_path)
        lower, upper = lim.lower + margin, lim.upper - margin
        if np.any(lower >= upper):
            raise ValueError(f"margin {margin} rad leaves no range for some joint "
                             f"(limits {lim.lower.tolist()} .. {lim.upper.tolist()})")
        return cls(tuple(lim.names), lower, upper, lim.velocity * velocity_fraction,
                   lim.effort.copy(), float(margin))


@dataclass(frozen=True)
class Violation:
    """One limit a trajectory breaks: the worst sample of one joint and kind.

    ``kind`` is "position", "velocity", "torque" or "non-finite"; ``value`` the worst
    value (rad, rad/s or N m), ``limit`` the bound it passes, ``t`` the time (s) of it.
    """

    joint: str
    kind: str
    value: float
    limit: float
    t: float

    def __str__(self) -> str:
        unit = {"position": "rad", "velocity": "rad/s", "torque": "N m"}.get(self.kind, "")
        return (f"{self.joint} {self.kind} {self.value:.4g} {unit} beyond {self.limit:.4g} "
                f"at t = {self.t:.3f} s").replace("  ", " ")

    def as_dict(self) -> dict:
        return {"joint": self.joint, "kind": self.kind, "value": float(self.value),
                "limit": float(self.limit), "t": float(self.t)}


class TrajectoryRejected(ValueError):
    """A reference would break a limit; it was not run.

    Attributes
    ----------
    violations : list of Violation
    """

    def __init__(self, violations):
        self.violations = list(violations)
        super().__init__("trajectory rejected: " + "; ".join(str(v) for v in self.violations))

    def __reduce__(self):            # pickles with its violations (worker processes)
        return (type(self), (self.violations,))

    def as_dict(self) -> dict:
        return {"rejected": True, "reason": str(self),
                "violations": [v.as_dict() for v in self.violations]}


def check_trajectory(t, q, qd, limits: SafetyLimits, qdd=None, dynamics=None) -> list[Violation]:
    """Every limit the sampled reference ``(t, q, qd[, qdd])`` breaks (empty: it is safe).

    Parameters
    ----------
    t : array_like, (m,)
        s.
    q, qd : array_like, (m, n)
        Reference positions (rad) and velocities (rad/s), n = len(limits.names).
    limits : SafetyLimits
    qdd : array_like, (m, n), optional
        Accelerations (rad/s^2); with ``dynamics`` the feed-forward torque
        (``InverseDynamics.feedforward``: RNEA + damping) is
        checked against the torque limits.
    dynamics : InverseDynamics, optional

    Returns
    -------
    list of Violation
        At most one per joint and kind: the worst sample.
    """
    t = np.asarray(t, dtype=float)
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    n = len(limits.names)
    if q.ndim != 2 or q.shape[1] != n or qd.shape != q.shape or t.shape != (q.shape[0],):
        raise ValueError(f"t, q, qd must have shapes (m,), (m, {n}), (m, {n}); got "
                         f"{t.shape}, {q.shape}, {qd.shape}")
    out: list[Violation] = []
    arrays = [("position", q), ("velocity", qd)] + ([("acceleration", np.asarray(qdd, float))]
                                                     if qdd is not None else [])
    for kind, arr in arrays:
        bad = ~np.isfinite(arr)
        for j in np.flatnonzero(bad.any(axis=0)):
            k = int(np.flatnonzero(bad[:, j])[0])
            out.append(Violation(limits.names[j], "non-finite", float(arr[k, j]), float("nan"), float(t[k])))
    if out:
        return out
    for j, name in enumerate(limits.names):
        below, above = limits.lower[j] - q[:, j], q[:, j] - limits.upper[j]
        k = int(np.argmax(np.maximum(below, above)))
        if below[k] > 0:
            out.append(Violation(name, "position", float(q[k, j]), float(limits.lower[j]), float(t[k])))
        elif above[k] > 0:
            out.append(Violation(name, "position", float(q[k, j]), float(limits.upper[j]), float(t[k])))
        k = int(np.argmax(np.abs(qd[:, j])))
        if abs(qd[k, j]) > limits.velocity[j]:
            out.append(Violation(name, "velocity", float(qd[k, j]),
                                 float(np.copysign(limits.velocity[j], qd[k, j])), float(t[k])))
    if dynamics is not None and qdd is not None:
        qdd = np.asarray(qdd, dtype=float)
        tau = dynamics.feedforward(q, qd, qdd)
        for j, name in enumerate(limits.names):
            k = int(np.argmax(np.abs(tau[:, j])))
            if abs(tau[k, j]) > limits.effort[j]:
                out.append(Violation(name, "torque", float(tau[k, j]),
                                     float(np.copysign(limits.effort[j], tau[k, j])), float(t[k])))
    return out


def check_dmp(dmp, limits: SafetyLimits, dynamics=None, settle_time: float = 0.0) -> None:
    """Raise :class:`TrajectoryRejected` when the rollout of ``dmp`` (the movement, and the
    hold of its final posture for ``settle_time``) would break ``limits``.

    The rollout is deterministic, so the whole movement is checked before it starts
    (~1 ms for 3 s at 500 Hz; with ``dynamics`` the feed-forward torques too, ~7 ms).
    """
    if dmp.n_joints != len(limits.names):
        raise ValueError(f"the DMP has {dmp.n_joints} joints, the limits {len(limits.names)}")
    t, q, qd, qdd = dmp.rollout()
    violations = check_trajectory(t, q, qd, limits, qdd=qdd, dynamics=dynamics)
    if violations:
        raise TrajectoryRejected(violations)


class ReferenceGuard:
    """Stops a reference short of the position limits and clips its velocity (per tick).

    Parameters
    ----------
    limits : SafetyLimits

    Attributes
    ----------
    guarded : int
        Ticks at which the guard changed the reference.
    """

    def __init__(self, limits: SafetyLimits):
        self.limits = limits
        self._lo, self._hi = limits.lower.tolist(), limits.upper.tolist()
        self._v = limits.velocity.tolist()
        self.guarded = 0

    def __call__(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray, np.ndarray, Optional[str]]:
        """Return ``(q, qd, qdd, fault)``: the reference within the limits, and None or a text
        naming what was changed. Inputs are (n,) finite arrays (not modified)."""
        lo, hi, v = self._lo, self._hi, self._v
        ql, vl = q.tolist(), qd.tolist()
        # the usual case: nothing to do, without numpy's per-call overhead
        if all(a <= x <= b for a, x, b in zip(lo, ql, hi)) and all(-c <= x <= c for c, x in zip(v, vl)):
            return q, qd, qdd, None
        self.guarded += 1
        q2 = np.clip(q, self.limits.lower, self.limits.upper)
        qd2 = np.clip(qd, -self.limits.velocity, self.limits.velocity)
        qdd2 = np.array(qdd, dtype=float)
        stopped = q2 != q
        qd2[stopped] = 0.0
        qdd2[stopped] = 0.0
        names = self.limits.names
        parts = [f"{names[j]} position {q[j]:.3f} rad stopped at {q2[j]:.3f}" for j in np.flatnonzero(stopped)]
        parts += [f"{names[j]} velocity {qd[j]:.3f} rad/s clipped at {qd2[j]:.3f}"
                  for j in np.flatnonzero((qd2 != qd) & ~stopped)]
        return q2, qd2, qdd2, "; ".join(parts)


class StateGuard:
    """Watches the measured state: trips when a joint moves faster than its velocity limit or
    stands beyond its position limit (the URDF's, not the margin), and stays tripped until the
    arm is slow again (every joint below ``resume_fraction`` of its velocity limit) and within
    the position limits. What to do while tripped is the caller's (the torque node in realtime
    brakes: gravity compensation and damping to rest).

    Parameters
    ----------
    limits : SafetyLimits
        ``velocity`` is used as is; the position limits are ``lower - margin``, ``upper + margin``
        (the URDF's own).
    resume_fraction : float
        In (0, 1).
    """

    def __init__(self, limits: SafetyLimits, resume_fraction: float = 0.1):
        if not 0 < resume_fraction < 1:
            raise ValueError(f"resume_fraction must be in (0, 1), got {resume_fraction!r}")
        self.names = limits.names
        self._lo = (limits.lower - limits.margin).tolist()
        self._hi = (limits.upper + limits.margin).tolist()
        self._v = limits.velocity.tolist()
        self._resume = [resume_fraction * v for v in self._v]
        self.tripped: Optional[str] = None
        #: the last trip's limits broken: dicts of joint, quantity ("position" rad | "velocity"
        #: rad/s), value and the limit it went beyond
        self.violations: list[dict] = []
        self.trips = 0

    def __call__(self, q, qd) -> Optional[str]:
        """Update with the measured ``q`` (rad), ``qd`` (rad/s), (n,) each; returns the reason
        while tripped, else None."""
        ql, vl = q.tolist(), qd.tolist()
        inside = all(a <= x <= b for a, x, b in zip(self._lo, ql, self._hi))
        if self.tripped is None:
            if inside and all(-c <= x <= c for c, x in zip(self._v, vl)):
                return None
            parts, self.violations = [], []
            for n, a, x, b in zip(self.names, self._lo, ql, self._hi):
                if not a <= x <= b:
                    parts.append(f"{n} position {x:.3f} rad beyond [{a:.3f}, {b:.3f}]")
                    self.violations.append(dict(joint=n, quantity="position", value=x, limit=a if x < a else b))
            for n, c, x in zip(self.names, self._v, vl):
                if abs(x) > c:
                    parts.append(f"{n} speed {x:.2f} rad/s beyond {c:.2f}")
                    self.violations.append(dict(joint=n, quantity="velocity", value=x, limit=c if x > 0 else -c))
            self.tripped = "; ".join(parts)
            self.trips += 1
            return self.tripped
        if inside and all(abs(x) <= c for c, x in zip(self._resume, vl)):
            self.tripped = None
        return self.tripped


class PostureJump:
    """Tells a measured posture that no motion within the velocity limits reaches from the
    previous one: the arm was moved by something else (a simulator's reset, a re-homed
    encoder), and a controller holding or tracking the posture from before must not drag it
    back at full gain.

    A state jumped when a joint moved more than ``2 * velocity limit * dt + tolerance`` since the
    previous state, ``dt`` the time between their stamps.

    Parameters
    ----------
    limits : SafetyLimits
        ``velocity`` (n,) rad/s.
    tolerance : float
        rad, above sensor noise.
    """

    def __init__(self, limits: SafetyLimits, tolerance: float = 0.02):
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0 rad, got {tolerance!r}")
        self._v2 = 2.0 * np.asarray(limits.velocity, dtype=float)
        self.tolerance = float(tolerance)
        self._last = None               # (stamp ns, q)

    def __call__(self, stamp_ns: int, q: np.ndarray) -> bool:
        """Update with a state's stamp (ns) and measured ``q`` (n,) rad; True when it jumped."""
        last, self._last = self._last, (int(stamp_ns), np.array(q, dtype=float))
        if last is None:
            return False
        dt = max(int(stamp_ns) - last[0], 0) * 1e-9
        return bool(np.any(np.abs(self._last[1] - last[1]) > self._v2 * dt + self.tolerance))


class LimitCheck:
    """The robot's limits applied to explored weights before they are sent: the DMP's rollout
    against the position limits less ``position_margin``, ``velocity_margin`` of the velocity
    limits and the torque limits of its feed-forward torques - what the ``dmp`` node checks
    with the shipped config/dmp.yaml, here before anything moves.

    Parameters
    ----------
    dmp : DMP
        The policy's DMP (a copy is rolled out).
    robot : RobotDescription
    """

    def __init__(self, dmp, robot):
        from ballcup_ros.common.params import load_defaults
        from ballcup_ros.robot.dynamics import InverseDynamics
        defaults = load_defaults("dmp")
        self.dmp = dmp.copy()
        self.limits = SafetyLimits.from_urdf(robot.urdf_path, margin=float(defaults["position_margin"]),
                                             velocity_fraction=float(defaults["velocity_margin"]))
        self.dynamics = InverseDynamics(robot, kp=np.ones(robot.n_joints), kd=np.ones(robot.n_joints))
        self.checked = 0

    def __call__(self, weights) -> None:
        """``weights`` (n_joints, n_basis) or flat; a coupled policy's rows (n_joints, n_basis +
        gains) are checked on their weights, the open-loop part (the coupled reference passes the
        dmp node's ReferenceGuard tick by tick)."""
        w = np.asarray(weights, dtype=float)
        if w.ndim == 2 and w.shape[0] == self.dmp.n_joints and w.shape[1] > self.dmp.n_basis:
            w = w[:, :self.dmp.n_basis]
        w = w.reshape(self.dmp.n_joints, self.dmp.n_basis)
        self.dmp.weights = w
        self.checked += 1
        check_dmp(self.dmp, self.limits, dynamics=self.dynamics)
