"""CMA-ES (Hansen & Ostermeier 2001) from the ``cma`` package behind the EpisodicOptimizer interface.

The evolution strategy itself is ``cma.CMAEvolutionStrategy`` (not re-implemented here); this
module only maps the project's one-rollout-at-a-time ``ask`` / ``tell`` onto its batch
``ask`` / ``tell``:

* a population of ``batch_size`` (cma's ``popsize``, lambda) candidates is drawn from cma as
  soon as the previous generation is complete (at construction, then after every update);
  ``ask()`` hands out its members in order (member ``batch_position``) and changes nothing;
* ``tell`` collects the rollouts; when ``batch_size`` have been told, cma's ``tell`` gets the
  told parameters with the **negated** returns (cma minimises, returns are maximised), and
  the mean becomes cma's distribution mean.

Randomness: cma draws its normal deviates through its ``randn`` option. Here that is a
:class:`GeneratorRandn`, a private ``numpy.random.Generator`` seeded with one integer drawn
from the optimizer's Generator at construction, so cma never touches numpy's global random
state (its ``seed`` option, which would seed the global state, is set to NaN = "do nothing").

State: ``state_dict()["algorithm_state"]["es"]`` is the whole ``CMAEvolutionStrategy``
(private Generator included) pickled, zlib-compressed and base64-encoded into a JSON string,
so a run resumes bit for bit, also mid-generation. A pickle is code: load only states you
wrote. It loads only with the same ``cma`` version (checked). Size: about 1 MB for 217
parameters (the covariance matrix and its eigendecomposition).
"""
from __future__ import annotations

import base64
import json
import pickle
import zlib
from typing import Any, Dict, List, Optional

import numpy as np

from ballcup_ros.learning.gaussian_batch import check_int, check_sigma
from ballcup_ros.learning.policy_search import EpisodicOptimizer, RngLike, register_optimizer

__all__ = ["CMAES", "GeneratorRandn", "RESERVED_CMA_OPTIONS"]

#: cma options set by this wrapper (not allowed in ``cma_options``)
RESERVED_CMA_OPTIONS = ("popsize", "popsize_factor", "seed", "randn", "CMA_stds", "verbose",
                        "verb_disp", "verb_log", "verb_plot", "verb_time", "verb_append",
                        "verb_filenameprefix", "signals_filename")


def _cma():
    try:
        import cma  # optional: only this optimizer needs the cma package
    except ImportError as exc:                                    # pragma: no cover
        raise ImportError("the 'cmaes' optimizer needs the cma package "
                          "(pip install cma, see requirements.txt)") from exc
    return cma


class GeneratorRandn:
    """``randn(*shape)`` for cma's ``randn`` option, from a private numpy Generator (picklable)."""

    def __init__(self, seed: int):
        self.generator = np.random.default_rng(seed)

    def __call__(self, *shape):
        return self.generator.standard_normal(shape)


def _encode(obj) -> str:
    return base64.b64encode(zlib.compress(pickle.dumps(obj, protocol=4), 6)).decode("ascii")


def _decode(text: str):
    return pickle.loads(zlib.decompress(base64.b64decode(text.encode("ascii"))))


@register_optimizer("cmaes")
class CMAES(EpisodicOptimizer):
    """CMA-ES (``cma.CMAEvolutionStrategy``), one generation of ``batch_size`` per update.

    Parameters
    ----------
    mean : array_like, shape (n_params,)
        Initial mean x0 (e.g. the DMP weights from imitation).
    rng : numpy.random.Generator or int or None
        One integer is drawn from it at construction to seed cma's private Generator.
    sigma : float or array_like, shape (n_params,)
        Initial search standard deviation per parameter, > 0 (CMA-ES cannot run without
        exploration). A scalar is cma's ``sigma0``; an array is passed as ``sigma0 = 1``
        and ``CMA_stds = sigma``. CMA-ES then adapts step size and covariance itself.
    batch_size : int, optional
        Population size lambda (cma's ``popsize``), >= 2. Default 10 (cma's own default
        would be ``4 + floor(3 ln n)``: 10 for n = 10, 20 for n = 217).
    cma_options : dict, optional
        Further ``cma`` options (JSON-serialisable values), e.g. ``{"CMA_diagonal": True}``;
        not those in :data:`RESERVED_CMA_OPTIONS`. Default none (cma's defaults).

    Notes
    -----
    Accepts any finite return. ``tell`` accepts parameters other than the asked member (cma
    is told the parameters actually run). cma's termination criteria are not enforced
    (``stop`` reports them); the optimizer keeps sampling.
    """

    def __init__(self, mean, rng: RngLike = None, *, sigma, batch_size: int = 10,
                 cma_options: Optional[Dict[str, Any]] = None):
        super().__init__(mean, rng)
        cma = _cma()
        n = self.n_params
        self._sigma_opt = check_sigma(sigma, "sigma", n, positive=True)
        self.batch_size = check_int(batch_size, "batch_size", 2)
        extra = {} if cma_options is None else cma_options
        if not isinstance(extra, dict):
            raise ValueError(f"cma_options: got {cma_options!r}; allowed: a dict of cma options")
        reserved = sorted(k for k in extra if k in RESERVED_CMA_OPTIONS)
        if reserved:
            raise ValueError(f"cma_options: got {reserved} which this wrapper sets; allowed: "
                             f"other cma options (not {list(RESERVED_CMA_OPTIONS)})")
        try:
            plain = json.loads(json.dumps(extra, allow_nan=False))
        except (TypeError, ValueError):
            raise ValueError(f"cma_options: got {cma_options!r}; allowed: JSON-serialisable "
                             f"values") from None
        valid = cma.CMAOptions()
        unknown = sorted(k for k in plain if k not in valid)
        if unknown:
            raise ValueError(f"cma_options: unknown cma option(s) {unknown}; allowed: "
                             f"cma.CMAOptions() keys")
        self._cma_options = plain

        self._seed = int(self._rng.integers(0, 2 ** 63 - 1))
        opts = {**plain, "popsize": self.batch_size, "seed": np.nan,
                "randn": GeneratorRandn(self._seed), "verbose": -9, "verb_disp": 0,
                "verb_log": 0, "verb_time": False, "signals_filename": ""}
        if isinstance(self._sigma_opt, list):
            sigma0, opts["CMA_stds"] = 1.0, list(self._sigma_opt)
        else:
            sigma0 = self._sigma_opt
        self._es = cma.CMAEvolutionStrategy(self._mean.copy(), sigma0, opts)
        self._cma_version = str(cma.__version__)
        self._population: List[np.ndarray] = self._draw()
        self._batch_params: List[np.ndarray] = []
        self._batch_returns: List[float] = []
        self._n_updates = 0

    def _draw(self) -> List[np.ndarray]:
        return [np.array(x, dtype=float) for x in self._es.ask()]

    # -- public extras -----------------------------------------------------------------------

    @property
    def es(self):
        """The underlying ``cma.CMAEvolutionStrategy`` (read it; changing it breaks resuming)."""
        return self._es

    @property
    def step_size(self) -> float:
        """cma's current overall step size sigma (times ``CMA_stds`` and sqrt(diag C) per parameter)."""
        return float(self._es.sigma)

    @property
    def population(self) -> List[np.ndarray]:
        """The current generation's candidates (copies), ``batch_size`` of them."""
        return [x.copy() for x in self._population]

    @property
    def batch_position(self) -> int:
        """Rollouts told in the current, unfinished generation."""
        return len(self._batch_returns)

    @property
    def n_updates(self) -> int:
        """Number of completed generations."""
        return self._n_updates

    @property
    def stop(self) -> Dict[str, Any]:
        """cma's termination criteria currently met (informational; not enforced)."""
        return dict(self._es.stop())

    # -- EpisodicOptimizer -------------------------------------------------------------------

    def options(self) -> Dict[str, Any]:
        return {"sigma": self._sigma_opt, "batch_size": self.batch_size,
                "cma_options": dict(self._cma_options) or None}

    def _ask(self) -> np.ndarray:
        return self._population[len(self._batch_returns)].copy()

    def _tell(self, params: np.ndarray, ret: float) -> None:
        self._batch_params.append(params.copy())
        self._batch_returns.append(float(ret))
        if len(self._batch_returns) == self.batch_size:
            self._es.tell([p.copy() for p in self._batch_params],
                          [-r for r in self._batch_returns])
            self._mean = np.array(self._es.result.xfavorite, dtype=float)
            self._batch_params, self._batch_returns = [], []
            self._n_updates += 1
            self._population = self._draw()

    def _algorithm_state(self) -> Dict[str, Any]:
        return {
            "cma_version": self._cma_version,
            "seed": self._seed,
            "es": _encode(self._es),
            "population": [x.tolist() for x in self._population],
            "batch": [{"params": p.tolist(), "return": r}
                      for p, r in zip(self._batch_params, self._batch_returns)],
            "n_updates": self._n_updates,
        }

    def _load_algorithm_state(self, state: Dict[str, Any]) -> None:
        n = self.n_params
        version = state.get("cma_version")
        if version != self._cma_version:
            raise ValueError(f"state['algorithm_state']['cma_version']: saved with cma {version!r}, "
                             f"this is cma {self._cma_version!r}; a CMA-ES state resumes only "
                             f"with the same cma version")
        try:
            es = _decode(state["es"])
        except Exception as exc:
            raise ValueError(f"state['algorithm_state']['es']: cannot be unpickled ({exc})") from None
        if int(getattr(es, "N", -1)) != n:
            raise ValueError(f"state['algorithm_state']['es']: a {getattr(es, 'N', '?')}-dimensional "
                             f"CMA-ES, expected {n}")
        pop = [np.array(x, dtype=float) for x in state["population"]]
        if len(pop) != self.batch_size or any(x.shape != (n,) for x in pop):
            raise ValueError(f"state['algorithm_state']['population']: expected {self.batch_size} "
                             f"vectors of shape ({n},)")
        batch = state["batch"]
        if len(batch) >= self.batch_size:
            raise ValueError(f"state['algorithm_state']['batch']: {len(batch)} rollouts, "
                             f"expected fewer than batch_size = {self.batch_size}")
        params = [np.array(b["params"], dtype=float) for b in batch]
        if any(p.shape != (n,) for p in params):
            raise ValueError(f"state['algorithm_state']['batch']: expected params of shape ({n},)")
        self._es = es
        self._seed = int(state["seed"])
        self._population = pop
        self._batch_params = params
        self._batch_returns = [float(b["return"]) for b in batch]
        self._n_updates = int(state["n_updates"])
