"""Tabular SARSA(lambda) with epsilon-greedy exploration and a box discretiser (no ROS).

The value-function route to ball-in-a-cup (Nemec et al. 2010) learns the swing-up with
SARSA on a discretised state. This module is the learning machinery only; the task (state,
actions, rewards, the catch) is ``ballcup_ros.learning.swingup``.

* :class:`Discretiser` - a box grid over a continuous state: per dimension a list of bin
  edges; values beyond the outer edges fall into the outer bins, so every state has a cell.
* :class:`SarsaAgent` - Q-table (n_states, n_actions), epsilon-greedy action choice from an
  injected ``numpy.random.Generator``, the on-policy TD update
  ``delta = r + gamma Q(s', a') - Q(s, a)`` (``r - Q(s, a)`` at a terminal transition) with
  accumulating or replacing eligibility traces (``lam = 0`` is one-step SARSA), and
  save/load of the table together with its bins and hyper-parameters (``.npz``).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

__all__ = ["Discretiser", "SarsaAgent"]


class Discretiser:
    """Box grid over a continuous state.

    Parameters
    ----------
    edges : sequence of array_like
        One strictly increasing array of inner bin edges per state dimension; dimension i
        has ``len(edges[i]) + 1`` bins. Bin j of dimension i holds values in
        ``[edges[i][j-1], edges[i][j])`` (unbounded at the ends).
    names : sequence of str, optional
        Names of the dimensions (for messages and saved tables).
    """

    def __init__(self, edges: Sequence, names: Optional[Sequence[str]] = None):
        self.edges = []
        for i, e in enumerate(edges):
            arr = np.asarray(e, dtype=float)
            if arr.ndim != 1 or arr.size < 1 or not np.all(np.isfinite(arr)):
                raise ValueError(f"edges[{i}] must be a non-empty 1-D list of finite numbers, got {e!r}")
            if np.any(np.diff(arr) <= 0):
                raise ValueError(f"edges[{i}] must be strictly increasing, got {arr.tolist()}")
            self.edges.append(arr)
        if not self.edges:
            raise ValueError("edges must name at least one dimension")
        self.names = list(names) if names is not None else [f"x{i}" for i in range(len(self.edges))]
        if len(self.names) != len(self.edges):
            raise ValueError(f"names has {len(self.names)} entries, edges {len(self.edges)}")
        self.shape = tuple(len(e) + 1 for e in self.edges)
        self.n_states = int(np.prod(self.shape))

    @property
    def n_dims(self) -> int:
        return len(self.edges)

    def cell(self, x) -> tuple:
        """Per-dimension bin indices of the state ``x`` (n_dims,)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_dims,) or not np.all(np.isfinite(x)):
            raise ValueError(f"state must be {self.n_dims} finite numbers ({self.names}), got {x.tolist()}")
        return tuple(int(np.searchsorted(e, v, side="right")) for e, v in zip(self.edges, x))

    def index(self, x) -> int:
        """Flat state index in ``[0, n_states)`` of the state ``x`` (n_dims,)."""
        return int(np.ravel_multi_index(self.cell(x), self.shape))

    def to_dict(self) -> dict:
        return {"names": self.names, "edges": [e.tolist() for e in self.edges]}

    @classmethod
    def from_dict(cls, d: dict) -> "Discretiser":
        return cls(d["edges"], d.get("names"))

    def __eq__(self, other) -> bool:
        return (isinstance(other, Discretiser) and self.names == other.names
                and len(self.edges) == len(other.edges)
                and all(np.array_equal(a, b) for a, b in zip(self.edges, other.edges)))


class SarsaAgent:
    """Tabular SARSA(lambda), epsilon-greedy.

    Parameters
    ----------
    n_states, n_actions : int
        Table size.
    rng : numpy.random.Generator
        The run's seeded generator (exploration and tie-breaking draw from it only).
    alpha : float
        Learning rate in (0, 1].
    gamma : float
        Discount in [0, 1].
    epsilon : float
        Probability of a uniformly random action, in [0, 1].
    lam : float
        Trace decay in [0, 1]; 0 = one-step SARSA.
    traces : str
        "replacing" or "accumulating".
    q_init : float
        Initial value of every entry (optimistic values explore).
    """

    TRACES = ("replacing", "accumulating")

    def __init__(self, n_states: int, n_actions: int, rng: np.random.Generator, *,
                 alpha: float = 0.1, gamma: float = 0.99, epsilon: float = 0.1, lam: float = 0.0,
                 traces: str = "replacing", q_init: float = 0.0):
        for name, value in (("n_states", n_states), ("n_actions", n_actions)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        _check_range("alpha", alpha, 0.0, 1.0, lo_open=True)
        _check_range("gamma", gamma, 0.0, 1.0)
        _check_range("epsilon", epsilon, 0.0, 1.0)
        _check_range("lam", lam, 0.0, 1.0)
        if traces not in self.TRACES:
            raise ValueError(f"traces must be one of {self.TRACES}, got {traces!r}")
        if not np.isfinite(q_init):
            raise ValueError(f"q_init must be finite, got {q_init!r}")
        self.n_states, self.n_actions = int(n_states), int(n_actions)
        self.rng = rng
        self.alpha, self.gamma, self.epsilon, self.lam = float(alpha), float(gamma), float(epsilon), float(lam)
        self.traces = traces
        self.q = np.full((self.n_states, self.n_actions), float(q_init))
        self.visits = np.zeros((self.n_states, self.n_actions), dtype=np.int64)
        self._e: dict[tuple[int, int], float] = {}    # sparse eligibility of this episode
        self.updates = 0

    # -- acting ------------------------------------------------------------------------------
    def greedy(self, s: int) -> int:
        """An action of largest Q(s, .); ties broken uniformly by the generator."""
        row = self.q[self._state(s)]
        best = np.flatnonzero(row == row.max())
        return int(best[0]) if best.size == 1 else int(self.rng.choice(best))

    def act(self, s: int, explore: bool = True) -> int:
        """Epsilon-greedy action in state ``s`` (greedy when ``explore`` is False)."""
        if explore and self.epsilon > 0 and self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n_actions))
        return self.greedy(s)

    # -- learning ----------------------------------------------------------------------------
    def begin_episode(self) -> None:
        """Clear the eligibility traces."""
        self._e.clear()

    def update(self, s: int, a: int, r: float, s_next: Optional[int] = None,
               a_next: Optional[int] = None) -> float:
        """One SARSA(lambda) step for the transition (s, a, r, s', a').

        With ``s_next`` None the transition is terminal (no bootstrap) and the traces are
        cleared. Returns the TD error.
        """
        s, a = self._state(s), self._action(a)
        if not np.isfinite(r):
            raise ValueError(f"reward must be finite, got {r!r}")
        if s_next is None:
            target = float(r)
        else:
            target = float(r) + self.gamma * self.q[self._state(s_next), self._action(a_next)]
        delta = target - self.q[s, a]
        self.visits[s, a] += 1
        self.updates += 1
        if self.lam == 0.0:
            self.q[s, a] += self.alpha * delta
        else:
            if self.traces == "replacing":
                for b in range(self.n_actions):          # replacing traces clear the other actions
                    self._e.pop((s, b), None)
                self._e[(s, a)] = 1.0
            else:
                self._e[(s, a)] = self._e.get((s, a), 0.0) + 1.0
            decay = self.gamma * self.lam
            for key, e in list(self._e.items()):
                self.q[key] += self.alpha * delta * e
                e *= decay
                if e < 1e-4:
                    del self._e[key]
                else:
                    self._e[key] = e
        if s_next is None:
            self._e.clear()
        return float(delta)

    # -- persistence ---------------------------------------------------------------------------
    def save(self, path, discretiser: Optional[Discretiser] = None, extra: Optional[dict] = None) -> Path:
        """Write the Q-table, visit counts, hyper-parameters and the bins to ``path`` (.npz),
        atomically (a temporary file renamed)."""
        path = Path(path)
        meta = {"alpha": self.alpha, "gamma": self.gamma, "epsilon": self.epsilon, "lam": self.lam,
                "traces": self.traces, "updates": self.updates,
                "discretiser": discretiser.to_dict() if discretiser is not None else None,
                "extra": extra or {}}
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, q=self.q, visits=self.visits, meta=np.array(json.dumps(meta)))
        tmp.replace(path)
        return path

    @staticmethod
    def read(path) -> tuple[np.ndarray, np.ndarray, dict]:
        """The table (n_states, n_actions), visit counts and metadata of a saved file."""
        try:
            with np.load(path, allow_pickle=False) as f:
                return f["q"].copy(), f["visits"].copy(), json.loads(str(f["meta"]))
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"Q-table file {str(path)!r} is unreadable: {exc}") from None

    def load(self, path, discretiser: Optional[Discretiser] = None) -> dict:
        """Replace this agent's table by a saved one (the hyper-parameters stay this agent's).

        Raises ValueError when the table's shape or its bins differ from this agent's."""
        q, visits, meta = self.read(path)
        if q.shape != self.q.shape:
            raise ValueError(f"Q-table {str(path)!r} has shape {q.shape}, expected {self.q.shape}")
        saved = meta.get("discretiser")
        if discretiser is not None and saved is not None and Discretiser.from_dict(saved) != discretiser:
            raise ValueError(f"Q-table {str(path)!r} was learned on other bins: {saved}, "
                             f"expected {discretiser.to_dict()}")
        self.q, self.visits = q.astype(float), visits.astype(np.int64)
        return meta

    # -- checks --------------------------------------------------------------------------------
    def _state(self, s) -> int:
        if not 0 <= s < self.n_states:
            raise ValueError(f"state index must be in [0, {self.n_states}), got {s!r}")
        return int(s)

    def _action(self, a) -> int:
        if a is None or not 0 <= a < self.n_actions:
            raise ValueError(f"action must be in [0, {self.n_actions}), got {a!r}")
        return int(a)


def _check_range(name, value, lo, hi, lo_open=False):
    ok = isinstance(value, (int, float, np.floating)) and not isinstance(value, bool) and np.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        raise ValueError(f"{name} must be in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")
