"""Shared machinery of the batch baselines (REINFORCE, eNAC, eRWR, finite differences; no rclpy).

Every baseline explores in parameter space like PoWER: a rollout runs ``theta + eps`` with
``eps ~ N(0, diag(sigma**2))`` drawn once per episode (finite differences also run the
unperturbed ``theta`` once per batch). The shared interface is one rollout per ``ask`` /
``tell`` pair; a :class:`GaussianBatchOptimizer` collects ``batch_size`` told rollouts with
the mean held fixed, then makes one update and empties the batch. The rollouts of the
unfinished batch are part of the state, so a run saved mid-batch resumes bit for bit.

The option checks (:func:`check_sigma` and friends) raise ``ValueError`` naming the option,
the value and what is allowed, in the same words as :mod:`ballcup_ros.learning.power`.

Also here: the normalised step used by the gradient methods (:func:`step`), whose length is
measured in units of the exploration, so that one step-size setting transfers between tasks
of different parameter scales.
"""
from __future__ import annotations

import abc
import numbers
from typing import Any, Dict, List, Sequence

import numpy as np

from ballcup_ros.learning.policy_search import EpisodicOptimizer, RngLike

__all__ = ["GaussianBatchOptimizer", "STEP_MODES", "check_sigma", "check_real", "check_int",
           "check_choice", "step", "relative_ridge_solve", "load_vector", "mean_variance"]

STEP_MODES = ("normalized", "plain")


# -- option checks --------------------------------------------------------------------------------

def check_real(value, name: str, allowed: str, ok=lambda v: True) -> float:
    """A finite real number (not a bool) for which ``ok(v)`` holds, else ValueError."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
    v = float(value)
    if not (np.isfinite(v) and ok(v)):
        raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
    return v


def check_int(value, name: str, low: int) -> int:
    """An integer (not a bool) >= ``low``, else ValueError."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{name}: got {value!r}; allowed: an integer >= {low}")
    return int(value)


def check_choice(value, name: str, choices: Sequence[str]) -> str:
    """One of ``choices``, else ValueError."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}: got {value!r}; allowed: {list(choices)}")
    return value


def check_sigma(value, name: str, n: int, positive: bool = False):
    """A number >= 0 (> 0 with ``positive``) or an (n,) array of such numbers.

    Returns the option as plain data: a float, or a list of n floats.
    """
    rel = "> 0" if positive else ">= 0"
    allowed = f"a number {rel} or an array of shape ({n},) of numbers {rel}"
    arr = np.asarray(value)
    if arr.dtype == bool or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
    arr = arr.astype(float)
    good = np.isfinite(arr) & ((arr > 0) if positive else (arr >= 0))
    if arr.ndim == 0:
        if not good:
            raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
        return float(arr)
    if arr.shape != (n,):
        raise ValueError(f"{name}: got shape {arr.shape}; allowed: {allowed}")
    if not np.all(good):
        bad = int(np.argmax(~good))
        raise ValueError(f"{name}: element {bad} is {float(arr[bad])!r}; allowed: {allowed}")
    return arr.tolist()


# -- numerical helpers ----------------------------------------------------------------------------

def mean_variance(sigma: np.ndarray) -> float:
    """Mean of sigma**2 over the explored parameters (0 when none is explored)."""
    active = sigma > 0
    return float(np.mean(sigma[active] ** 2)) if np.any(active) else 0.0


def step(direction: np.ndarray, sigma: np.ndarray, alpha: float, mode: str) -> np.ndarray:
    """The change of the mean for an ascent ``direction``.

    ``"plain"``: ``alpha * direction``. ``"normalized"``: a step of fixed length in the
    exploration metric, ``alpha * sqrt(m) * d / ||d / sigma||`` with ``m`` the number of
    explored parameters (sigma > 0) and the norm over them; for a scalar sigma this is
    ``alpha * ||sigma|| * d / ||d||``, i.e. ``alpha`` times the typical length of an
    exploration ``||eps|| ~ sigma sqrt(n)``. Components with sigma = 0 never move; a zero
    direction gives a zero step.
    """
    d = np.where(sigma > 0, direction, 0.0)
    if mode == "plain":
        return alpha * d
    active = sigma > 0
    m = int(np.count_nonzero(active))
    if m == 0:
        return np.zeros_like(d)
    norm = float(np.sqrt(np.sum((d[active] / sigma[active]) ** 2)))
    if not norm > 0.0:
        return np.zeros_like(d)
    return alpha * np.sqrt(m) * d / norm


def relative_ridge_solve(X: np.ndarray, y: np.ndarray, ridge: float, n_penalised: int) -> np.ndarray:
    """Least squares ``min ||X b - y||^2 + lam ||b[:n_penalised]||^2``.

    ``lam = ridge * mean(diag(X^T X)[:n_penalised])`` (a ridge relative to the regressors'
    scale, so it is unit-free). With ``ridge = 0`` the minimum-norm least-squares solution
    (``numpy.linalg.lstsq``), which is also what a vanishing ridge tends to when there are
    fewer rollouts than unknowns.
    """
    if ridge == 0.0:
        return np.linalg.lstsq(X, y, rcond=None)[0]
    G = X.T @ X
    diag = np.diag(G)[:n_penalised]
    scale = float(np.mean(diag)) if diag.size else 0.0
    if not scale > 0.0:
        return np.linalg.lstsq(X, y, rcond=None)[0]
    reg = np.zeros(X.shape[1])
    reg[:n_penalised] = ridge * scale
    try:
        return np.linalg.solve(G + np.diag(reg), X.T @ y)
    except np.linalg.LinAlgError:          # singular unpenalised block (e.g. intercept of 0 rows)
        return np.linalg.lstsq(G + np.diag(reg), X.T @ y, rcond=None)[0]


# -- the base class -------------------------------------------------------------------------------

class GaussianBatchOptimizer(EpisodicOptimizer):
    """Gaussian parameter-space exploration, ``batch_size`` rollouts per update.

    Subclasses implement :meth:`_update` (given the batch's parameters and returns, with the
    mean still the one they were drawn around) and ``options`` / ``_extra_state`` /
    ``_load_extra_state``.

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial parameters.
    rng : numpy.random.Generator or int or None
        The only source of randomness.
    sigma : float or array_like, shape (n_params,)
        Exploration standard deviation per parameter (>= 0), fixed.
    batch_size : int
        Rollouts per update (>= ``min_batch``).
    min_batch : int
        Smallest allowed ``batch_size`` (class-specific, checked here).
    """

    min_batch: int = 1

    def __init__(self, mean, rng: RngLike = None, *, sigma, batch_size: int):
        super().__init__(mean, rng)
        n = self.n_params
        self._sigma_opt = check_sigma(sigma, "sigma", n)
        self._sigma = np.broadcast_to(np.asarray(self._sigma_opt, dtype=float), (n,)).copy()
        self.batch_size = check_int(batch_size, "batch_size", self.min_batch)   # instance attr
        self._batch_params: List[np.ndarray] = []
        self._batch_returns: List[float] = []
        self._n_updates = 0

    # -- public extras -----------------------------------------------------------------------

    @property
    def sigma(self) -> np.ndarray:
        """Exploration standard deviation per parameter, shape (n_params,) (a copy)."""
        return self._sigma.copy()

    @property
    def n_updates(self) -> int:
        """Number of completed batches (updates of the mean)."""
        return self._n_updates

    @property
    def batch_position(self) -> int:
        """Rollouts told in the current, unfinished batch (0 .. batch_size - 1)."""
        return len(self._batch_returns)

    # -- EpisodicOptimizer -------------------------------------------------------------------

    def _ask(self) -> np.ndarray:
        z = self._rng.standard_normal(self.n_params)
        return self._mean + self._sigma * z

    def _check_told(self, params: np.ndarray, ret: float) -> None:
        """Hook: validate a rollout before it enters the batch (raise ValueError)."""

    def _tell(self, params: np.ndarray, ret: float) -> None:
        self._check_told(params, ret)
        self._batch_params.append(params.copy())
        self._batch_returns.append(float(ret))
        if len(self._batch_returns) == self.batch_size:
            P = np.stack(self._batch_params)
            R = np.array(self._batch_returns, dtype=float)
            new_mean = np.array(self._update(P, R), dtype=float)
            assert new_mean.shape == self._mean.shape
            self._mean = new_mean
            self._batch_params, self._batch_returns = [], []
            self._n_updates += 1

    @abc.abstractmethod
    def _update(self, params: np.ndarray, returns: np.ndarray) -> np.ndarray:
        """The new mean from a full batch: ``params`` (K, n), ``returns`` (K,)."""

    def _extra_state(self) -> Dict[str, Any]:
        return {}

    def _load_extra_state(self, state: Dict[str, Any]) -> None:
        pass

    def _algorithm_state(self) -> Dict[str, Any]:
        return {
            "batch": [{"params": p.tolist(), "return": r}
                      for p, r in zip(self._batch_params, self._batch_returns)],
            "n_updates": self._n_updates,
            **self._extra_state(),
        }

    def _load_algorithm_state(self, state: Dict[str, Any]) -> None:
        n = self.n_params
        batch = state["batch"]
        if len(batch) >= self.batch_size:
            raise ValueError(f"state['algorithm_state']['batch']: {len(batch)} rollouts, "
                             f"expected fewer than batch_size = {self.batch_size}")
        params = [np.array(b["params"], dtype=float) for b in batch]
        for i, p in enumerate(params):
            if p.shape != (n,):
                raise ValueError(f"state['algorithm_state']['batch'][{i}]['params']: "
                                 f"expected shape ({n},), got {p.shape}")
        self._load_extra_state(state)
        self._batch_params = params
        self._batch_returns = [float(b["return"]) for b in batch]
        self._n_updates = int(state["n_updates"])


def load_vector(state: Dict[str, Any], key: str, n: int):
    """``state[key]`` as an (n,) array, or None when it is None (ValueError on a bad shape)."""
    v = state.get(key)
    if v is None:
        return None
    a = np.array(v, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"state['algorithm_state']['{key}']: expected shape ({n},), got {a.shape}")
    return a
