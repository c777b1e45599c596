"""Minimum-jerk point-to-point motion in joint space (no ROS): how ``/dmp/goto_start`` brings
a real arm to the movement's start posture before every episode."""
from __future__ import annotations

import numpy as np

__all__ = ["min_jerk", "min_jerk_duration", "min_jerk_profile"]


def min_jerk_profile(u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 and its first two derivatives
    s'(u), s''(u), for u (any shape) clipped to [0, 1]: s goes from 0 to 1 at rest."""
    u = np.clip(u, 0.0, 1.0)
    u2, u3 = u * u, u * u * u
    s = 10 * u3 - 15 * u2 * u2 + 6 * u3 * u2
    ds = 30 * u2 - 60 * u3 + 30 * u2 * u2
    dds = 60 * u - 180 * u2 + 120 * u3
    return s, ds, dds


def min_jerk_duration(q_from, q_to, v_max, min_duration: float = 1.0) -> float:
    """Shortest duration (s) of a minimum-jerk move whose peak speed stays within ``v_max``.

    The peak speed of a minimum-jerk move of amplitude d over T is 1.875 d / T.

    Parameters
    ----------
    q_from, q_to : array_like, (n,)
        rad.
    v_max : array_like, (n,)
        Allowed peak speed per joint (rad/s), > 0.
    """
    d = np.abs(np.asarray(q_to, float) - np.asarray(q_from, float))
    v = np.asarray(v_max, float)
    if np.any(v <= 0):
        raise ValueError(f"v_max must be > 0, got {v.tolist()}")
    return float(max(min_duration, np.max(1.875 * d / v)))


def min_jerk(q_from, q_to, duration: float, dt: float):
    """Minimum-jerk trajectory sampled every ``dt`` from 0 to ``duration`` inclusive.

    Returns
    -------
    t : ndarray, (m,)
    q, qd, qdd : ndarray, (m, n)
        rad, rad/s, rad/s^2; starts and ends at rest with zero acceleration.
    """
    q0, q1 = np.asarray(q_from, float), np.asarray(q_to, float)
    if q0.shape != q1.shape or q0.ndim != 1:
        raise ValueError(f"q_from and q_to must be vectors of one shape, got {q0.shape}, {q1.shape}")
    if not duration > 0 or not dt > 0:
        raise ValueError(f"duration and dt must be > 0, got {duration}, {dt}")
    m = int(np.ceil(duration / dt - 1e-9)) + 1
    t = np.arange(m) * dt
    s, ds, dds = min_jerk_profile(t / duration)
    d = (q1 - q0)[None, :]
    return t, q0 + d * s[:, None], d * (ds / duration)[:, None], d * (dds / duration ** 2)[:, None]
