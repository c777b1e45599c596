"""PoWER: Policy learning by Weighting Exploration with the Returns (Kober & Peters), no rclpy.

One new rollout per update, as in the authors' sample code. Every rollout ``k`` is stored as
the parameters that were actually run, ``theta_k = theta_old + eps_k``, with its return
``R_k``; the memory keeps the ``n_best`` highest returns seen so far (default 10). After each
``tell`` the mean becomes

    theta' = theta + sum_k R_k (theta_k - theta) / sum_k R_k        (k over the kept memory)
           = sum_k R_k theta_k / sum_k R_k,

i.e. the episodic PoWER update ``theta + E[eps R] / E[R]`` with the exploration ``eps_k``
taken relative to the *current* mean (the authors' importance-sampling heuristic: reuse the
best rollouts so far). Entries whose normalised weight ``R_k / sum R`` is below
``min_weight`` are discarded from the update (they stay in the memory). See
``docs/power.md`` for the derivation, the treatment of zero and negative returns and the
exploration options.

Example
-------
>>> from ballcup_ros.learning.power import PoWER
>>> opt = PoWER(theta0, rng=np.random.default_rng(0), sigma=5.0)
>>> theta = opt.ask(); opt.tell(theta, episode_return(theta))
"""
from __future__ import annotations

import numbers
from typing import Any, Dict, List, Tuple

import numpy as np

from ballcup_ros.learning.policy_search import EpisodicOptimizer, RngLike, register_optimizer

__all__ = ["PoWER", "EXPLORATION_MODES", "NEGATIVE_RETURN_MODES", "CREDIT_MODES"]

EXPLORATION_MODES = ("fixed", "adaptive", "decay")
CREDIT_MODES = ("episode", "time")
NEGATIVE_RETURN_MODES = ("raise", "clip")


def _real(value, name: str, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
    return v


@register_optimizer("power")
class PoWER(EpisodicOptimizer):
    """PoWER with reuse of the best rollouts ("importance sampling"), one rollout per update.

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial parameters theta_0 (e.g. DMP weights from imitation), any length.
    rng : numpy.random.Generator or int or None
        The only source of randomness (exploration draws).
    sigma : float or array_like, shape (n_params,)
        Initial exploration standard deviation per parameter, in the parameters' units
        (variance sigma**2); ``eps ~ N(0, diag(sigma**2))``. Must be >= 0 (0 switches
        exploration off for that parameter).
    n_best : int, optional
        Size of the memory of best rollouts reused in every update, >= 1. Default 10.
    min_weight : float, optional
        Memory entries with normalised weight ``R_k / sum R`` below this are left out of
        the update. In ``[0, 1 / n_best)`` (so the best entry is always used). Default 1e-6.
    exploration : {"fixed", "adaptive", "decay"}, optional
        "fixed" (default): sigma stays sigma_0. "adaptive": after each update
        ``sigma^2 = sum_k R_k (theta_k - theta)^2 / sum_k R_k`` (per parameter, over the kept
        memory, relative to the mean before the update), clipped to
        ``[adapt_bounds[0], adapt_bounds[1]] * sigma_0^2``. "decay": after the k-th tell
        ``sigma = max(sigma_0 * decay**k, sigma_min)``.
    adapt_bounds : (float, float), optional
        Variance clip factors for "adaptive", ``0 < low <= high``. Default (0.1, 10.0).
    decay : float, optional
        Per-episode factor for "decay", in (0, 1]. Default 0.99.
    sigma_min : float or array_like, shape (n_params,), optional
        Floor of sigma for "decay", >= 0. Default 0.
    negative_returns : {"raise", "clip"}, optional
        PoWER treats returns as an improper probability, so they must be >= 0.
        "raise" (default): a negative return raises ValueError. "clip": it is stored as 0
        (no weight). Zero returns are always accepted and carry no weight.
    credit : {"episode", "time"}, optional
        "episode" (default): every parameter of rollout k is weighted by its return R_k.
        "time": the per-time-step form with the exploration held over the episode - the
        return-to-go Q_k(t) (= R_k up to the reward, 0 after it) weighted by each
        parameter's activation over time, ``q_ki = R_k * credit_ki`` with ``credit`` given to
        ``tell`` (:func:`ballcup_ros.learning.loop.reward_credit`); parameter i then moves by
        ``sum_k q_ki eps_ki / sum_k q_ki`` and stays put (mean and adaptive sigma) where
        ``sum_k q_ki = 0`` - parameters acting only after the reward learn nothing from it.

    Notes
    -----
    ``tell`` accepts any parameters, not only asked ones (e.g. the demonstration itself
    with its return, to seed the memory). If every kept memory entry has return 0, the
    mean (and an adaptive sigma) stay unchanged: there is no division by zero.
    """

    batchable = True

    batch_size = 1

    def __init__(self, mean, rng: RngLike = None, *, sigma, n_best: int = 10,
                 min_weight: float = 1e-6, exploration: str = "fixed",
                 adapt_bounds: Tuple[float, float] = (0.1, 10.0), decay: float = 0.99,
                 sigma_min=0.0, negative_returns: str = "raise", credit: str = "episode"):
        super().__init__(mean, rng)
        n = self.n_params
        self._sigma_opt = self._check_sigma(sigma, "sigma", n)
        self._sigma0 = np.broadcast_to(np.asarray(self._sigma_opt, dtype=float), (n,)).copy()
        if isinstance(n_best, bool) or not isinstance(n_best, numbers.Integral) or n_best < 1:
            raise ValueError(f"n_best: got {n_best!r}; allowed: an integer >= 1")
        self._n_best = int(n_best)
        mw = _real(min_weight, "min_weight", f"a number in [0, 1/n_best) = [0, {1 / self._n_best!r})")
        if not 0.0 <= mw < 1.0 / self._n_best:
            raise ValueError(f"min_weight: got {min_weight!r}; allowed: a number in "
                             f"[0, 1/n_best) = [0, {1 / self._n_best!r})")
        self._min_weight = mw
        if exploration not in EXPLORATION_MODES:
            raise ValueError(f"exploration: got {exploration!r}; allowed: {list(EXPLORATION_MODES)}")
        self._exploration = str(exploration)
        try:
            lo, hi = adapt_bounds
        except (TypeError, ValueError):
            raise ValueError(f"adapt_bounds: got {adapt_bounds!r}; allowed: a pair "
                             f"(low, high) with 0 < low <= high") from None
        lo = _real(lo, "adapt_bounds", "a pair (low, high) with 0 < low <= high")
        hi = _real(hi, "adapt_bounds", "a pair (low, high) with 0 < low <= high")
        if not 0.0 < lo <= hi:
            raise ValueError(f"adapt_bounds: got {adapt_bounds!r}; allowed: a pair "
                             f"(low, high) with 0 < low <= high")
        self._adapt_bounds = (lo, hi)
        dec = _real(decay, "decay", "a number in (0, 1]")
        if not 0.0 < dec <= 1.0:
            raise ValueError(f"decay: got {decay!r}; allowed: a number in (0, 1]")
        self._decay = dec
        self._sigma_min_opt = self._check_sigma(sigma_min, "sigma_min", n)
        self._sigma_min = np.broadcast_to(np.asarray(self._sigma_min_opt, dtype=float), (n,)).copy()
        if negative_returns not in NEGATIVE_RETURN_MODES:
            raise ValueError(f"negative_returns: got {negative_returns!r}; "
                             f"allowed: {list(NEGATIVE_RETURN_MODES)}")
        self._negative_returns = str(negative_returns)
        if credit not in CREDIT_MODES:
            raise ValueError(f"credit: got {credit!r}; allowed: {list(CREDIT_MODES)}")
        self._credit = str(credit)
        self.uses_credit = self._credit == "time"

        self._sigma = self._sigma0.copy()
        # best first; ties keep the older rollout first (and in the memory)
        self._mem_params: List[np.ndarray] = []
        self._mem_returns: List[float] = []
        self._mem_episodes: List[int] = []
        self._mem_credit: List[np.ndarray] = []      # credit="time" only
        self._mem_counts: List[int] = []             # evaluations averaged into each return

    @staticmethod
    def _check_sigma(value, name: str, n: int):
        allowed = f"a number >= 0 or an array of shape ({n},) of numbers >= 0"
        arr = np.asarray(value)
        if arr.dtype == bool or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
        arr = arr.astype(float)
        if arr.ndim == 0:
            if not (np.isfinite(arr) and arr >= 0):
                raise ValueError(f"{name}: got {value!r}; allowed: {allowed}")
            return float(arr)
        if arr.shape != (n,):
            raise ValueError(f"{name}: got shape {arr.shape}; allowed: {allowed}")
        if not np.all(np.isfinite(arr) & (arr >= 0)):
            bad = int(np.argmax(~(np.isfinite(arr) & (arr >= 0))))
            raise ValueError(f"{name}: element {bad} is {arr[bad]!r}; allowed: {allowed}")
        return arr.tolist()

    # -- public extras --------------------------------------------------------------------------

    @property
    def sigma(self) -> np.ndarray:
        """Current exploration standard deviation per parameter, shape (n_params,) (a copy)."""
        return self._sigma.copy()

    @property
    def n_best(self) -> int:
        """Capacity of the memory of best rollouts."""
        return self._n_best

    @property
    def memory(self) -> List[Tuple[np.ndarray, float]]:
        """The stored rollouts, best first: ``[(theta_k (n_params,), R_k), ...]`` (copies).

        Holds ``min(n_episodes, n_best)`` entries: the highest returns told so far
        (negative ones as clipped to 0 with ``negative_returns="clip"``).
        """
        return [(p.copy(), r) for p, r in zip(self._mem_params, self._mem_returns)]

    @property
    def memory_returns(self) -> np.ndarray:
        """Returns in the memory, best first, shape (len(memory),)."""
        return np.array(self._mem_returns, dtype=float)

    @property
    def memory_evaluations(self) -> List[int]:
        """Episodes averaged into each memory entry's return, best first (1 unless re-evaluated)."""
        return list(self._mem_counts)

    def reevaluation_params(self) -> np.ndarray:
        """The parameters worth running again on a noisy robot: the memory's best entry, the one
        most likely kept by a lucky return (a copy). ValueError with an empty memory."""
        if not self._mem_params:
            raise ValueError("reevaluation_params: the memory is empty (no rollout told yet)")
        return self._mem_params[0].copy()

    def retell(self, params, ret: float) -> None:
        """Report a re-evaluation of a memory entry (:meth:`reevaluation_params`): its return
        becomes the mean of all its evaluations, the memory is re-ranked and the mean is
        updated from it (an episode of the count, no new entry). ``credit="episode"`` only.

        Robust policy search on a randomised robot: a rollout kept for one lucky return is
        down-weighted once its luck does not repeat."""
        if self.uses_credit:
            raise ValueError("retell: not with credit='time'")
        p = np.asarray(params, dtype=float)
        i = next((i for i, m in enumerate(self._mem_params) if np.array_equal(m, p)), None)
        if i is None:
            raise ValueError("retell: params are not in the memory (ask reevaluation_params)")
        r = max(float(ret), 0.0) if self._negative_returns == "clip" else float(ret)
        if not np.isfinite(r) or r < 0.0:
            raise ValueError(f"ret: got {ret!r}; PoWER needs finite returns >= 0")
        n = self._mem_counts[i]
        mean_return = (self._mem_returns[i] * n + r) / (n + 1)
        entry = (self._mem_params.pop(i), self._mem_episodes.pop(i), n + 1)
        self._mem_returns.pop(i)
        self._mem_counts.pop(i)
        j = 0
        while j < len(self._mem_returns) and self._mem_returns[j] >= mean_return:
            j += 1
        self._mem_params.insert(j, entry[0])
        self._mem_returns.insert(j, mean_return)
        self._mem_episodes.insert(j, entry[1])
        self._mem_counts.insert(j, entry[2])
        self._update_mean()
        if self._exploration == "decay":
            self._sigma = np.maximum(self._sigma0 * self._decay ** (self._n_episodes + 1), self._sigma_min)
        self._n_episodes += 1

    def update_weights(self) -> np.ndarray:
        """Normalised weights the last update gave to the memory entries (best first),
        shape (len(memory),); 0 for discarded entries, all 0 when every return is 0."""
        return self._weights(np.array(self._mem_returns, dtype=float))

    # -- EpisodicOptimizer --------------------------------------------------------------------

    def options(self) -> Dict[str, Any]:
        return {
            "sigma": self._sigma_opt,
            "n_best": self._n_best,
            "min_weight": self._min_weight,
            "exploration": self._exploration,
            "adapt_bounds": list(self._adapt_bounds),
            "decay": self._decay,
            "sigma_min": self._sigma_min_opt,
            "negative_returns": self._negative_returns,
            "credit": self._credit,
        }

    def _ask(self) -> np.ndarray:
        z = self._rng.standard_normal(self.n_params)
        return self._mean + self._sigma * z

    def _weights(self, returns: np.ndarray) -> np.ndarray:
        w = np.zeros_like(returns)
        total = returns.sum()
        if returns.size == 0 or not total > 0.0:
            return w
        keep = (returns > 0.0) & (returns / total >= self._min_weight)
        kept = returns[keep]
        w[keep] = kept / kept.sum()
        return w

    def _tell(self, params: np.ndarray, ret: float, credit: np.ndarray | None = None) -> None:
        if ret < 0.0:
            if self._negative_returns == "raise":
                raise ValueError(f"ret: got {ret!r}; PoWER needs returns >= 0 "
                                 f"(or negative_returns='clip' to store them as 0)")
            ret = 0.0
        self._insert(params, ret, self._n_episodes, credit)
        self._update_mean()
        if self._exploration == "decay":
            k = self._n_episodes + 1
            self._sigma = np.maximum(self._sigma0 * self._decay ** k, self._sigma_min)

    def _update_mean(self) -> None:
        """The update from the memory: mean (and an adaptive sigma)."""
        theta = self._mean
        returns = np.array(self._mem_returns, dtype=float)
        w = self._weights(returns)
        keep = w > 0.0
        if np.any(keep):
            idx = np.flatnonzero(keep)
            r_kept = returns[keep]
            eps = np.stack([self._mem_params[i] for i in idx]) - theta
            if self.uses_credit:
                q = r_kept[:, None] * np.stack([self._mem_credit[i] for i in idx])   # (m, n)
                total = q.sum(axis=0)
                moved = total > 0.0
                safe = np.where(moved, total, 1.0)
                self._mean = theta + np.where(moved, (q * eps).sum(axis=0) / safe, 0.0)
                var = np.where(moved, (q * eps * eps).sum(axis=0) / safe, self._sigma ** 2)
            else:
                self._mean = theta + (r_kept @ eps) / r_kept.sum()
                var = (r_kept @ (eps * eps)) / r_kept.sum()
            if self._exploration == "adaptive":
                lo, hi = self._adapt_bounds
                var0 = self._sigma0 ** 2
                self._sigma = np.sqrt(np.clip(var, lo * var0, hi * var0))

    def _insert(self, params: np.ndarray, ret: float, episode: int,
                credit: np.ndarray | None = None) -> None:
        if len(self._mem_returns) >= self._n_best and not ret > self._mem_returns[-1]:
            return
        # first position whose return is strictly lower: ties keep older entries first
        i = 0
        while i < len(self._mem_returns) and self._mem_returns[i] >= ret:
            i += 1
        self._mem_params.insert(i, params.copy())
        self._mem_returns.insert(i, float(ret))
        self._mem_episodes.insert(i, int(episode))
        self._mem_counts.insert(i, 1)
        if self.uses_credit:
            self._mem_credit.insert(i, np.ones(self.n_params) if credit is None else credit.copy())
        del self._mem_params[self._n_best:], self._mem_returns[self._n_best:], \
            self._mem_episodes[self._n_best:], self._mem_credit[self._n_best:], self._mem_counts[self._n_best:]

    def _algorithm_state(self) -> Dict[str, Any]:
        return {
            "sigma": self._sigma.tolist(),
            "memory": [{"params": p.tolist(), "return": r, "episode": e,
                        **({"evaluations": self._mem_counts[i]} if self._mem_counts[i] != 1 else {}),
                        **({"credit": self._mem_credit[i].tolist()} if self.uses_credit else {})}
                       for i, (p, r, e) in enumerate(zip(self._mem_params, self._mem_returns,
                                                         self._mem_episodes))],
        }

    def _load_algorithm_state(self, state: Dict[str, Any]) -> None:
        n = self.n_params
        sigma = np.array(state["sigma"], dtype=float)
        if sigma.shape != (n,):
            raise ValueError(f"state['algorithm_state']['sigma']: expected shape ({n},), "
                             f"got {sigma.shape}")
        mem = state["memory"]
        if len(mem) > self._n_best:
            raise ValueError(f"state['algorithm_state']['memory']: {len(mem)} entries, "
                             f"more than n_best = {self._n_best}")
        params = [np.array(m["params"], dtype=float) for m in mem]
        for i, p in enumerate(params):
            if p.shape != (n,):
                raise ValueError(f"state['algorithm_state']['memory'][{i}]['params']: "
                                 f"expected shape ({n},), got {p.shape}")
        credit = []
        if self.uses_credit:
            for i, m in enumerate(mem):
                c = np.array(m.get("credit", np.ones(n)), dtype=float)
                if c.shape != (n,):
                    raise ValueError(f"state['algorithm_state']['memory'][{i}]['credit']: "
                                     f"expected shape ({n},), got {c.shape}")
                credit.append(c)
        self._mem_credit = credit
        self._sigma = sigma
        self._mem_params = params
        self._mem_returns = [float(m["return"]) for m in mem]
        self._mem_episodes = [int(m["episode"]) for m in mem]
        self._mem_counts = [int(m.get("evaluations", 1)) for m in mem]
