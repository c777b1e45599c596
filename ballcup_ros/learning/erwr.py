"""Episodic reward-weighted regression, eRWR (Peters & Schaal 2007; Kober & Peters 2011), no rclpy.

Parameter-space Gaussian exploration as in PoWER: rollout ``k`` of a batch runs
``theta_k = theta + eps_k``, ``eps_k ~ N(0, diag(sigma**2))``. After ``batch_size``
rollouts the new mean is the weighted regression of the batch onto its transformed returns
(for a constant feature, a weighted mean):

    theta' = sum_k u_k theta_k / sum_k u_k,     k over **this batch only**

    transform="exp"    (default): u_k = exp(beta * (R_k - max_j R_j))   (any real returns)
    transform="linear":           u_k = R_k                              (returns >= 0)

Distinct from PoWER (:mod:`ballcup_ros.learning.power`): no memory of the best rollouts of earlier
batches, every sample of the batch is weighted, the mean changes only once per batch, and by
default the returns are exponentiated. With ``transform="linear"`` and all returns of a
batch 0 the mean stays; with ``"exp"`` equal returns give equal weights (the mean moves to
the batch average). See ``docs/baselines.md``.
"""
from __future__ import annotations

from typing import Any, Dict, Optional

import numpy as np

from ballcup_ros.learning.gaussian_batch import GaussianBatchOptimizer, check_choice, check_real, load_vector
from ballcup_ros.learning.policy_search import RngLike, register_optimizer

__all__ = ["ERWR", "erwr_weights", "TRANSFORMS"]

TRANSFORMS = ("exp", "linear")


def erwr_weights(returns, transform: str = "exp", beta: float = 1.0) -> np.ndarray:
    """Normalised eRWR weights of one batch, shape (K,); all 0 when ``linear`` returns sum to 0.

    ``"exp"``: ``u_k = exp(beta (R_k - max R))`` (shifted by the max so it never overflows;
    the shift cancels in the normalisation). ``"linear"``: ``u_k = R_k`` (must be >= 0).
    """
    R = np.asarray(returns, dtype=float)
    if transform == "exp":
        u = np.exp(beta * (R - R.max()))
    elif transform == "linear":
        if np.any(R < 0):
            raise ValueError("returns: transform='linear' needs returns >= 0")
        u = R.copy()
    else:
        raise ValueError(f"transform: got {transform!r}; allowed: {list(TRANSFORMS)}")
    total = u.sum()
    return u / total if total > 0 else np.zeros_like(u)


@register_optimizer("erwr")
class ERWR(GaussianBatchOptimizer):
    """Episodic reward-weighted regression, ``batch_size`` rollouts per update.

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial parameters theta_0.
    rng : numpy.random.Generator or int or None
        The only source of randomness (exploration draws).
    sigma : float or array_like, shape (n_params,)
        Exploration standard deviation per parameter, >= 0 (fixed). sigma = 0 everywhere
        leaves theta unchanged (every sample is theta).
    beta : float, optional
        Inverse temperature of ``transform="exp"``, > 0, in 1/return units (the rim reward
        and the toy return are in [0, 1]). Default 900.0 (toy-task tuning,
        ``docs/baselines.md``; this large a value makes the update close to "move to the
        best rollout of the batch").
    batch_size : int, optional
        Rollouts per update, >= 1. Default 10.
    transform : {"exp", "linear"}, optional
        Return transformation (module docstring). Default "exp".

    Notes
    -----
    ``"exp"`` accepts any finite return; ``"linear"`` raises ValueError on a negative one
    (before it enters the batch). ``tell`` accepts parameters it did not ask for.
    """

    min_batch = 1

    def __init__(self, mean, rng: RngLike = None, *, sigma, beta: float = 900.0,
                 batch_size: int = 10, transform: str = "exp"):
        super().__init__(mean, rng, sigma=sigma, batch_size=batch_size)
        self._beta = check_real(beta, "beta", "a number > 0", lambda v: v > 0)
        self._transform = check_choice(transform, "transform", TRANSFORMS)
        self._last_weights: Optional[np.ndarray] = None

    @property
    def last_weights(self) -> Optional[np.ndarray]:
        """Normalised weights of the last update's batch, shape (batch_size,), or None."""
        return None if self._last_weights is None else self._last_weights.copy()

    def options(self) -> Dict[str, Any]:
        return {"sigma": self._sigma_opt, "beta": self._beta, "batch_size": self.batch_size,
                "transform": self._transform}

    def _check_told(self, params: np.ndarray, ret: float) -> None:
        if self._transform == "linear" and ret < 0:
            raise ValueError(f"ret: got {ret!r}; eRWR with transform='linear' needs returns >= 0 "
                             f"(use transform='exp' for returns of any sign)")

    def _update(self, params: np.ndarray, returns: np.ndarray) -> np.ndarray:
        u = erwr_weights(returns, self._transform, self._beta)
        self._last_weights = u
        if not u.sum() > 0:
            return self._mean.copy()
        # theta + sum u (theta_k - theta): exactly theta where every sample equals theta
        return self._mean + u @ (params - self._mean)

    def _extra_state(self) -> Dict[str, Any]:
        u = self._last_weights
        return {"last_weights": None if u is None else u.tolist()}

    def _load_extra_state(self, state: Dict[str, Any]) -> None:
        self._last_weights = load_vector(state, "last_weights", self.batch_size)
