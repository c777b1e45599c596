"""Episodic natural actor-critic, eNAC (Peters & Schaal 2008), no rclpy.

Parameter-space Gaussian exploration as in PoWER: rollout ``k`` of a batch runs
``theta_k = theta + eps_k``, ``eps_k ~ N(0, diag(sigma**2))``; its score is
``psi_k = eps_k / sigma**2``. After ``batch_size`` rollouts the returns are regressed on
``[psi_k, 1]`` (the episodic compatible function approximation plus a constant critic):

    [w; J] = argmin sum_k (R_k - psi_k . w - J)**2 + lam ||w||**2,
    lam = ridge * mean_i sum_k psi_ki**2        (relative ridge, unit-free; J not penalised)

``w`` is the natural gradient (for this Gaussian the Fisher matrix is diag(1/sigma**2), so
``w = sigma**2 * grad J`` in expectation) and ``theta' = theta + step(w)``
(:func:`ballcup_ros.learning.gaussian_batch.step`). With fewer rollouts than ``n_params + 1`` the
regression is under-determined and the ridge (or, with ``ridge=0``, the minimum-norm
solution) picks the solution. See ``docs/baselines.md``.
"""
from __future__ import annotations

from typing import Any, Dict, Optional

import numpy as np

from ballcup_ros.learning.gaussian_batch import (
    STEP_MODES, GaussianBatchOptimizer, check_choice, check_real, load_vector, relative_ridge_solve, step)
from ballcup_ros.learning.policy_search import RngLike, register_optimizer

__all__ = ["ENAC", "enac_gradient"]


def enac_gradient(eps, returns, sigma, ridge: float = 0.0):
    """eNAC's natural gradient and value estimate from one batch.

    Parameters
    ----------
    eps : array_like, shape (K, n)
        Explorations ``theta_k - theta``.
    returns : array_like, shape (K,)
    sigma : array_like, shape (n,) or scalar
        Exploration std; parameters with sigma = 0 are left out (w_i = 0).
    ridge : float
        Relative ridge on the w block (see the module docstring); 0 = minimum-norm least
        squares.

    Returns
    -------
    w : ndarray, shape (n,)
        Natural gradient estimate.
    J : float
        The regression's constant (the estimated return of the mean).
    """
    eps = np.asarray(eps, dtype=float)
    R = np.asarray(returns, dtype=float)
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), eps.shape[1:])
    active = sig > 0
    psi = eps[:, active] / sig[active] ** 2
    X = np.hstack([psi, np.ones((eps.shape[0], 1))])
    sol = relative_ridge_solve(X, R, float(ridge), psi.shape[1])
    w = np.zeros(eps.shape[1])
    w[active] = sol[:-1]
    return w, float(sol[-1])


@register_optimizer("enac")
class ENAC(GaussianBatchOptimizer):
    """Episodic natural actor-critic, ``batch_size`` rollouts per update.

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial parameters theta_0.
    rng : numpy.random.Generator or int or None
        The only source of randomness (exploration draws).
    sigma : float or array_like, shape (n_params,)
        Exploration standard deviation per parameter, >= 0 (fixed). sigma = 0 everywhere
        leaves theta unchanged.
    alpha : float, optional
        Step size, > 0: with ``step="normalized"`` the step length in exploration units;
        with ``"plain"`` the factor on w (w already has the units of theta times return).
        Default 1.0 (toy-task tuning, ``docs/baselines.md``).
    batch_size : int, optional
        Rollouts per regression, >= 2. Default 10.
    ridge : float, optional
        Relative ridge, >= 0. Default 1e-6 (numerical safety; not tuned).
    step : {"normalized", "plain"}, optional
        Default "normalized".

    Notes
    -----
    Accepts any finite return (the constant J absorbs offsets) and any told parameters
    (exploration taken as ``params - mean``).
    """

    min_batch = 2

    def __init__(self, mean, rng: RngLike = None, *, sigma, alpha: float = 1.0,
                 batch_size: int = 10, ridge: float = 1e-6, step: str = "normalized"):
        super().__init__(mean, rng, sigma=sigma, batch_size=batch_size)
        self._alpha = check_real(alpha, "alpha", "a number > 0", lambda v: v > 0)
        self._ridge = check_real(ridge, "ridge", "a number >= 0", lambda v: v >= 0)
        self._step = check_choice(step, "step", STEP_MODES)
        self._last_gradient: Optional[np.ndarray] = None
        self._last_value: Optional[float] = None

    @property
    def last_gradient(self) -> Optional[np.ndarray]:
        """The natural gradient w of the last update (a copy), None before the first."""
        return None if self._last_gradient is None else self._last_gradient.copy()

    @property
    def last_value(self) -> Optional[float]:
        """The constant J of the last regression (estimated return of the old mean)."""
        return self._last_value

    def options(self) -> Dict[str, Any]:
        return {"sigma": self._sigma_opt, "alpha": self._alpha, "batch_size": self.batch_size,
                "ridge": self._ridge, "step": self._step}

    def _update(self, params: np.ndarray, returns: np.ndarray) -> np.ndarray:
        w, J = enac_gradient(params - self._mean, returns, self._sigma, self._ridge)
        self._last_gradient, self._last_value = w, J
        return self._mean + step(w, self._sigma, self._alpha, self._step)

    def _extra_state(self) -> Dict[str, Any]:
        g = self._last_gradient
        return {"last_gradient": None if g is None else g.tolist(), "last_value": self._last_value}

    def _load_extra_state(self, state: Dict[str, Any]) -> None:
        g = load_vector(state, "last_gradient", self.n_params)
        v = state.get("last_value")
        self._last_gradient = g
        self._last_value = None if v is None else float(v)
