"""Finite-difference policy gradient (regression form; Peters & Schaal 2008), no rclpy.

Each batch of ``batch_size`` rollouts consists of one **reference** rollout of the
unperturbed mean ``theta`` (always the first of the batch: ``ask`` returns ``theta`` itself)
followed by ``batch_size - 1`` perturbed rollouts ``theta + delta_k``:

    perturbation="gaussian" (default): delta_k ~ N(0, diag(sigma**2))
    perturbation="sign":               delta_ki = +-sigma_i, signs independent and equiprobable

The gradient is the least-squares fit of the return differences on the perturbations,

    g = argmin sum_k (R_k - R_ref - delta_k . g)**2 + lam ||g||**2,
    lam = ridge * mean_i sum_k delta_ki**2     (relative ridge; 0 = minimum-norm lstsq)

and ``theta' = theta + step(s2 * g)``, ``s2 = mean(sigma**2)`` over the perturbed parameters
(:func:`ballcup_ros.learning.gaussian_batch.step`; "normalized": ``alpha`` exploration lengths along g,
"plain": ``alpha * s2 * g``, as for REINFORCE). A full-rank
estimate needs ``batch_size - 1 >= n_params``; with fewer the ridge / minimum-norm solution
is the gradient's projection onto the span of the perturbations. See ``docs/baselines.md``.
"""
from __future__ import annotations

from typing import Any, Dict, Optional

import numpy as np

from ballcup_ros.learning.gaussian_batch import (
    STEP_MODES, GaussianBatchOptimizer, check_choice, check_real, load_vector, mean_variance,
    relative_ridge_solve, step)
from ballcup_ros.learning.policy_search import RngLike, register_optimizer

__all__ = ["FiniteDifferences", "fd_gradient", "PERTURBATIONS"]

PERTURBATIONS = ("gaussian", "sign")


def fd_gradient(deltas, dreturns, ridge: float = 0.0) -> np.ndarray:
    """Regression finite-difference gradient: ``g`` fitting ``dR_k ~ delta_k . g``.

    Parameters
    ----------
    deltas : array_like, shape (K, n)
        Perturbations relative to the reference parameters.
    dreturns : array_like, shape (K,)
        ``R_k - R_ref``.
    ridge : float
        Relative ridge (module docstring); 0 = minimum-norm least squares.
    """
    D = np.asarray(deltas, dtype=float)
    y = np.asarray(dreturns, dtype=float)
    return relative_ridge_solve(D, y, float(ridge), D.shape[1])


@register_optimizer("fd")
class FiniteDifferences(GaussianBatchOptimizer):
    """Finite-difference gradient ascent, one reference + ``batch_size - 1`` perturbations per update.

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial parameters theta_0.
    rng : numpy.random.Generator or int or None
        The only source of randomness (perturbation draws).
    sigma : float or array_like, shape (n_params,)
        Perturbation scale per parameter, >= 0 (fixed). Parameters with sigma = 0 are not
        perturbed and do not move; sigma = 0 everywhere leaves theta unchanged.
    alpha : float, optional
        Step size, > 0: with ``step="normalized"`` the step length in exploration units;
        with ``"plain"`` the factor on ``mean(sigma**2) * g`` (units 1 / return).
        Default 3.0 (toy-task tuning, ``docs/baselines.md``).
    batch_size : int, optional
        Rollouts per update including the reference, >= 2. Default 10.
    ridge : float, optional
        Relative ridge, >= 0. Default 1e-6 (numerical safety; not tuned).
    perturbation : {"gaussian", "sign"}, optional
        Default "gaussian".
    step : {"normalized", "plain"}, optional
        Default "normalized".

    Notes
    -----
    Accepts any finite return. The first ``tell`` of every batch is the reference and its
    parameters must equal the current mean (what ``ask`` returned), otherwise ValueError;
    the later ones may be any parameters (perturbation taken as ``params - mean``).
    """

    min_batch = 2

    def __init__(self, mean, rng: RngLike = None, *, sigma, alpha: float = 3.0,
                 batch_size: int = 10, ridge: float = 1e-6, perturbation: str = "gaussian",
                 step: str = "normalized"):
        super().__init__(mean, rng, sigma=sigma, batch_size=batch_size)
        self._alpha = check_real(alpha, "alpha", "a number > 0", lambda v: v > 0)
        self._ridge = check_real(ridge, "ridge", "a number >= 0", lambda v: v >= 0)
        self._perturbation = check_choice(perturbation, "perturbation", PERTURBATIONS)
        self._step = check_choice(step, "step", STEP_MODES)
        self._last_gradient: Optional[np.ndarray] = None

    @property
    def last_gradient(self) -> Optional[np.ndarray]:
        """The gradient estimate g of the last update (a copy), None before the first."""
        return None if self._last_gradient is None else self._last_gradient.copy()

    def options(self) -> Dict[str, Any]:
        return {"sigma": self._sigma_opt, "alpha": self._alpha, "batch_size": self.batch_size,
                "ridge": self._ridge, "perturbation": self._perturbation, "step": self._step}

    def _ask(self) -> np.ndarray:
        if self.batch_position == 0:
            return self._mean.copy()                    # the reference rollout: no draw
        if self._perturbation == "gaussian":
            z = self._rng.standard_normal(self.n_params)
        else:
            z = np.where(self._rng.random(self.n_params) < 0.5, -1.0, 1.0)
        return self._mean + self._sigma * z

    def _check_told(self, params: np.ndarray, ret: float) -> None:
        if self.batch_position == 0 and not np.array_equal(params, self._mean):
            raise ValueError("params: the first rollout of each finite-difference batch is the "
                             "reference and must be the current mean (what ask() returned)")

    def _update(self, params: np.ndarray, returns: np.ndarray) -> np.ndarray:
        deltas = params[1:] - self._mean
        g = fd_gradient(deltas, returns[1:] - returns[0], self._ridge)
        g = np.where(self._sigma > 0, g, 0.0)
        self._last_gradient = g
        return self._mean + step(g * mean_variance(self._sigma), self._sigma, self._alpha, self._step)

    def _extra_state(self) -> Dict[str, Any]:
        g = self._last_gradient
        return {"last_gradient": None if g is None else g.tolist()}

    def _load_extra_state(self, state: Dict[str, Any]) -> None:
        self._last_gradient = load_vector(state, "last_gradient", self.n_params)
