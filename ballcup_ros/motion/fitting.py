"""Imitation helpers of the DMP: the methods and their defaults, derivatives of a demonstration,
the ridge-regularised least squares, and sampling grid signals at demonstration times."""
from __future__ import annotations

import numpy as np

METHODS = ("position", "lstsq", "lwr")   #: imitation methods (see DMP.fit)
DEFAULT_METHOD = "position"              #: the most accurate one, measured in docs/dmp.md
DEFAULT_REGULARIZATION = 1e-9     #: ridge of "position"/"lstsq", relative to the mean diagonal


def _check_method(method: str | None) -> str:
    method = DEFAULT_METHOD if method is None else method
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return method


def _derivatives(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """d q / d t by second-order finite differences (also at the ends, and for uneven t)."""
    return np.gradient(q, t, axis=0, edge_order=2)


def _ridge(a: np.ndarray, b: np.ndarray, reg: float) -> np.ndarray:
    """Solve ``min |a w - b|^2 + lam |w|^2`` for every column of b; returns w.T (n_cols, n_feat).

    ``lam = reg * trace(a^T a) / n_feat`` (scale-free ridge).
    """
    gram = a.T @ a
    lam = reg * float(np.trace(gram)) / a.shape[1]
    gram[np.diag_indices_from(gram)] += lam
    rhs = a.T @ b
    try:
        return np.linalg.solve(gram, rhs).T
    except np.linalg.LinAlgError:                                   # singular without ridge
        return np.linalg.lstsq(a, b, rcond=None)[0].T


def _sample_grid(t: np.ndarray, dt: float, *pairs: tuple[np.ndarray, np.ndarray]) -> list[np.ndarray]:
    """Values at times t (s) of signals sampled every dt, given as (value, derivative) pairs.

    Times on the grid (to 1e-9 dt) are indexed exactly; others use cubic Hermite
    interpolation with the derivative. Every array must cover ``t.max() + dt``.
    """
    pos = t / dt
    k = np.rint(pos).astype(int)
    if np.all(np.abs(pos - k) < 1e-9):
        return [v[k] for v, _ in pairs]
    n = pairs[0][0].shape[0]
    k = np.minimum(np.floor(pos).astype(int), n - 2)
    s = (pos - k)[:, None]
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    return [h00 * v[k] + h10 * dt * d[k] + h01 * v[k + 1] + h11 * dt * d[k + 1] for v, d in pairs]
