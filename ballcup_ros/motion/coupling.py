"""Perceptual coupling of a DMP (Kober, Mohler & Peters 2008): a term in each joint's
transformation system driven by how far a perceived variable is from the value expected at
that phase,

    dz/dt = tau * (alpha_z * (beta_z * (g - y) - z) + f(x) + c(x, e)),
    c_j(x, e) = sum_i phi_i(x) sum_m K[j, m, i] e_m,        e = s - s_expected(t),

with ``phi_i`` the normalised Gaussian phase basis of the forcing term (``n_basis`` of them,
spread over the movement) and the gains ``K`` (n_joints, n_features, n_basis) policy
parameters. The transformation system is linear, so the coupled movement is the open-loop
rollout plus the response of the same system to ``c`` alone: :class:`CouplingFilter` integrates
that response tick by tick (exact discretisation, ``c`` held over each tick: a perception at
tick k moves the reference from tick k+1 on). With gains 0 the response is exactly 0 and the
coupled reference is the open-loop one, bit for bit.
"""
from __future__ import annotations

import numpy as np

from ballcup_ros.motion.basis import _centres_widths, _features
from ballcup_ros.motion.canonical import ALPHA_Z, BETA_Z, TAU_PER_DURATION, phase
from ballcup_ros.motion.responses import _expm

__all__ = ["CouplingGains", "CouplingFilter"]


class CouplingGains:
    """The coupling's parameters: gains ``K`` (n_joints, n_features, n_basis) over a phase basis.

    Parameters
    ----------
    n_joints : int
    n_features : int
        Size of the perceived error ``e`` (e.g. 6: the ball's position and velocity relative to
        the cup's rim centre, m and m/s, minus their expected values).
    n_basis : int
        Phase basis functions of the gains (>= 1).
    gains : array_like, (n_joints, n_features, n_basis), optional
        rad/s^2 of scaled acceleration per unit of error; default zeros (no coupling).
    """

    def __init__(self, n_joints: int, n_features: int, n_basis: int, gains=None):
        for name, v in (("n_joints", n_joints), ("n_features", n_features), ("n_basis", n_basis)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        self.shape = (int(n_joints), int(n_features), int(n_basis))
        self.centres, self.widths = _centres_widths(int(n_basis)) if n_basis > 1 else (
            np.array([1.0]), np.array([1.0]))
        self.gains = np.zeros(self.shape) if gains is None else gains

    @property
    def gains(self) -> np.ndarray:
        return self._gains

    @gains.setter
    def gains(self, value) -> None:
        k = np.array(value, dtype=float)
        if k.shape != self.shape:
            raise ValueError(f"gains: expected shape {self.shape} (n_joints, n_features, n_basis), got {k.shape}")
        if not np.all(np.isfinite(k)):
            raise ValueError("gains: expected finite numbers")
        self._gains = k

    @property
    def flat(self) -> np.ndarray:
        """The gains as one vector (joint, then feature, then basis function), for learners."""
        return self._gains.ravel().copy()

    @flat.setter
    def flat(self, value) -> None:
        v = np.asarray(value, dtype=float)
        if v.shape != (int(np.prod(self.shape)),):
            raise ValueError(f"flat gains: expected {int(np.prod(self.shape))} numbers, got shape {v.shape}")
        self.gains = v.reshape(self.shape)

    @property
    def active(self) -> bool:
        """Any gain is not 0."""
        return bool(np.any(self._gains))

    def basis(self, x: np.ndarray) -> np.ndarray:
        """Normalised phase basis ``phi`` (n, n_basis) at phases ``x`` (n,) (the forcing term's
        regressors over ``n_basis`` centres; one basis function: the phase itself)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if self.shape[2] == 1:
            return x[:, None].copy()
        return _features(x, self.centres, self.widths)

    def term(self, phi: np.ndarray, error: np.ndarray) -> np.ndarray:
        """Coupling input ``c`` (n_joints,) for the basis values ``phi`` (n_basis,) and the
        error ``e`` (n_features,)."""
        return np.einsum("jmi,i,m->j", self._gains, phi, error)


class CouplingFilter:
    """The transformation system's response to the coupling input alone, tick by tick.

    Parameters
    ----------
    n_joints : int
    duration : float
        s, the DMP's duration (sets ``tau``).
    dt : float
        s, the control period.

    Attributes
    ----------
    y, z : ndarray, (n_joints,)
        The response's position (rad) and scaled velocity; ``qd = tau z``.
    """

    def __init__(self, n_joints: int, duration: float, dt: float):
        self.tau = TAU_PER_DURATION / float(duration)
        self.dt, self.n = float(dt), int(n_joints)
        tau = self.tau
        # d/dt [y, z] = A [y, z] + B c, c held over the tick: exact with the augmented exponential
        a = np.array([[0.0, tau, 0.0], [-tau * ALPHA_Z * BETA_Z, -tau * ALPHA_Z, tau], [0.0, 0.0, 0.0]])
        m = _expm(a * self.dt)
        self._phi, self._gamma = m[:2, :2].copy(), m[:2, 2].copy()
        self.reset()

    def reset(self) -> None:
        """Back to rest (no response)."""
        self.y = np.zeros(self.n)
        self.z = np.zeros(self.n)

    def phase(self, t) -> np.ndarray:
        """The DMP's phase at ``t`` (s)."""
        return phase(t, self.tau)

    def step(self, c: np.ndarray) -> None:
        """Advance one tick with the coupling input ``c`` (n_joints,) held over it."""
        p, g = self._phi, self._gamma
        y, z = self.y, self.z
        self.y = p[0, 0] * y + p[0, 1] * z + g[0] * c
        self.z = p[1, 0] * y + p[1, 1] * z + g[1] * c

    def reference(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The response now as an addition to the reference: position (rad), velocity
        (rad/s) and acceleration (rad/s^2) with the input ``c`` (n_joints,)."""
        tau = self.tau
        qdd = tau * tau * (ALPHA_Z * (-BETA_Z * self.y - self.z) + c)
        return self.y, tau * self.z, qdd
