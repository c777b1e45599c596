"""Ballistic flight of the ball once the string is slack (no ROS).

While the string is slack nothing acts on the ball but gravity (the simulator has no air
drag, and the seed's model switches the ball to "a ballistic point mass" then), so its
centre follows ``p(t) = p0 + v0 t + g t^2 / 2``. The catching phase of the SARSA route
(Nemec et al. 2010) uses the closed-form answer to "where and when does the ball come down
through a given plane" to move the cup under the ball.

All vectors are world-frame, SI units (m, m/s, s); gravity defaults to ``(0, 0, -9.81)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = ["GRAVITY", "Crossing", "position", "velocity", "crossing_down", "apex_height",
           "velocity_from_positions", "string_slack"]

#: m/s^2, world z up (MuJoCo's default gravity, as in the simulator)
GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class Crossing:
    """Where and when the ball comes down through a horizontal plane.

    Attributes
    ----------
    time : float
        s from the prediction's start until the crossing (>= 0).
    position : ndarray, (3,)
        Ball centre at the crossing (m, world); its z is the plane's height.
    velocity : ndarray, (3,)
        Ball velocity at the crossing (m/s); its z is < 0 (coming down).
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray


def _vec3(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers, got {np.asarray(x).tolist()}")
    return arr


def position(p0, v0, t, gravity=GRAVITY) -> np.ndarray:
    """Ball centre after ``t`` s of free flight.

    Parameters
    ----------
    p0, v0 : array_like, (3,)
        Position (m) and velocity (m/s) at t = 0.
    t : float or array_like, (n,)
        s.
    gravity : array_like, (3,)
        m/s^2.

    Returns
    -------
    ndarray, (3,) or (n, 3)
    """
    p0, v0, g = _vec3(p0, "p0"), _vec3(v0, "v0"), _vec3(gravity, "gravity")
    t = np.asarray(t, dtype=float)
    tt = t[..., None]
    return p0 + v0 * tt + 0.5 * g * tt ** 2


def velocity(v0, t, gravity=GRAVITY) -> np.ndarray:
    """Ball velocity (m/s), shape (3,) or (n, 3), after ``t`` s of free flight from ``v0``."""
    v0, g = _vec3(v0, "v0"), _vec3(gravity, "gravity")
    return v0 + g * np.asarray(t, dtype=float)[..., None]


def crossing_down(p0, v0, height: float, gravity=GRAVITY) -> Optional[Crossing]:
    """The ball's downward passage through the horizontal plane ``z = height``.

    Solves ``p0_z + v0_z t + g_z t^2 / 2 = height`` for the later root (the ball moving
    down), with ``g_z < 0``.

    Parameters
    ----------
    p0, v0 : array_like, (3,)
        Ball centre (m) and velocity (m/s) now, world frame.
    height : float
        m, the plane's z.

    Returns
    -------
    Crossing or None
        None when the flight never reaches the plane (its apex is below it).
    """
    p0, v0, g = _vec3(p0, "p0"), _vec3(v0, "v0"), _vec3(gravity, "gravity")
    gz = g[2]
    if not gz < 0:
        raise ValueError(f"gravity must point down (gravity[2] < 0), got {g.tolist()}")
    # 0.5 gz t^2 + v0z t + (p0z - h) = 0; the larger root is the descending passage
    disc = v0[2] ** 2 - 2.0 * gz * (p0[2] - float(height))
    if disc < 0:
        return None
    t = (-v0[2] - math.sqrt(disc)) / gz
    if t < 0:
        return None
    return Crossing(time=float(t), position=p0 + v0 * t + 0.5 * g * t * t, velocity=v0 + g * t)


def apex_height(p0, v0, gravity=GRAVITY) -> float:
    """Highest z (m) of the flight from ``p0``, ``v0`` (``p0_z`` when already falling)."""
    p0, v0, g = _vec3(p0, "p0"), _vec3(v0, "v0"), _vec3(gravity, "gravity")
    if v0[2] <= 0:
        return float(p0[2])
    return float(p0[2] - v0[2] ** 2 / (2.0 * g[2]))


def velocity_from_positions(p_prev, p_now, dt: float, gravity=GRAVITY) -> np.ndarray:
    """Velocity (3,) m/s *now* of a ball in free flight, from two positions ``dt`` s apart.

    The difference quotient is the velocity at the middle of the interval; half a period of
    gravity brings it to the end: ``(p_now - p_prev) / dt + g dt / 2`` (exact for a parabola).
    This is how a motion-capture stream (positions only) gives the predictor its velocity.
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    return (_vec3(p_now, "p_now") - _vec3(p_prev, "p_prev")) / dt + 0.5 * _vec3(gravity, "gravity") * dt


def string_slack(ball_pos, anchor_pos, length: float, margin: float = 0.005) -> bool:
    """True when the ball is closer to the anchor than ``length - margin`` (m): the string
    exerts nothing and the ball flies ballistically."""
    d = np.linalg.norm(_vec3(ball_pos, "ball_pos") - _vec3(anchor_pos, "anchor_pos"))
    return bool(d < float(length) - float(margin))
