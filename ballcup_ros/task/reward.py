"""The ball-in-a-cup reward and success test, computed from poses alone (no rclpy).

The seed's reward (Kober & Peters): at the time ``t_c`` when the ball passes the plane of
the cup's rim *moving downward relative to the cup*,

    r(t_c) = exp(-alpha * d**2),    d = |in-plane offset of the ball from the rim centre| (m),

with ``alpha = 100``; ``r(t) = 0`` at every other time, so the return of an episode is
``r(t_c)`` of its first downward crossing, or 0 when there is none.

Geometry and conventions
------------------------
* ``cup_pos`` is the **rim centre** (what ``/cup/pose`` and ``BallCupSim.cup_pos`` give),
  ``cup_axis`` the unit vector out of the opening (the z axis of ``/cup/pose``; use
  :func:`quaternion_z_axis` to get it from geometry_msgs quaternions ``(x, y, z, w)``).
* The signed height of the ball above the rim plane is ``h = (ball - rim) . axis``.
  A downward crossing happens between ticks ``k`` and ``k+1`` when ``h_k > 0`` and
  ``h_{k+1} <= 0``. The crossing instant and the in-plane offset there are interpolated
  linearly between the two ticks (ball and cup positions and the axis are interpolated,
  the axis renormalised, and the offset is the part of ``ball - rim`` orthogonal to it).
* The crossing plane may be raised by ``crossing_offset`` (m) along the axis. The learner
  uses the ball's radius (``config/learner.yaml``: ``crossing_offset``): the ball "passes
  the rim" when its *lowest point* does, i.e. its centre crosses the plane one radius above
  the rim. With the centre plane (offset 0) a ball that lands on the rim lip never gets its
  centre down to the rim plane there: it bounces off and crosses later, outside the outer
  wall, so every lip hit scores about the same ``exp(-alpha (r_out + r_ball)^2)`` - a flat
  plateau the learner cannot climb (docs/learning.md). With the raised plane a lip hit
  scores where it hit. For a ball falling into the cup both give the same ``d``.
* Only the **first** downward crossing counts. A ball that rises from below, hits the
  cup's underside and falls never has ``h > 0``, so it scores 0; a ball that goes up
  beside the cup above the rim plane and falls back beside it crosses downward at its
  lateral distance and scores ``exp(-alpha d^2)`` (0.37 at 10 cm).
* In the cup (consistent with :meth:`ballcup_ros.sim.simulator.BallCupSim.ball_in_cup`): the ball
  centre is strictly within ``inner_radius`` of the cup axis and ``-depth <= h <= 0``.
* Success: the ball is in the cup at every sample of the last ``window`` (0.5 s) of the
  recording.

All positions share one world frame (m); times are in s and strictly increasing. The
ball and the cup must be sampled at the same instants (resample recordings first);
non-finite samples (e.g. motion-capture dropouts) are rejected, fill or cut them first.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_SUCCESS_WINDOW",
    "RimCrossing",
    "EpisodeScore",
    "quaternion_z_axis",
    "rim_heights",
    "rim_reward",
    "ball_in_cup",
    "success",
    "score_episode",
]

DEFAULT_ALPHA = 100.0
"""1/m^2, the seed's scaling of the squared miss distance."""

DEFAULT_SUCCESS_WINDOW = 0.5
"""s, the ball must stay in the cup for this long at the end of an episode."""


@dataclass(frozen=True)
class RimCrossing:
    """The outcome of :func:`rim_reward`.

    Attributes
    ----------
    reward : float
        ``exp(-alpha * miss_distance**2)`` at the first downward rim crossing, 0.0 when
        the ball never crosses the rim plane downward.
    t_c : float or None
        Interpolated crossing time (s), None without a crossing.
    miss_distance : float or None
        In-plane distance (m) between ball centre and rim centre at ``t_c``.
    point : ndarray, shape (3,), or None
        Ball centre at ``t_c`` (m, world frame).
    offset : ndarray, shape (3,), or None
        In-plane vector from the rim centre to the ball centre at ``t_c`` (m, world);
        ``miss_distance == norm(offset)``.
    index : int or None
        The crossing lies between samples ``index`` and ``index + 1``.
    """

    reward: float
    t_c: Optional[float] = None
    miss_distance: Optional[float] = None
    point: Optional[np.ndarray] = None
    offset: Optional[np.ndarray] = None
    index: Optional[int] = None

    @property
    def crossed(self) -> bool:
        """True when the ball passed the rim plane downward."""
        return self.t_c is not None


@dataclass(frozen=True)
class EpisodeScore:
    """Reward and success of one episode (see :func:`score_episode`).

    Attributes
    ----------
    reward : float
        The episode's return, ``crossing.reward``.
    success : bool
        Ball in the cup throughout the last ``window`` seconds.
    crossing : RimCrossing
        Details of the first downward rim crossing.
    in_cup : ndarray of bool, shape (n,)
        The per-sample in-cup test.
    """

    reward: float
    success: bool
    crossing: RimCrossing
    in_cup: np.ndarray


# -- validation ------------------------------------------------------------------------------

def _as_times(t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 1:
        raise ValueError(f"t: expected shape (n,) with n >= 1, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t: contains non-finite values")
    if t.shape[0] > 1 and not np.all(np.diff(t) > 0):
        k = int(np.argmax(~(np.diff(t) > 0)))
        raise ValueError(f"t: must be strictly increasing, but t[{k + 1}] = {t[k + 1]!r} "
                         f"<= t[{k}] = {t[k]!r}")
    return t


def _as_points(x, name: str, n: int, allow_single: bool) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if allow_single and x.shape == (3,):
        x = np.broadcast_to(x, (n, 3))
    if x.shape != (n, 3):
        expected = f"({n}, 3)" + (" or (3,)" if allow_single else "")
        raise ValueError(f"{name}: expected shape {expected}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = int(np.argmax(~np.all(np.isfinite(x), axis=1)))
        raise ValueError(f"{name}: contains non-finite values (first at sample {bad})")
    return x


def _as_axes(a, n: int) -> np.ndarray:
    a = _as_points(a, "cup_axis", n, allow_single=True)
    norm = np.linalg.norm(a, axis=1)
    if np.any(norm < 1e-9):
        bad = int(np.argmax(norm < 1e-9))
        raise ValueError(f"cup_axis: must be non-zero (unit vectors expected), "
                         f"sample {bad} has norm {norm[bad]!r}")
    return a / norm[:, None]


def _check_positive(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return v


def _check_offset(value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"crossing_offset: expected a finite number >= 0 (m), got {value!r}") from None
    if not (np.isfinite(v) and v >= 0):
        raise ValueError(f"crossing_offset: expected a finite number >= 0 (m), got {value!r}")
    return v


def _n_from(ball_pos) -> int:
    shape = np.shape(ball_pos)
    if len(shape) != 2 or shape[1] != 3:
        raise ValueError(f"ball_pos: expected shape (n, 3), got {tuple(shape)}")
    return int(shape[0])


# -- public API ------------------------------------------------------------------------------

def quaternion_z_axis(q) -> np.ndarray:
    """The z axis (third rotation-matrix column) of orientation quaternions.

    Parameters
    ----------
    q : array_like, shape (4,) or (n, 4)
        Quaternions in geometry_msgs order ``(x, y, z, w)``; normalised here (a zero
        quaternion raises ValueError).

    Returns
    -------
    ndarray, shape (3,) or (n, 3)
        Unit vectors in the parent frame; for ``/cup/pose`` this is the cup axis out of the
        opening.
    """
    q = np.asarray(q, dtype=float)
    single = q.shape == (4,)
    q2 = q.reshape(1, 4) if single else q
    if q2.ndim != 2 or q2.shape[1] != 4:
        raise ValueError(f"q: expected shape (4,) or (n, 4) (x, y, z, w), got {q.shape}")
    if not np.all(np.isfinite(q2)):
        raise ValueError("q: contains non-finite values")
    norm = np.linalg.norm(q2, axis=1)
    if np.any(norm < 1e-12):
        raise ValueError(f"q: zero quaternion at sample {int(np.argmax(norm < 1e-12))}")
    x, y, z, w = (q2 / norm[:, None]).T
    axis = np.stack([2.0 * (x * z + w * y),
                     2.0 * (y * z - w * x),
                     1.0 - 2.0 * (x * x + y * y)], axis=1)
    return axis[0] if single else axis


def rim_heights(ball_pos, cup_pos, cup_axis) -> np.ndarray:
    """Signed height (m) of the ball centre above the rim plane, ``(ball - rim) . axis``.

    Parameters
    ----------
    ball_pos : array_like, shape (n, 3)
        Ball centre (m, world).
    cup_pos : array_like, shape (n, 3) or (3,)
        Rim centre (m, world).
    cup_axis : array_like, shape (n, 3) or (3,)
        Cup axis out of the opening (normalised here).

    Returns
    -------
    ndarray, shape (n,)
        Positive above the rim plane (outside, on the opening side), negative below.
    """
    n = _n_from(ball_pos)
    b = _as_points(ball_pos, "ball_pos", n, allow_single=False)
    c = _as_points(cup_pos, "cup_pos", n, allow_single=True)
    a = _as_axes(cup_axis, n)
    return np.einsum("ij,ij->i", b - c, a)


def rim_reward(t, ball_pos, cup_pos, cup_axis, alpha: float = DEFAULT_ALPHA,
               crossing_offset: float = 0.0) -> RimCrossing:
    """The seed's reward at the first downward crossing of the rim plane.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), strictly increasing.
    ball_pos : array_like, shape (n, 3)
        Ball centre (m, world frame).
    cup_pos : array_like, shape (n, 3) or (3,)
        Rim centre (m, world frame); (3,) for a cup that does not move.
    cup_axis : array_like, shape (n, 3) or (3,)
        Cup axis out of the opening, world frame (normalised here). From ``/cup/pose``
        quaternions use :func:`quaternion_z_axis`.
    alpha : float, optional
        Scaling of the squared miss distance (1/m^2), default 100.
    crossing_offset : float, optional
        Height (m, >= 0) of the crossing plane above the rim plane along the axis: 0 (the
        default) tests the ball centre against the rim plane; the ball radius tests the
        ball's lowest point (what the learner uses, see the module notes).

    Returns
    -------
    RimCrossing
        ``reward = exp(-alpha d^2)`` with ``d`` the in-plane distance between ball and rim
        centre at the interpolated crossing time, or ``reward = 0`` (and ``t_c = None``)
        when the ball never passes the rim plane from above (``h > 0``) to on/below it
        (``h <= 0``).

    Raises
    ------
    ValueError
        On a wrong shape (the message names the variable, the expected and the actual
        shape), non-finite values, non-increasing ``t``, a zero axis or a bad ``alpha``.
    """
    alpha = _check_positive(alpha, "alpha")
    crossing_offset = _check_offset(crossing_offset)
    t = _as_times(t)
    n = t.shape[0]
    b = _as_points(ball_pos, "ball_pos", n, allow_single=False)
    c = _as_points(cup_pos, "cup_pos", n, allow_single=True)
    a = _as_axes(cup_axis, n)
    rel = b - c
    h = np.einsum("ij,ij->i", rel, a) - crossing_offset
    down = np.nonzero((h[:-1] > 0.0) & (h[1:] <= 0.0))[0]
    if down.size == 0:
        return RimCrossing(reward=0.0)
    k = int(down[0])
    s = h[k] / (h[k] - h[k + 1])            # in (0, 1]: h_k > 0 >= h_{k+1}
    t_c = t[k] + s * (t[k + 1] - t[k])
    rel_c = rel[k] + s * (rel[k + 1] - rel[k])
    a_c = a[k] + s * (a[k + 1] - a[k])
    norm = np.linalg.norm(a_c)
    if norm < 1e-9:                       # the axis flipped between two ticks
        a_c = a[k + 1] if s >= 0.5 else a[k]
    else:
        a_c = a_c / norm
    offset = rel_c - np.dot(rel_c, a_c) * a_c
    d = float(np.linalg.norm(offset))
    point = b[k] + s * (b[k + 1] - b[k])
    return RimCrossing(reward=float(np.exp(-alpha * d * d)), t_c=float(t_c),
                       miss_distance=d, point=point, offset=offset, index=k)


def ball_in_cup(ball_pos, cup_pos, cup_axis, cup) -> np.ndarray:
    """Per-sample in-cup test from poses and the cup's geometry.

    Consistent with :meth:`ballcup_ros.sim.simulator.BallCupSim.ball_in_cup`: the ball centre is
    strictly within ``cup.inner_radius`` of the cup axis and between the inner bottom
    (``cup.depth`` below the rim centre along the axis) and the rim plane, both inclusive.

    Parameters
    ----------
    ball_pos : array_like, shape (n, 3)
        Ball centre (m, world).
    cup_pos : array_like, shape (n, 3) or (3,)
        Rim centre (m, world), as on ``/cup/pose``.
    cup_axis : array_like, shape (n, 3) or (3,)
        Cup axis out of the opening (normalised here).
    cup : CupGeometry
        Or any object with ``inner_radius`` and ``depth`` attributes (m).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    try:
        radius, depth = cup.inner_radius, cup.depth
    except AttributeError:
        raise ValueError(f"cup: expected a CupGeometry (inner_radius, depth), "
                         f"got {type(cup).__name__}") from None
    radius = _check_positive(radius, "cup.inner_radius")
    depth = _check_positive(depth, "cup.depth")
    n = _n_from(ball_pos)
    b = _as_points(ball_pos, "ball_pos", n, allow_single=False)
    c = _as_points(cup_pos, "cup_pos", n, allow_single=True)
    a = _as_axes(cup_axis, n)
    rel = b - c
    h = np.einsum("ij,ij->i", rel, a)
    radial = np.linalg.norm(rel - h[:, None] * a, axis=1)
    return (radial < radius) & (h >= -depth) & (h <= 0.0)


def success(t, in_cup, window: float = DEFAULT_SUCCESS_WINDOW) -> bool:
    """True when the ball is in the cup at every sample of the last ``window`` seconds.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), strictly increasing.
    in_cup : array_like of bool, shape (n,)
        Per-sample in-cup flags (e.g. from :func:`ball_in_cup` or a simulator).
    window : float, optional
        Length (s) of the final stretch, default 0.5. The samples with
        ``t >= t[-1] - window`` (to 1e-9 s) are tested.

    Raises
    ------
    ValueError
        On bad shapes, or when the recording is shorter than ``window`` (it cannot show
        that the ball stayed in the cup for that long).
    """
    window = _check_positive(window, "window")
    t = _as_times(t)
    flags = np.asarray(in_cup)
    if flags.shape != t.shape:
        raise ValueError(f"in_cup: expected shape {t.shape} (like t), got {flags.shape}")
    if flags.dtype != bool:
        if not np.all(np.isin(flags, (0, 1))):
            raise ValueError("in_cup: expected booleans (or 0/1)")
        flags = flags.astype(bool)
    span = t[-1] - t[0]
    if span < window - 1e-9:
        raise ValueError(f"t: spans {span!r} s, shorter than the success window {window!r} s")
    last = t >= t[-1] - window - 1e-9
    return bool(np.all(flags[last]))


def score_episode(t, ball_pos, cup_pos, cup_axis, cup, alpha: float = DEFAULT_ALPHA,
                  window: float = DEFAULT_SUCCESS_WINDOW,
                  crossing_offset: float = 0.0) -> EpisodeScore:
    """Reward and success of an episode from recorded poses alone.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), strictly increasing.
    ball_pos : array_like, shape (n, 3)
        Ball centre (m, world).
    cup_pos : array_like, shape (n, 3) or (3,)
        Rim centre (m, world).
    cup_axis : array_like, shape (n, 3) or (3,)
        Cup axis out of the opening.
    cup : CupGeometry
        Supplies ``inner_radius`` and ``depth`` (m).
    alpha : float, optional
        1/m^2, default 100.
    window : float, optional
        Success window (s), default 0.5.
    crossing_offset : float, optional
        Height (m) of the crossing plane above the rim plane (see :func:`rim_reward`).

    Returns
    -------
    EpisodeScore
    """
    crossing = rim_reward(t, ball_pos, cup_pos, cup_axis, alpha=alpha,
                          crossing_offset=crossing_offset)
    flags = ball_in_cup(ball_pos, cup_pos, cup_axis, cup)
    return EpisodeScore(reward=crossing.reward, success=success(t, flags, window),
                        crossing=crossing, in_cup=flags)
