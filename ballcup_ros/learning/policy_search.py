"""The one interface shared by every episodic learning algorithm of the project (no rclpy).

An optimizer searches the flat parameter vector of a policy (for the project's DMP policy,
the 7 x 31 = 217 forcing-term weights, joint-major) by trial and error::

    opt = make_optimizer("power", mean=theta0, rng=np.random.default_rng(0), sigma=5.0)
    for episode in range(100):
        theta = opt.ask()              # (n_params,) parameters to try next
        ret = run_episode(theta)       # the episode's return (a float)
        opt.tell(theta, ret)           # the optimizer updates (PoWER: after every tell)
        save(opt.state_dict())         # plain JSON-serialisable data
    final = opt.mean                   # the current policy, without exploration

Contract
--------
* :meth:`EpisodicOptimizer.ask` draws the parameters of the next rollout from the
  optimizer's own Generator. It does not change any other state, so a run resumed from a
  state saved *after* the last ``tell`` asks again exactly the parameters of an episode
  that was interrupted before its ``tell``.
* :meth:`EpisodicOptimizer.tell` is called once per evaluated rollout, with the
  parameters actually run and the episode's return (higher is better). Each algorithm
  documents whether it accepts parameters it did not ask for (PoWER does).
* ``batch_size`` is the number of ``tell`` calls per update (1 for PoWER).
* ``tell`` may carry a ``credit`` vector (n_params,) in [0, 1]: the share of each
  parameter's influence on the episode that lies before the reward (the return-to-go of a
  time-step formulation; :func:`ballcup_ros.learning.loop.reward_credit` computes it for DMP
  weights). Algorithms that use it set ``uses_credit = True`` (PoWER with
  ``credit="time"``); the others ignore it.
* :meth:`EpisodicOptimizer.state_dict` returns plain data (dict/list/str/int/float/bool/
  None) including the Generator's ``bit_generator.state``; ``json.dumps`` works on it, and
  Python's float repr round-trips exactly, so loading it (directly or after a JSON round
  trip) into a freshly made optimizer with the same options continues bit for bit.
* Give each optimizer its own Generator: loading a state overwrites the Generator's state.

Adding an algorithm
-------------------
Subclass :class:`EpisodicOptimizer`, implement ``_ask``, ``_tell``, ``options``,
``_algorithm_state`` and ``_load_algorithm_state``, decorate the class with
``@register_optimizer("name")`` and add ``"name": "module.path"`` to ``_BUILTIN_MODULES``
so that :func:`make_optimizer` finds it without an explicit import.
"""
from __future__ import annotations

import abc
import importlib
import json
import numbers
from typing import Any, Callable, ClassVar, Dict, Optional, Type, Union

import numpy as np

from ballcup_ros.learning.exploration import DEFAULT_SIGMA_SCALING, default_options, optimizer_options

__all__ = [
    "Optimizer",
    "EpisodicOptimizer",
    "optimizer_class",
    "STATE_FORMAT",
    "as_generator",
    "available_optimizers",
    "episodic_optimizers",
    "make_optimizer",
    "optimizer_from_state",
    "register_optimizer",
]

STATE_FORMAT = 1
"""Version of the state_dict layout written by this module."""

RngLike = Union[np.random.Generator, int, None]

# name -> module that registers it when imported (so make_optimizer needs no prior import)
_BUILTIN_MODULES: Dict[str, str] = {
    "power": "ballcup_ros.learning.power",
    "reinforce": "ballcup_ros.learning.reinforce",
    "enac": "ballcup_ros.learning.enac",
    "erwr": "ballcup_ros.learning.erwr",
    "fd": "ballcup_ros.learning.finite_differences",
    "cmaes": "ballcup_ros.learning.cmaes",
    "sarsa": "ballcup_ros.learning.swingup",
}
_REGISTRY: Dict[str, Type["Optimizer"]] = {}


def as_generator(rng: RngLike) -> np.random.Generator:
    """A numpy Generator from a Generator (returned as is), an int seed, or None (fresh
    OS entropy, not reproducible)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, numbers.Integral) and not isinstance(rng, bool)):
        return np.random.default_rng(rng)
    raise ValueError(f"rng: expected a numpy.random.Generator, an int seed or None, "
                     f"got {type(rng).__name__}")


def _rng_state(rng: np.random.Generator) -> dict:
    return _plain(rng.bit_generator.state)


def _plain(x):
    """Deep copy into JSON-native types (numpy scalars/arrays -> Python numbers/lists)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


class Optimizer(abc.ABC):
    """What the learning loop asks and tells, one episode at a time.

    An episodic optimizer (:class:`EpisodicOptimizer`) asks for the parameters of the policy
    for the next episode and learns from the return it is told. An optimizer that learns
    inside the episode (``in_episode = True``, SARSA) asks for a reference source that
    explores and updates as it runs (``ballcup_ros.task.runner``); the return it is told only
    closes the episode. The registry (:func:`register_optimizer`) takes both kinds.
    """

    name: ClassVar[str] = ""
    #: True when :meth:`ask` returns a reference source that learns while it runs
    in_episode: ClassVar[bool] = False
    #: True when :meth:`state_dict` lets a run resume (``ballcup_ros.learning.resume``)
    resumable: ClassVar[bool] = False
    #: True when :meth:`ask` may be called K times before K tells (a batch of samples from the
    #: same policy): each sample drawn afresh and scored against the policy it came from.
    #: PoWER's update (a return-weighted mean of the best rollouts' explorations) is; an
    #: optimizer that derives its next sample from the tells so far (CMA-ES's generations,
    #: finite differences' perturbation groups) or scores a sample against the mean at the
    #: time of the tell (REINFORCE, eNAC, eRWR) is not.
    batchable: ClassVar[bool] = False
    #: True when ``tell`` takes the per-parameter ``credit`` (see the module notes)
    uses_credit: bool = False
    #: the class of the run's history (None: the learning loop's ``History``)
    history_class: ClassVar[Optional[type]] = None

    @classmethod
    @abc.abstractmethod
    def for_learning(cls, *, dmp, rng: np.random.Generator, sim=None, **options) -> tuple["Optimizer", dict]:
        """Build the optimizer for learning ball-in-a-cup from ``dmp`` (the imitated policy)
        with the run's Generator and the user's options; returns it and the options to record
        (the shipped defaults filled in)."""

    @abc.abstractmethod
    def ask(self):
        """The policy of the next episode: parameters (n_params,) or a reference source."""

    @abc.abstractmethod
    def tell(self, policy, ret: float, credit=None) -> None:
        """Report the episode that ran ``policy`` and its return."""

    @abc.abstractmethod
    def greedy(self):
        """The policy to evaluate without exploration (and without learning)."""

    def details(self, policy) -> dict:
        """Facts of the episode that just ran ``policy``, for its log (JSON-friendly)."""
        return {}

    def history_fields(self, logs: list) -> dict:
        """Fields the run's history adds for this optimizer from the episodes' logs (e.g. SARSA's
        table); a ``weights`` entry replaces the final DMP weights."""
        return {}


class EpisodicOptimizer(Optimizer):
    """Base class of the project's episodic policy-search algorithms (ask / tell).

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial policy parameters (e.g. the DMP weights imitated from the demonstration),
        in the policy's own units. Copied.
    rng : numpy.random.Generator or int or None
        The optimizer's only source of randomness (an int seeds ``default_rng``).

    Attributes
    ----------
    name : str
        Registry name of the algorithm (class attribute).
    batch_size : int
        Number of ``tell`` calls per update.
    """

    batch_size: ClassVar[int] = 1
    resumable: ClassVar[bool] = True

    @classmethod
    def for_learning(cls, *, dmp, rng: np.random.Generator, sim=None, **options) -> tuple["EpisodicOptimizer", dict]:
        """Over the DMP's flat weights, from the imitated ones, with the shipped options of
        ``config/learner.yaml`` under ``options`` and the exploration std spread over the
        weights by ``sigma_scaling`` (:mod:`ballcup_ros.learning.exploration`)."""
        recorded = {**default_options(cls.name), "sigma_scaling": DEFAULT_SIGMA_SCALING, **options}
        return cls(dmp.params_flat, rng, **optimizer_options(cls.name, dmp, options)), recorded

    def greedy(self) -> np.ndarray:
        """The current mean (:attr:`mean`)."""
        return self.mean

    def __init__(self, mean, rng: RngLike = None):
        m = np.array(mean, dtype=float)      # copy
        if m.ndim != 1 or m.shape[0] < 1:
            raise ValueError(f"mean: expected shape (n_params,) with n_params >= 1, got {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ValueError("mean: contains non-finite values")
        self._mean = m
        self._rng = as_generator(rng)
        self._n_episodes = 0
        self._best_params: Optional[np.ndarray] = None
        self._best_return: Optional[float] = None

    # -- the interface ------------------------------------------------------------------------

    def ask(self) -> np.ndarray:
        """Parameters of the next rollout.

        Returns
        -------
        ndarray, shape (n_params,)
            A new array (the caller may keep or modify it).
        """
        p = np.array(self._ask(), dtype=float)
        assert p.shape == self._mean.shape, (p.shape, self._mean.shape)
        return p

    def tell(self, params, ret: float, credit=None) -> None:
        """Report one rollout: the parameters that were run and the episode's return.

        Parameters
        ----------
        params : array_like, shape (n_params,)
            Parameters of the rollout (usually what :meth:`ask` returned).
        ret : float
            The episode's return (higher is better); must be finite. Each algorithm
            documents its treatment of zero and negative returns.
        credit : array_like, shape (n_params,), optional
            Share in [0, 1] of each parameter's influence that precedes the reward; used
            only when ``uses_credit`` (otherwise ignored). None = 1 everywhere.

        Raises
        ------
        ValueError
            On a wrong shape or non-finite values.
        """
        p = np.array(params, dtype=float)
        if p.shape != self._mean.shape:
            raise ValueError(f"params: expected shape {self._mean.shape}, got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("params: contains non-finite values")
        if isinstance(ret, bool) or not isinstance(ret, (numbers.Real, np.ndarray)):
            raise ValueError(f"ret: expected a finite real number, got {ret!r}")
        if np.ndim(ret) != 0:
            raise ValueError(f"ret: expected a scalar, got shape {np.shape(ret)}")
        r = float(ret)
        if not np.isfinite(r):
            raise ValueError(f"ret: expected a finite real number, got {ret!r}")
        if self.uses_credit:
            self._tell(p, r, credit=self._check_credit(credit))
        else:
            self._tell(p, r)
        self._n_episodes += 1
        if self._best_return is None or r > self._best_return:
            self._best_return, self._best_params = r, p.copy()

    def _check_credit(self, credit) -> np.ndarray:
        if credit is None:
            return np.ones(self.n_params)
        c = np.array(credit, dtype=float)
        if c.shape != self._mean.shape:
            raise ValueError(f"credit: expected shape {self._mean.shape}, got {c.shape}")
        if not np.all(np.isfinite(c) & (c >= 0.0) & (c <= 1.0)):
            raise ValueError("credit: expected finite values in [0, 1]")
        return c

    @property
    def mean(self) -> np.ndarray:
        """Current policy parameters without exploration, shape (n_params,) (a copy)."""
        return self._mean.copy()

    @property
    def n_params(self) -> int:
        """Length of the parameter vector."""
        return int(self._mean.shape[0])

    @property
    def n_episodes(self) -> int:
        """Number of ``tell`` calls so far."""
        return self._n_episodes

    @property
    def best_return(self) -> Optional[float]:
        """Highest return told so far (as told, before any clipping), None before the first."""
        return self._best_return

    @property
    def best_params(self) -> Optional[np.ndarray]:
        """Parameters of the highest return told so far (a copy), None before the first."""
        return None if self._best_params is None else self._best_params.copy()

    @property
    def rng(self) -> np.random.Generator:
        """The optimizer's Generator."""
        return self._rng

    # -- state ------------------------------------------------------------------------------

    def state_dict(self) -> Dict[str, Any]:
        """Everything needed to continue this run bit for bit, as plain JSON-serialisable data.

        Returns
        -------
        dict
            Keys ``format``, ``algorithm``, ``n_params``, ``options``, ``mean``,
            ``n_episodes``, ``best_return``, ``best_params``, ``rng`` (the Generator's
            ``bit_generator.state``) and ``algorithm_state``.
        """
        state = {
            "format": STATE_FORMAT,
            "algorithm": self.name,
            "n_params": self.n_params,
            "options": _plain(self.options()),
            "mean": self._mean.tolist(),
            "n_episodes": self._n_episodes,
            "best_return": self._best_return,
            "best_params": None if self._best_params is None else self._best_params.tolist(),
            "rng": _rng_state(self._rng),
            "algorithm_state": _plain(self._algorithm_state()),
        }
        return state

    def load_state_dict(self, state: Dict[str, Any]) -> None:
        """Restore a state saved by :meth:`state_dict` (possibly after a JSON round trip).

        The optimizer must be of the same algorithm, parameter count and options.

        Raises
        ------
        ValueError
            When the state is of another format, algorithm, size or options.
        """
        if not isinstance(state, dict):
            raise ValueError(f"state: expected a dict, got {type(state).__name__}")
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"state['format']: expected {STATE_FORMAT}, got {state.get('format')!r}")
        if state.get("algorithm") != self.name:
            raise ValueError(f"state['algorithm']: expected {self.name!r}, "
                             f"got {state.get('algorithm')!r}")
        if state.get("n_params") != self.n_params:
            raise ValueError(f"state['n_params']: expected {self.n_params}, "
                             f"got {state.get('n_params')!r}")
        mine = json.loads(json.dumps(_plain(self.options())))
        theirs = json.loads(json.dumps(state.get("options")))
        if mine != theirs:
            keys = sorted(k for k in set(mine) | set(theirs or {}) if mine.get(k) != (theirs or {}).get(k))
            raise ValueError(f"state['options']: differ from this optimizer's options in {keys}; "
                             f"build it with optimizer_from_state() to adopt the saved options")
        mean = np.array(state["mean"], dtype=float)
        if mean.shape != self._mean.shape:
            raise ValueError(f"state['mean']: expected shape {self._mean.shape}, got {mean.shape}")
        rng_state = state["rng"]
        bg_name = rng_state.get("bit_generator") if isinstance(rng_state, dict) else None
        bg_cls = getattr(np.random, str(bg_name), None)
        if not (isinstance(bg_cls, type) and issubclass(bg_cls, np.random.BitGenerator)):
            raise ValueError(f"state['rng']: unknown bit generator {bg_name!r}")
        self._load_algorithm_state(state["algorithm_state"])      # validates before changing
        if type(self._rng.bit_generator) is not bg_cls:
            self._rng = np.random.Generator(bg_cls())
        self._rng.bit_generator.state = json.loads(json.dumps(rng_state))
        self._mean = mean
        self._n_episodes = int(state["n_episodes"])
        self._best_return = None if state["best_return"] is None else float(state["best_return"])
        bp = state["best_params"]
        self._best_params = None if bp is None else np.array(bp, dtype=float)

    # -- what each algorithm implements -------------------------------------------------------

    @abc.abstractmethod
    def _ask(self) -> np.ndarray:
        """Draw the next rollout's parameters (n_params,)."""

    @abc.abstractmethod
    def _tell(self, params: np.ndarray, ret: float) -> None:
        """Absorb one validated rollout; update ``self._mean`` when a batch is complete."""

    @abc.abstractmethod
    def options(self) -> Dict[str, Any]:
        """The constructor options (keyword arguments besides ``mean`` and ``rng``), as
        plain data: ``type(self)(mean, rng, **self.options())`` rebuilds the optimizer."""

    @abc.abstractmethod
    def _algorithm_state(self) -> Dict[str, Any]:
        """The algorithm's own mutable state, plain data."""

    @abc.abstractmethod
    def _load_algorithm_state(self, state: Dict[str, Any]) -> None:
        """Inverse of :meth:`_algorithm_state`."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_params={self.n_params}, n_episodes={self._n_episodes})"


# -- registry ------------------------------------------------------------------------------------

def register_optimizer(name: str) -> Callable[[Type[Optimizer]], Type[Optimizer]]:
    """Class decorator: make an :class:`Optimizer` subclass available by ``name``."""
    def deco(cls):
        if not (isinstance(cls, type) and issubclass(cls, Optimizer)):
            raise TypeError(f"{cls!r} is not an Optimizer subclass")
        other = _REGISTRY.get(name)
        if other is not None and other is not cls and other.__qualname__ != cls.__qualname__:
            raise ValueError(f"optimizer name {name!r} already registered by {other!r}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls
    return deco


def optimizer_class(name: str) -> Type[Optimizer]:
    """The registered optimizer class of ``name``; ValueError naming the available ones."""
    return _lookup(name)


def episodic_optimizers() -> list:
    """Sorted names of the registered optimizers that learn from whole episodes' returns."""
    return [n for n in available_optimizers() if not _lookup(n).in_episode]


def _lookup(name: str) -> Type[Optimizer]:
    if name not in _REGISTRY and name in _BUILTIN_MODULES:
        importlib.import_module(_BUILTIN_MODULES[name])
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"optimizer: unknown name {name!r}; "
                         f"available: {available_optimizers()}") from None


def available_optimizers() -> list:
    """Sorted names accepted by :func:`make_optimizer`."""
    return sorted(set(_REGISTRY) | set(_BUILTIN_MODULES))


def make_optimizer(name: str, mean, rng: RngLike = None, **options) -> EpisodicOptimizer:
    """Build a registered optimizer.

    Parameters
    ----------
    name : str
        E.g. ``"power"`` (see :func:`available_optimizers`).
    mean : array_like, shape (n_params,)
        Initial policy parameters.
    rng : numpy.random.Generator or int or None
        The optimizer's own Generator (or its seed).
    **options
        The algorithm's options (for PoWER: ``sigma``, ``n_best``, ...).
    """
    return _lookup(name)(mean, rng, **options)


def optimizer_from_state(state: Dict[str, Any], rng: RngLike = None) -> EpisodicOptimizer:
    """Rebuild an optimizer, options included, from a :meth:`~EpisodicOptimizer.state_dict`.

    ``rng`` only supplies the Generator object; its state is overwritten by the saved one.
    """
    if not isinstance(state, dict) or "algorithm" not in state:
        raise ValueError("state: expected a dict saved by EpisodicOptimizer.state_dict()")
    cls = _lookup(state["algorithm"])
    opt = cls(np.array(state["mean"], dtype=float), rng, **state.get("options", {}))
    opt.load_state_dict(state)
    return opt
