"""The DMP's basis functions over the phase: Gaussian kernels ``psi_i(x) = exp(-0.5 D_i (x -
c_i)^2)`` with centres evenly spaced in time, and the normalised regressors ``psi_i x / sum
psi`` of the forcing term."""
from __future__ import annotations

import numpy as np

from ballcup_ros.motion.canonical import ALPHA_X


def _centres_widths(n_basis: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``c`` (n_basis,) in phase and widths ``D`` (n_basis,) as in the reference code."""
    c = np.exp(-ALPHA_X * np.linspace(0.0, 0.5, n_basis))
    d = 1.0 / (0.55 * np.diff(c)) ** 2
    return c, np.append(d, d[-1])


def _log_psi(x: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    return -0.5 * d * (x[:, None] - c) ** 2


def _features(x: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Normalised basis times phase, ``psi_i x / sum psi`` (n, n_basis); stable for any x."""
    lp = _log_psi(x, c, d)
    lp -= lp.max(axis=1, keepdims=True)
    np.maximum(lp, -600.0, out=lp)          # exp(-600) ~ 1e-261: no denormals (slow), no effect
    e = np.exp(lp, out=lp)
    e *= (x / e.sum(axis=1))[:, None]
    return e
