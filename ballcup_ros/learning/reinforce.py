"""Episodic REINFORCE with the optimal baseline (Williams 1992; Peters & Schaal 2008), no rclpy.

Parameter-space Gaussian exploration as in PoWER: rollout ``k`` of a batch runs
``theta_k = theta + eps_k``, ``eps_k ~ N(0, diag(sigma**2))``. The score of the Gaussian
search distribution is ``psi_k = grad_theta log N(theta_k | theta, sigma^2) = eps_k / sigma**2``.
After ``batch_size`` rollouts the gradient of the expected return is estimated per
parameter with the variance-minimising constant baseline

    b_i = sum_k psi_ki**2 R_k / sum_k psi_ki**2
    g_i = (1/K) sum_k psi_ki (R_k - b_i)

and the mean moves along it, ``theta' = theta + step(s2 * g)`` with ``s2 = mean(sigma**2)``
over the explored parameters (:func:`ballcup_ros.learning.gaussian_batch.step`): ``step="normalized"``
makes a step of ``alpha`` exploration lengths along g; ``"plain"`` is ``alpha * s2 * g``
(for a scalar sigma the same scale as eNAC's natural gradient ``w = sigma**2 grad J``, so
one ``alpha`` means the same for REINFORCE, eNAC and finite differences). See
``docs/baselines.md``.

Example
-------
>>> opt = Reinforce(theta0, rng=np.random.default_rng(0), sigma=5.0)
>>> theta = opt.ask(); opt.tell(theta, episode_return(theta))
"""
from __future__ import annotations

from typing import Any, Dict, Optional

import numpy as np

from ballcup_ros.learning.gaussian_batch import (
    STEP_MODES, GaussianBatchOptimizer, check_choice, check_real, load_vector, mean_variance, step)
from ballcup_ros.learning.policy_search import RngLike, register_optimizer

__all__ = ["Reinforce", "reinforce_gradient"]


def reinforce_gradient(eps, returns, sigma) -> np.ndarray:
    """Episodic REINFORCE gradient estimate with the optimal per-parameter baseline.

    Parameters
    ----------
    eps : array_like, shape (K, n)
        Explorations ``theta_k - theta``.
    returns : array_like, shape (K,)
        Their returns.
    sigma : array_like, shape (n,) or scalar
        Exploration std; parameters with sigma = 0 get a zero gradient.

    Returns
    -------
    ndarray, shape (n,)
        ``g_i = (1/K) sum_k psi_ki (R_k - b_i)``, ``psi = eps / sigma**2``,
        ``b_i = sum_k psi_ki**2 R_k / sum_k psi_ki**2`` (b_i = 0 where every psi_ki = 0).
    """
    eps = np.asarray(eps, dtype=float)
    R = np.asarray(returns, dtype=float)
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), eps.shape[1:])
    var = sig ** 2
    psi = np.divide(eps, var, out=np.zeros_like(eps), where=var > 0)
    psi2 = psi * psi
    den = psi2.sum(axis=0)
    b = np.divide(R @ psi2, den, out=np.zeros_like(den), where=den > 0)
    return np.mean(psi * (R[:, None] - b[None, :]), axis=0)


@register_optimizer("reinforce")
class Reinforce(GaussianBatchOptimizer):
    """Episodic REINFORCE with the optimal baseline, ``batch_size`` rollouts per update.

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial parameters theta_0 (e.g. DMP weights from imitation).
    rng : numpy.random.Generator or int or None
        The only source of randomness (exploration draws).
    sigma : float or array_like, shape (n_params,)
        Exploration standard deviation per parameter, in the parameters' units, >= 0 (fixed).
        Parameters with sigma = 0 are neither explored nor changed; sigma = 0 everywhere
        leaves theta unchanged.
    alpha : float, optional
        Step size, > 0. With ``step="normalized"`` the length of each step in exploration
        units (scale-free); with ``"plain"`` the factor on ``mean(sigma**2) * g`` (units
        1 / return). Default 3.0 (toy-task tuning, ``docs/baselines.md``).
    batch_size : int, optional
        Rollouts per gradient estimate, >= 2. Default 10.
    step : {"normalized", "plain"}, optional
        Default "normalized".

    Notes
    -----
    Accepts any finite return, of any sign (the baseline removes offsets). ``tell``
    accepts parameters it did not ask for; their exploration is taken as ``params - mean``.
    Constant returns over a batch give g = 0 (no step).
    """

    min_batch = 2

    def __init__(self, mean, rng: RngLike = None, *, sigma, alpha: float = 3.0,
                 batch_size: int = 10, step: str = "normalized"):
        super().__init__(mean, rng, sigma=sigma, batch_size=batch_size)
        self._alpha = check_real(alpha, "alpha", "a number > 0", lambda v: v > 0)
        self._step = check_choice(step, "step", STEP_MODES)
        self._last_gradient: Optional[np.ndarray] = None

    @property
    def last_gradient(self) -> Optional[np.ndarray]:
        """The gradient estimate g of the last update (a copy), None before the first."""
        return None if self._last_gradient is None else self._last_gradient.copy()

    def options(self) -> Dict[str, Any]:
        return {"sigma": self._sigma_opt, "alpha": self._alpha, "batch_size": self.batch_size,
                "step": self._step}

    def _update(self, params: np.ndarray, returns: np.ndarray) -> np.ndarray:
        g = reinforce_gradient(params - self._mean, returns, self._sigma)
        self._last_gradient = g
        return self._mean + step(g * mean_variance(self._sigma), self._sigma, self._alpha, self._step)

    def _extra_state(self) -> Dict[str, Any]:
        g = self._last_gradient
        return {"last_gradient": None if g is None else g.tolist()}

    def _load_extra_state(self, state: Dict[str, Any]) -> None:
        self._last_gradient = load_vector(state, "last_gradient", self.n_params)
