"""A smooth rim offset: a quintic from the offset's present state to a target at rest (no ROS).

Re-planned from the state the committed plan has now, position, velocity and acceleration stay
continuous across plans. Everything about a plan is linear in its target, which is how a target
that would break a limit is scaled back (:func:`largest_scale`) rather than clipped after the fact.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OffsetPlan", "quintic_basis", "largest_scale"]


def quintic_basis(tau: np.ndarray, T: float, p0, v0, a0):
    """The quintic from ``(p0, v0, a0)`` at ``tau = 0`` to ``(target, 0, 0)`` at ``tau = T``,
    split in its part from the start state and its part per unit target.

    Parameters
    ----------
    tau : ndarray, (n,)
        s since the plan's start, clipped to ``[0, T]`` (rest at the target after it).
    T : float
        s, > 0.
    p0, v0, a0 : ndarray, (3,)
        The offset's position (m), velocity (m/s), acceleration (m/s^2) at the start.

    Returns
    -------
    (start, unit) : each a tuple of 3 ndarrays
        ``start``: position (n, 3), velocity (n, 3), acceleration (n, 3) of the plan to target 0;
        ``unit``: position, velocity, acceleration (n,) of the shape a target is scaled by
        (the minimum-jerk shape ``10 s^3 - 15 s^4 + 6 s^5``, ``s = tau / T``).
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, T)
    s = tau / T
    # unit target from rest: h(s) = 10 s^3 - 15 s^4 + 6 s^5
    h = s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
    dh = 30.0 * s * s * (1.0 - s) ** 2 / T
    ddh = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T)
    # from (p0, v0, a0) to 0 at rest: c0 + c1 t + c2 t^2 + c3 t^3 + c4 t^4 + c5 t^5
    p0, v0, a0 = (np.asarray(x, dtype=float) for x in (p0, v0, a0))
    c3 = (-20.0 * p0 - 12.0 * v0 * T - 3.0 * a0 * T * T) / (2.0 * T ** 3)
    c4 = (30.0 * p0 + 16.0 * v0 * T + 3.0 * a0 * T * T) / (2.0 * T ** 4)
    c5 = (-12.0 * p0 - 6.0 * v0 * T - a0 * T * T) / (2.0 * T ** 5)
    t = tau[:, None]
    pos = p0 + v0 * t + 0.5 * a0 * t ** 2 + c3 * t ** 3 + c4 * t ** 4 + c5 * t ** 5
    vel = v0 + a0 * t + 3.0 * c3 * t ** 2 + 4.0 * c4 * t ** 3 + 5.0 * c5 * t ** 4
    acc = a0 + 6.0 * c3 * t + 12.0 * c4 * t ** 2 + 20.0 * c5 * t ** 3
    after = tau >= T                  # at rest at the end (the clip leaves velocity 0 there too)
    vel[after] = 0.0
    acc[after] = 0.0
    return (pos, vel, acc), (h, dh * (~after), ddh * (~after))


@dataclass
class OffsetPlan:
    """A committed offset: the quintic from ``start`` (position, velocity, acceleration, each
    (3,)) at ``t_start`` to ``target`` (3,) m at rest at ``t_start + duration``, held after."""

    t_start: float
    duration: float
    start: tuple
    target: np.ndarray

    def __post_init__(self):
        T, target = self.duration, np.asarray(self.target, dtype=float)
        p0, v0, a0 = (np.asarray(x, dtype=float) for x in self.start)
        d = target - p0
        c3 = (20.0 * d - 12.0 * v0 * T - 3.0 * a0 * T * T) / (2.0 * T ** 3)
        c4 = (-30.0 * d + 16.0 * v0 * T + 3.0 * a0 * T * T) / (2.0 * T ** 4)
        c5 = (12.0 * d - 6.0 * v0 * T - a0 * T * T) / (2.0 * T ** 5)
        self._c = (p0, v0, 0.5 * a0, c3, c4, c5)
        self._rest = (target, np.zeros(3), np.zeros(3))

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (3,) m, velocity (3,) m/s and acceleration (3,) m/s^2 at ``t`` s."""
        tau = t - self.t_start
        if tau >= self.duration:
            return self._rest
        tau = max(tau, 0.0)
        c0, c1, c2, c3, c4, c5 = self._c
        pos = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
        vel = c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5)))
        acc = 2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5))
        return pos, vel, acc


def largest_scale(fixed: np.ndarray, per_unit: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float | None:
    """The largest ``s`` in [0, 1] with ``lower <= fixed + s * per_unit <= upper`` everywhere
    (arrays of one shape, bounds broadcast), or None when no ``s`` in [0, 1] satisfies all."""
    fixed, per_unit = np.asarray(fixed, dtype=float), np.asarray(per_unit, dtype=float)
    lo_gap, hi_gap = lower - fixed, upper - fixed
    s_lo, s_hi = 0.0, 1.0
    pos, neg, zero = per_unit > 0, per_unit < 0, per_unit == 0
    if np.any(zero & ((lo_gap > 0) | (hi_gap < 0))):
        return None
    if pos.any():
        s_hi = min(s_hi, float(np.min(hi_gap[pos] / per_unit[pos])))
        s_lo = max(s_lo, float(np.max(lo_gap[pos] / per_unit[pos])))
    if neg.any():
        s_hi = min(s_hi, float(np.min(lo_gap[neg] / per_unit[neg])))
        s_lo = max(s_lo, float(np.max(hi_gap[neg] / per_unit[neg])))
    return s_hi if s_lo <= s_hi else None
