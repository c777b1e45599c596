"""Exploration of the episodic optimizers over the DMP weights: the shipped options of every
algorithm (``config/learner.yaml``) and how the exploration std is spread over the weights.
No rclpy."""
from __future__ import annotations

from typing import Any

import numpy as np

from ballcup_ros.common.params import load_defaults
from ballcup_ros.motion.dmp import DMP

__all__ = ["DEFAULT_SIGMA", "DEFAULT_SIGMA_SCALING", "DEFAULT_COUPLING_SIGMA", "SIGMA_SCALINGS",
           "default_options", "exploration_sigma", "coupled_exploration_sigma", "optimizer_options"]

_SHIPPED = load_defaults("learner")

#: exploration std shared by every algorithm (config/learner.yaml: sigma); with the default
#: "phase" scaling, weight i of every joint gets sigma / c_i (c_i: the phase at basis i's centre)
DEFAULT_SIGMA = float(_SHIPPED["sigma"])
#: how sigma is spread over the DMP weights: "phase" or "uniform"
SIGMA_SCALINGS = ("phase", "uniform")
DEFAULT_SIGMA_SCALING = _SHIPPED["sigma_scaling"]
#: exploration std of the coupling gains (learn(coupling=...)): provisional, not yet measured
DEFAULT_COUPLING_SIGMA = 300.0


def default_options(algorithm: str) -> dict[str, Any]:
    """The shipped options of an episodic algorithm (``config/learner.yaml``): ``sigma`` and its
    own section (``power.*`` for PoWER)."""
    own = {name.split(".", 1)[1]: value for name, value in _SHIPPED.items()
           if name.startswith(algorithm + ".")}
    return {"sigma": DEFAULT_SIGMA, **own}


def exploration_sigma(dmp: DMP, sigma, scaling: str = DEFAULT_SIGMA_SCALING) -> np.ndarray:
    """Per-weight exploration std, shape (n_joints * n_basis,), in the weights' flat order.

    "uniform": ``sigma`` for every weight. "phase": ``sigma / c_i`` for basis i (the same for
    every joint), with ``c_i`` the canonical phase at the basis centre. The forcing term is
    ``sum psi_i w_i x / sum psi_i``: a weight acts scaled by the phase x, which decays from 1 to
    ~0.016 over the movement, so uniform noise hardly moves the late part of the movement - the
    part that places the cup under the falling ball. Dividing by the phase gives every basis a
    comparable effect on the trajectory (measured: docs/learning.md).
    """
    if scaling not in SIGMA_SCALINGS:
        raise ValueError(f"sigma_scaling: got {scaling!r}; allowed: {list(SIGMA_SCALINGS)}")
    base = np.broadcast_to(np.asarray(sigma, dtype=float), (dmp.n_weights,)).copy()
    if scaling == "phase":
        base /= np.tile(dmp.centers, dmp.n_joints)
    return base


def coupled_exploration_sigma(policy, sigma, coupling_sigma, scaling: str = DEFAULT_SIGMA_SCALING) -> np.ndarray:
    """Per-parameter exploration std of a coupled policy (:class:`ballcup_ros.task.coupled.CoupledPolicy`),
    shape (n_params,): the weights' (:func:`exploration_sigma`) then ``coupling_sigma`` for every
    gain, divided like the weights' by the phase at its basis function's centre under "phase"
    (a gain acts through the same normalised, phase-scaled basis)."""
    weights = exploration_sigma(policy.dmp, sigma, scaling)
    n_joints, n_features, n_basis = policy.gains.shape
    gains = np.full((n_joints, n_features, n_basis), float(coupling_sigma))
    if scaling == "phase" and n_basis > 1:
        gains /= policy.gains.centres
    return np.concatenate([weights, gains.ravel()])


def optimizer_options(algorithm: str, dmp: DMP, options: dict) -> dict:
    """The optimizer's options: :func:`default_options` overlaid by ``options``, with
    ``sigma`` spread over the weights by ``sigma_scaling`` (popped from the options)."""
    opts = {**default_options(algorithm), **options}
    scaling = opts.pop("sigma_scaling", DEFAULT_SIGMA_SCALING)
    coupling_sigma = opts.pop("coupling_sigma", None)
    if hasattr(dmp, "gains"):                   # a coupled policy: the gains are explored too
        opts["sigma"] = coupled_exploration_sigma(
            dmp, opts.get("sigma", DEFAULT_SIGMA),
            DEFAULT_COUPLING_SIGMA if coupling_sigma is None else coupling_sigma, scaling)
    else:
        opts["sigma"] = exploration_sigma(dmp, opts.get("sigma", DEFAULT_SIGMA), scaling)
    return opts
