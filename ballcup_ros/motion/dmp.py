"""Discrete dynamical movement primitives (Ijspeert/Schaal 2007), one per joint, no rclpy.

A :class:`DMP` holds ``n_joints`` independent one-dimensional DMPs that share one phase.
The API follows the ``movement_primitives`` library: construct, configure (start, goal,
duration), imitate a demonstration, roll out open loop; the weights are one flat vector
for learners.

Equations (``T`` = duration in s, ``tau = 0.5 / T``, per joint)::

    canonical      dx/dt = -tau * alpha_x * x,                 x(0) = 1
    transformation dz/dt = tau * (alpha_z * (beta_z * (g - y) - z) + f(x))
                   dy/dt = tau * z,                             y(0) = start, z(0) = 0
    forcing        f(x)  = sum_i psi_i(x) w_i x / sum_i psi_i(x)      (amplitude scaling s = 1)
                   psi_i(x) = exp(-0.5 * D_i * (x - c_i)**2)

with ``alpha_z = 25``, ``beta_z = alpha_z / 4 = 6.25`` (critically damped), ``alpha_x =
alpha_z / 3``. The phase reaches ``x(T) = exp(-alpha_x / 2) = 0.0155`` at the duration; the
centres ``c_i = exp(-alpha_x * t_i)``, ``t_i`` evenly spaced on ``[0, 0.5]``, are therefore
evenly spaced in time over ``[0, T]``; ``D_i = 1 / (0.55 * (c_{i+1} - c_i))**2``, the last
repeated. The point attractor alone is ``y = g + (y0 - g) (1 + w t) exp(-w t)`` with
``w = tau * alpha_z / 2 = 6.25 / T`` (time constant ``T / 6.25``).

Integration: the transformation system is linear with the forcing as input, so it is
discretised exactly at the sampling step ``dt`` with the forcing interpolated linearly
between samples (first-order hold). As the system is also linear in the weights, the
response to every basis function is integrated once per (duration, dt, n_basis) and
cached; a rollout is then ``q = g + (start - g) p(t) + R @ weights.T`` - a few small
matrix products, bit-for-bit deterministic. After the duration the forcing term is off,
so the attractor alone brings the joints to rest at the goal. See ``docs/dmp.md``.

Example
-------
>>> from ballcup_ros.motion.dmp import DMP
>>> dmp = DMP(n_joints=7, n_basis=31).fit(t, q)          # t (n,), q (n, 7)
>>> t_r, q_r, qd_r, qdd_r = dmp.rollout()                  # sampled every dt
>>> theta = dmp.weights_flat.copy(); dmp.weights_flat = theta + eps   # learners
>>> dmp.prepare(t_end=4.0); q_k, qd_k, qdd_k = dmp.reference(k)      # per control tick
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ballcup_ros.motion.basis import _centres_widths, _features, _log_psi
from ballcup_ros.motion.canonical import ALPHA_X, ALPHA_Z, BETA_Z, TAU_PER_DURATION, phase
from ballcup_ros.motion.checks import (
    _as_float_array, _check_count, _check_finite, _check_positive, _check_shape, _check_time, _readonly)
from ballcup_ros.motion.fitting import (
    DEFAULT_METHOD, DEFAULT_REGULARIZATION, METHODS, _check_method, _derivatives, _ridge, _sample_grid)
from ballcup_ros.motion.responses import _responses

__all__ = [
    "DMP", "ALPHA_Z", "BETA_Z", "ALPHA_X", "TAU_PER_DURATION", "METHODS", "DEFAULT_METHOD",
    "DEFAULT_REGULARIZATION",
]

FORMAT = "ballcup_ros.dmp"          # the file format's name (not a module path): kept so old files load
FORMAT_VERSION = 1


# ----------------------------------------------------------------------------- DMP

class DMP:
    """Discrete DMPs for ``n_joints`` joints sharing one phase (Ijspeert/Schaal 2007).

    Parameters
    ----------
    n_joints : int, default 7
        Number of joints (independent transformation systems).
    n_basis : int, default 31
        Gaussian basis functions per joint (>= 2); the policy has ``n_joints * n_basis``
        weights.
    duration : float, default 3.0
        Movement duration ``T`` in s; ``tau = 0.5 / T``. Settable (temporal scaling).
    dt : float, default 0.002
        Sampling step of :meth:`rollout` in s (500 Hz).

    Attributes
    ----------
    weights : ndarray, (n_joints, n_basis)
        Forcing-term weights (units of the forcing term: rad of the scaled-time
        acceleration, amplitude scaling ``s = 1``). Read-only view; assign to change.
    weights_flat : ndarray, (n_joints * n_basis,)
        The same weights, row-major (joint after joint). Read-only view; assign to change.
    start, goal : ndarray, (n_joints,)
        Start and goal positions in rad. Settable.
    method : str or None
        Imitation method of the last :meth:`fit` (None before any fit).
    metadata : dict
        Free-form, JSON-serialisable information saved with the DMP (e.g. the source bag).
    fit_info : dict or None
        Diagnostics of the last :meth:`fit`: method, n_samples, regularization and the RMS
        residual per joint of what was regressed (``position_rms`` in rad for "position",
        ``forcing_rms`` for "lstsq"/"lwr").
    """

    def __init__(self, n_joints: int = 7, n_basis: int = 31, duration: float = 3.0,
                 dt: float = 0.002):
        self._n_joints = _check_count(n_joints, "n_joints", 1)
        self._n_basis = _check_count(n_basis, "n_basis", 2)
        self._duration = _check_positive(duration, "duration")
        self._dt = _check_positive(dt, "dt")
        self._check_timing(self._duration, self._dt)
        self._c, self._d = _centres_widths(self._n_basis)
        self._weights = np.zeros((self._n_joints, self._n_basis))
        self._start = np.zeros(self._n_joints)
        self._goal = np.zeros(self._n_joints)
        self.method: str | None = None
        self.metadata: dict = {}
        self.fit_info: dict | None = None
        self._version = 0
        self._prepared: tuple | None = None      # (version, t_end, (t, q, qd, qdd))
        self._prepared_t_end: float | None = None
        self._zeros = _readonly(np.zeros(self._n_joints))

    # ------------------------------------------------------------------ properties
    @staticmethod
    def _check_timing(duration: float, dt: float) -> None:
        if dt > duration:
            raise ValueError(f"dt must be <= duration, got dt = {dt!r} > duration = {duration!r}")

    def _changed(self) -> None:
        self._version += 1

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return self._n_joints

    @property
    def n_basis(self) -> int:
        """Basis functions per joint."""
        return self._n_basis

    @property
    def n_weights(self) -> int:
        """Total number of weights, ``n_joints * n_basis``."""
        return self._n_joints * self._n_basis

    @property
    def duration(self) -> float:
        """Movement duration ``T`` in s; setting it rescales time, the path is unchanged."""
        return self._duration

    @duration.setter
    def duration(self, value: float) -> None:
        value = _check_positive(value, "duration")
        self._check_timing(value, self._dt)
        self._duration = value
        self._changed()

    @property
    def dt(self) -> float:
        """Sampling step of rollouts in s."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        value = _check_positive(value, "dt")
        self._check_timing(self._duration, value)
        self._dt = value
        self._changed()

    @property
    def tau(self) -> float:
        """Temporal scaling factor ``0.5 / duration`` in 1/s."""
        return TAU_PER_DURATION / self._duration

    @property
    def n_steps(self) -> int:
        """Number of dt steps of the movement, ``round(duration / dt)``; rollout has n_steps + 1 samples."""
        return int(round(self._duration / self._dt))

    @property
    def centers(self) -> np.ndarray:
        """Basis centres in phase, (n_basis,)."""
        return _readonly(self._c)

    @property
    def widths(self) -> np.ndarray:
        """Basis widths ``D_i``, (n_basis,)."""
        return _readonly(self._d)

    @property
    def weights(self) -> np.ndarray:
        """Forcing-term weights, (n_joints, n_basis), read-only view; assign to set."""
        return _readonly(self._weights)

    @weights.setter
    def weights(self, value: Any) -> None:
        self._weights = _check_shape(value, (self._n_joints, self._n_basis), "weights",
                                     f"(n_joints, n_basis) = {(self._n_joints, self._n_basis)}")
        self._changed()

    @property
    def weights_flat(self) -> np.ndarray:
        """All weights as one vector (n_joints * n_basis,), joint after joint; read-only view."""
        return _readonly(self._weights.reshape(-1))

    @weights_flat.setter
    def weights_flat(self, value: Any) -> None:
        flat = _check_shape(value, (self.n_weights,), "weights_flat",
                            f"(n_joints * n_basis,) = ({self.n_weights},)")
        self._weights = flat.reshape(self._n_joints, self._n_basis)
        self._changed()

    @property
    def n_params(self) -> int:
        """Parameters a learner varies: the weights (a coupled policy adds its gains)."""
        return self.n_weights

    @property
    def params_flat(self) -> np.ndarray:
        """The learner's parameter vector: :attr:`weights_flat`."""
        return self.weights_flat

    @params_flat.setter
    def params_flat(self, value: Any) -> None:
        self.weights_flat = value

    def get_weights(self) -> np.ndarray:
        """Copy of the flat weight vector, (n_joints * n_basis,) (movement_primitives API)."""
        return self._weights.reshape(-1).copy()

    def set_weights(self, weights: Any) -> "DMP":
        """Set the flat weight vector (n_joints * n_basis,); returns self."""
        self.weights_flat = weights
        return self

    @property
    def start(self) -> np.ndarray:
        """Start position in rad, (n_joints,); the rollout starts here at rest."""
        return _readonly(self._start)

    @start.setter
    def start(self, value: Any) -> None:
        self._start = _check_shape(value, (self._n_joints,), "start", f"(n_joints,) = ({self._n_joints},)")
        self._changed()

    @property
    def goal(self) -> np.ndarray:
        """Goal position in rad, (n_joints,); the attractor point."""
        return _readonly(self._goal)

    @goal.setter
    def goal(self, value: Any) -> None:
        self._goal = _check_shape(value, (self._n_joints,), "goal", f"(n_joints,) = ({self._n_joints},)")
        self._changed()

    def configure(self, start: Any = None, goal: Any = None, duration: float | None = None) -> "DMP":
        """Set any of start (n_joints,) rad, goal (n_joints,) rad and duration (s); returns self."""
        if start is not None:
            self.start = start
        if goal is not None:
            self.goal = goal
        if duration is not None:
            self.duration = duration
        return self

    def copy(self) -> "DMP":
        """An independent copy (weights, start, goal, timing, method, metadata)."""
        return DMP.from_dict(self.to_dict())

    def __repr__(self) -> str:
        return (f"DMP(n_joints={self._n_joints}, n_basis={self._n_basis}, "
                f"duration={self._duration!r}, dt={self._dt!r}, method={self.method!r})")

    # ------------------------------------------------------------------ phase and forcing
    def phase(self, t: Any) -> np.ndarray:
        """Phase ``x(t) = exp(-alpha_x tau t)``; t in s from the movement start, any shape."""
        return phase(t, self.tau)

    def features(self, t: Any) -> np.ndarray:
        """Regressors ``psi_i(x) x / sum_j psi_j(x)`` at times t (s), shape (len(t), n_basis)."""
        x = self.phase(np.atleast_1d(np.asarray(t, dtype=float)).ravel())
        return _features(x, self._c, self._d)

    def forcing(self, t: Any) -> np.ndarray:
        """Forcing term ``f`` at times t (s), shape (len(t), n_joints); 0 after the duration."""
        t = np.atleast_1d(np.asarray(t, dtype=float)).ravel()
        f = self.features(t) @ self._weights.T
        f[t > self._duration] = 0.0
        return f

    # ------------------------------------------------------------------ imitation
    def fit(self, t: Any, q: Any, qd: Any = None, qdd: Any = None, method: str | None = None, *,
            goal: Any = None, regularization: float | None = None,
            hold: float | None = None) -> "DMP":
        """Imitate a demonstration; sets start, goal, duration and weights; returns self.

        Parameters
        ----------
        t : array_like, (n_samples,)
            Sample times in s, strictly increasing (need not start at 0 nor be evenly
            spaced). The movement starts at ``t[0]``; ``duration = t[-1] - t[0]``.
        q : array_like, (n_samples, n_joints)
            Joint positions in rad. ``start = q[0]``, ``goal = q[-1]`` (unless ``goal``).
        qd, qdd : array_like, (n_samples, n_joints), optional
            Velocities (rad/s) and accelerations (rad/s^2), used by the forcing-target
            methods ("lstsq", "lwr"); missing ones are obtained by second-order finite
            differences of q (resp. qd). "position" needs neither and ignores them.
        method : {"position", "lstsq", "lwr"}, optional
            ``"position"`` (default, ``DEFAULT_METHOD``): all weights of a joint at once by
            ridge-regularised least squares on the demonstrated *positions*, through the
            exact rollout (which is linear in the weights) - no differentiation, so
            measurement noise is not amplified.
            ``"lstsq"``: all weights of a joint at once by ridge-regularised least squares
            on the forcing target ``f = qdd/tau^2 - alpha_z (beta_z (g - q) - qd/tau)``.
            ``"lwr"``: locally weighted regression of each weight on its own,
            ``w_i = sum psi_i x f / sum psi_i x^2`` (the seed's method).
        goal : array_like, (n_joints,), optional
            Attractor goal to fit against instead of ``q[-1]`` (e.g. a demonstration that
            has not settled). Keyword only.
        regularization : float, optional
            Ridge of "position" and "lstsq", relative to the mean diagonal of the normal
            matrix (default ``DEFAULT_REGULARIZATION``). Keyword only.
        hold : float, optional
            "position" only: the demonstration is taken to rest at the goal for ``hold`` s
            after its end (virtual samples at the demonstration's mean sampling rate,
            compared with the rollout, whose forcing is off after the duration), so the
            DMP arrives at rest instead of drifting after T. Default ``0.1 * duration``;
            0 disables. Keyword only.

        Returns
        -------
        DMP
            self, fitted.

        Raises
        ------
        ValueError
            Bad shapes, non-finite values, time not strictly increasing, unknown method,
            demonstration shorter than dt.
        """
        method = _check_method(method)
        t = _check_time(t)
        n, nj = t.shape[0], self._n_joints
        exp = f"(n_samples, n_joints) = {(n, nj)}"
        q = _check_shape(q, (n, nj), "q", exp)
        if qd is not None:
            qd = _check_shape(qd, (n, nj), "qd", exp)
        if qdd is not None:
            qdd = _check_shape(qdd, (n, nj), "qdd", exp)
        g = q[-1].copy() if goal is None else _check_shape(goal, (nj,), "goal", f"(n_joints,) = ({nj},)")
        reg = DEFAULT_REGULARIZATION if regularization is None else regularization
        if isinstance(reg, bool) or not isinstance(reg, (int, float)) or not math.isfinite(reg) or reg < 0:
            raise ValueError(f"regularization must be a finite number >= 0, got {regularization!r}")
        reg = float(reg)
        duration = float(t[-1] - t[0])
        self._check_timing(duration, self._dt)
        tau = TAU_PER_DURATION / duration
        rel = t - t[0]
        y0 = q[0].copy()
        info: dict = {"method": method, "n_samples": int(n)}
        if method == "position":
            hold = 0.1 * duration if hold is None else hold
            if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not math.isfinite(hold) \
                    or hold < 0:
                raise ValueError(f"hold must be a finite number >= 0 (s), got {hold!r}")
            n_move = int(round(duration / self._dt))
            n_hold = int(round(hold / self._dt))
            r = _responses(duration, self._dt, self._n_basis, n_move + max(n_hold, 1))
            ry, p = _sample_grid(rel, self._dt, (r["Ry"], r["Rv"]), (r["p"][:, None], r["pv"][:, None]))
            target = q - g - p * (y0 - g)                                     # (n, nj)
            a_fit, b_fit = ry, target
            if n_hold:
                # virtual samples k = n_move+1 .. n_move+n_hold at the goal, each weighted
                # like one demonstration sample spaced duration / (n - 1) apart
                sw = math.sqrt(self._dt * (n - 1) / duration)
                k = slice(n_move + 1, n_move + 1 + n_hold)
                a_fit = np.vstack([ry, sw * r["Ry"][k]])
                b_fit = np.vstack([target, -sw * r["p"][k, None] * (y0 - g)])
            weights = _ridge(a_fit, b_fit, reg)
            resid = ry @ weights.T - target
            info.update(regularization=reg, hold=float(hold),
                        position_rms=[float(v) for v in np.sqrt(np.mean(resid ** 2, axis=0))])
        else:
            if qd is None:
                qd = _derivatives(t, q)
            if qdd is None:
                qdd = _derivatives(t, qd)
            target = qdd / tau ** 2 - ALPHA_Z * (BETA_Z * (g - q) - qd / tau)  # (n, nj)
            x = np.exp(-ALPHA_X * tau * rel)
            phi = _features(x, self._c, self._d)                                # (n, nb)
            if method == "lwr":
                psi = np.exp(np.maximum(_log_psi(x, self._c, self._d), -700.0))  # no denormals
                num = (psi * x[:, None]).T @ target                             # (nb, nj)
                den = psi.T @ (x * x)                                           # (nb,)
                weights = np.divide(num, den[:, None], out=np.zeros_like(num),
                                    where=den[:, None] > 0).T
            else:
                weights = _ridge(phi, target, reg)
                info["regularization"] = reg
            resid = phi @ weights.T - target
            info["forcing_rms"] = [float(v) for v in np.sqrt(np.mean(resid ** 2, axis=0))]
        self._duration = duration
        self._start = y0
        self._goal = g
        self._weights = np.ascontiguousarray(weights)
        self.method = method
        self.fit_info = info
        self._changed()
        return self

    def imitate(self, t: Any, q: Any, qd: Any = None, qdd: Any = None, method: str | None = None,
                **kwargs) -> "DMP":
        """Alias of :meth:`fit` (movement_primitives name)."""
        return self.fit(t, q, qd, qdd, method, **kwargs)

    # ------------------------------------------------------------------ rollout
    def rollout(self, t_end: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Open-loop reference trajectory sampled every dt.

        Parameters
        ----------
        t_end : float, optional
            Horizon in s (default: the duration). Past the duration (samples
            ``k > n_steps``) the forcing term is off: the critically damped attractor
            alone brings the joints from their state at T to the goal (position and
            velocity continuous; time constant ``T / 6.25``).

        Returns
        -------
        t : ndarray, (n,)
            ``k * dt`` for k = 0 .. round(t_end / dt), s.
        q, qd, qdd : ndarray, (n, n_joints)
            Positions (rad), velocities (rad/s), accelerations (rad/s^2). ``q[0] = start``
            and ``qd[0] = 0`` exactly; qdd is the DMP's acceleration at each sample.

        Notes
        -----
        Exact discretisation of the linear transformation system with the forcing term
        linearly interpolated between samples; the per-basis responses are cached per
        timing, so a rollout costs three (n, n_basis) @ (n_basis, n_joints) products.
        Same inputs give the same bits.
        """
        n_steps = self.n_steps if t_end is None else self._steps_for(t_end)
        r = _responses(self._duration, self._dt, self._n_basis, n_steps)
        d0 = self._start - self._goal
        wt = self._weights.T
        q = r["Ry"] @ wt
        q += r["p"][:, None] * d0
        q += self._goal
        qd = r["Rv"] @ wt
        qd += r["pv"][:, None] * d0
        qdd = r["Ra"] @ wt
        qdd += r["pa"][:, None] * d0
        q[0] = self._start                      # exactly (g + (start - g) may round)
        return r["t"].copy(), q, qd, qdd

    def open_loop(self, t_end: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(t, q)`` of :meth:`rollout` (movement_primitives name)."""
        t, q, _, _ = self.rollout(t_end)
        return t, q

    def _steps_for(self, t_end: Any) -> int:
        try:
            t_end = float(t_end)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"t_end must be a number >= 0 (s), got {t_end!r}") from exc
        if not math.isfinite(t_end) or t_end < 0:
            raise ValueError(f"t_end must be a finite number >= 0 (s), got {t_end!r}")
        return int(round(t_end / self._dt))

    def position_at(self, t: Any) -> np.ndarray:
        """Positions (len(t), n_joints) in rad at arbitrary times t >= 0 (s from the start).

        Cubic Hermite interpolation of :meth:`rollout` (positions and velocities), so the
        error against the continuous DMP is O(dt^4); used to compare with demonstrations
        sampled off the dt grid.
        """
        t = np.atleast_1d(_as_float_array(t, "t")).ravel()
        _check_finite(t, "t")
        if np.any(t < 0):
            raise ValueError(f"t must be >= 0 (s from the movement start), got min {t.min()!r}")
        horizon = max(float(t.max()), self._duration) + self._dt
        _, q, qd, _ = self.rollout(horizon)
        return _sample_grid(t, self._dt, (q, qd))[0]

    # ------------------------------------------------------------------ streaming
    def prepare(self, t_end: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Precompute the reference that :meth:`reference` streams; returns it (read-only).

        Parameters
        ----------
        t_end : float, optional
            Horizon in s (default: the duration); remembered for later re-preparation.

        Returns
        -------
        t, q, qd, qdd : ndarray
            Exactly :meth:`rollout` ``(t_end)``, as read-only arrays.
        """
        if t_end is not None:
            self._steps_for(t_end)
        self._prepared_t_end = None if t_end is None else float(t_end)
        return self._trajectory()

    def _trajectory(self) -> tuple:
        t_end = self._prepared_t_end
        key = (self._version, t_end)
        if self._prepared is None or self._prepared[0] != key:
            arrays = tuple(_readonly(a) for a in self.rollout(t_end))
            self._prepared = (key, arrays)
        return self._prepared[1]

    def reference(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference at control tick k (time ``k * dt``), for streaming one tick at a time.

        Parameters
        ----------
        k : int
            Tick index >= 0.

        Returns
        -------
        q, qd, qdd : ndarray, (n_joints,)
            Read-only rows k of the prepared rollout (see :meth:`prepare`; re-prepared
            automatically, with the same horizon, after any change of weights, start, goal,
            duration or dt). Past the prepared horizon: ``(goal, 0, 0)`` - the reference
            holds the goal.
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"k must be an integer tick >= 0, got {k!r}")
        t, q, qd, qdd = self._trajectory()
        if k < len(t):
            return q[k], qd[k], qdd[k]
        return _readonly(self._goal), self._zeros, self._zeros

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """JSON/YAML-serialisable description (weights, start, goal, timing, method, metadata)."""
        return {
            "format": FORMAT, "version": FORMAT_VERSION,
            "n_joints": self._n_joints, "n_basis": self._n_basis,
            "duration": self._duration, "dt": self._dt,
            "start": [float(v) for v in self._start],
            "goal": [float(v) for v in self._goal],
            "weights": [[float(v) for v in row] for row in self._weights],
            "method": self.method,
            "constants": {"alpha_z": ALPHA_Z, "beta_z": BETA_Z, "alpha_x": ALPHA_X,
                          "tau_per_duration": TAU_PER_DURATION, "amplitude_scaling": 1.0},
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> "DMP":
        """Build a DMP from :meth:`to_dict` output; validates keys, shapes and finiteness.

        Raises
        ------
        ValueError
            Missing key, wrong format, shape or constants, non-finite number.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"DMP data must be a mapping, got {type(data).__name__}")
        if data.get("format", FORMAT) != FORMAT:
            raise ValueError(f"format must be {FORMAT!r}, got {data.get('format')!r}")
        if data.get("version", FORMAT_VERSION) != FORMAT_VERSION:
            raise ValueError(f"version must be {FORMAT_VERSION}, got {data.get('version')!r}")
        missing = [k for k in ("n_joints", "n_basis", "duration", "dt", "start", "goal", "weights")
                   if k not in data]
        if missing:
            raise ValueError(f"DMP data lacks {', '.join(missing)}")
        consts = data.get("constants") or {}
        ours = {"alpha_z": ALPHA_Z, "beta_z": BETA_Z, "alpha_x": ALPHA_X,
                "tau_per_duration": TAU_PER_DURATION, "amplitude_scaling": 1.0}
        for name, value in consts.items():
            if name in ours and not math.isclose(float(value), ours[name], rel_tol=1e-12):
                raise ValueError(f"constants.{name} must be {ours[name]!r}, got {value!r}")
        dmp = cls(n_joints=data["n_joints"], n_basis=data["n_basis"], duration=data["duration"],
                  dt=data["dt"])
        dmp.start = data["start"]
        dmp.goal = data["goal"]
        dmp.weights = data["weights"]
        method = data.get("method")
        if method is not None and method not in METHODS:
            raise ValueError(f"method must be one of {METHODS} or null, got {method!r}")
        dmp.method = method
        meta = data.get("metadata") or {}
        if not isinstance(meta, Mapping):
            raise ValueError(f"metadata must be a mapping, got {type(meta).__name__}")
        dmp.metadata = dict(meta)
        return dmp

    def save(self, path: str | Path) -> Path:
        """Write to ``path``: YAML for ``.yaml``/``.yml``, JSON otherwise; returns the path.

        Floats are written with full precision (the round trip is exact).
        """
        path = Path(path)
        data = self.to_dict()
        if path.suffix.lower() in (".yaml", ".yml"):
            text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
        else:
            text = json.dumps(data, indent=1) + "\n"
        path.write_text(text, encoding="utf-8")
        return path

    @classmethod
    def load(cls, path: str | Path) -> "DMP":
        """Read a DMP written by :meth:`save` (YAML or JSON by suffix); validates it.

        Raises
        ------
        ValueError
            The file is not a valid DMP description (message names the problem and the path).
        FileNotFoundError
            No such file.
        """
        path = Path(path)
        text = path.read_text(encoding="utf-8")
        try:
            if path.suffix.lower() in (".yaml", ".yml"):
                data = yaml.safe_load(text)
            else:
                data = json.loads(text)
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
        except Exception as exc:   # yaml.YAMLError and friends
            raise ValueError(f"{path}: not a DMP file ({exc})") from exc


