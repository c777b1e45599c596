"""The ball's free flight estimated from measured positions (no ROS).

Once the string is slack only gravity acts on the ball (:mod:`ballcup_ros.task.ballistic`), so
each axis follows ``p(t) = p0 + v0 (t - t0) + g (t - t0)^2 / 2`` with ``g`` known: fitting
``p0, v0`` to the samples is linear least squares, kept as running sums (constant work per
sample). Samples are taken by their *capture* time (motion capture stamps them when it sees the
ball), so late samples land where they belong; a sample repeated (the same capture time, a lost
frame held over) or not finite is dropped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ballcup_ros.task.ballistic import GRAVITY, Crossing, crossing_down

__all__ = ["FlightFit", "FlightState"]


@dataclass(frozen=True)
class FlightState:
    """The fitted flight at a time ``t``.

    Attributes
    ----------
    t : float
        s, on the samples' time line.
    position, velocity : ndarray, (3,)
        m and m/s, world.
    position_std : float
        m, 1 sigma of the position per axis (from the fit's residuals).
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    position_std: float


class FlightFit:
    """Least-squares ballistic fit of ball positions with known gravity.

    Parameters
    ----------
    gravity : array_like, (3,)
        m/s^2.
    noise_floor : float
        m: the residual scale is never taken below this (a handful of samples can fit a
        parabola too well to say how good it is).
    """

    def __init__(self, gravity=GRAVITY, noise_floor: float = 5e-4):
        self.g = np.asarray(gravity, dtype=float).copy()
        if self.g.shape != (3,) or not np.all(np.isfinite(self.g)):
            raise ValueError(f"gravity must be 3 finite numbers, got {gravity!r}")
        if not noise_floor > 0:
            raise ValueError(f"noise_floor must be > 0 m, got {noise_floor!r}")
        self.noise_floor = float(noise_floor)
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self.n = 0
        self.t0: Optional[float] = None
        self._origin = np.zeros(3)
        self.t_last: Optional[float] = None
        self._s1 = self._s2 = 0.0
        self._sy = np.zeros(3)
        self._sty = np.zeros(3)
        self._syy = 0.0
        self._solved = None

    @property
    def span(self) -> float:
        """s between the first and the last sample (0 before two)."""
        return 0.0 if self.t0 is None else self.t_last - self.t0

    def add(self, t: float, position) -> bool:
        """Take the sample ``position`` (3,) m captured at ``t`` s; False when dropped (not
        finite, or not later than the last sample: a repeat or a reordered one)."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not math.isfinite(float(p.sum())) or not math.isfinite(t):
            return False
        if self.t_last is not None and t <= self.t_last:
            return False
        if self.t0 is None:
            self.t0, self._origin = float(t), p.copy()   # sums about the first sample: well conditioned
        tau = float(t) - self.t0
        y = p - self._origin - 0.5 * self.g * tau * tau
        self.n += 1
        self._s1 += tau
        self._s2 += tau * tau
        self._sy += y
        self._sty += tau * y
        self._syy += float(y @ y)
        self.t_last = float(t)
        self._solved = None
        return True

    def _solve(self):
        """(p0 (3,), v0 (3,), inverse normal matrix (2, 2), residual scale m) at t0."""
        if self._solved is None:
            if self.n < 2 or self.span <= 0.0:
                raise ValueError(f"a flight fit needs 2 samples at different times, has {self.n}")
            n, s1, s2 = float(self.n), self._s1, self._s2
            det = n * s2 - s1 * s1
            inv = np.array([[s2, -s1], [-s1, n]]) / det
            p0 = inv[0, 0] * self._sy + inv[0, 1] * self._sty
            v0 = inv[1, 0] * self._sy + inv[1, 1] * self._sty
            rss = max(0.0, self._syy - float(p0 @ self._sy) - float(v0 @ self._sty))
            p0 = p0 + self._origin
            dof = 3 * self.n - 6
            scale = math.sqrt(rss / dof) if dof > 0 else 0.0
            self._solved = (p0, v0, inv, scale)
        return self._solved

    @property
    def residual(self) -> float:
        """m, RMS residual of the fit per axis (0 with 2 samples)."""
        return self._solve()[3]

    def state(self, t: float) -> FlightState:
        """The fitted flight at ``t`` s (ValueError before 2 samples)."""
        p0, v0, inv, scale = self._solve()
        tau = float(t) - self.t0
        pos = p0 + v0 * tau + 0.5 * self.g * tau * tau
        vel = v0 + self.g * tau
        sigma = max(scale, self.noise_floor)
        var = inv[0, 0] + 2.0 * inv[0, 1] * tau + inv[1, 1] * tau * tau
        return FlightState(float(t), pos, vel, sigma * math.sqrt(max(var, 0.0)))

    def crossing_down(self, height: float, t: Optional[float] = None) -> Optional[Crossing]:
        """The fitted flight's downward passage through the plane ``z = height`` (m), its
        ``time`` counted from ``t`` (default the last sample's); None when it never gets there."""
        now = self.state(self.t_last if t is None else t)
        return crossing_down(now.position, now.velocity, height, self.g)

    def positions(self, times: np.ndarray) -> np.ndarray:
        """Fitted positions (n, 3) m at ``times`` (n,) s."""
        p0, v0, _, _ = self._solve()
        tau = np.asarray(times, dtype=float)[:, None] - self.t0
        return p0 + v0 * tau + 0.5 * self.g * tau * tau

    def position_std(self, times: np.ndarray) -> np.ndarray:
        """1-sigma position uncertainty per axis (n,) m at ``times`` (n,) s."""
        _, _, inv, scale = self._solve()
        tau = np.asarray(times, dtype=float) - self.t0
        var = inv[0, 0] + 2.0 * inv[0, 1] * tau + inv[1, 1] * tau * tau
        return max(scale, self.noise_floor) * np.sqrt(np.maximum(var, 0.0))
