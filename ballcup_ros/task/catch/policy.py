"""A DMP with its catch: the whole policy an episode runs, learns, saves and replays (no ROS)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ballcup_ros.motion.dmp import DMP
from ballcup_ros.task.catch.settings import CatchSettings, catch_settings

__all__ = ["CatchingPolicy", "load_policy", "with_catch"]

#: the DMP file's metadata key that carries the catch settings
METADATA_KEY = "catch"


@dataclass
class CatchingPolicy:
    """A DMP (the swing-up, whose weights are learned) and the catch settings it runs with.

    The learner's view is the DMP's: :attr:`params_flat`, :attr:`n_params`, :attr:`weights`.
    """

    dmp: DMP
    catch: CatchSettings

    @property
    def n_params(self) -> int:
        return self.dmp.n_params

    @property
    def params_flat(self) -> np.ndarray:
        return self.dmp.params_flat

    @params_flat.setter
    def params_flat(self, value) -> None:
        self.dmp.params_flat = value

    @property
    def weights(self) -> np.ndarray:
        """The DMP's weights (n_joints, n_basis)."""
        return self.dmp.weights

    @property
    def rows(self) -> np.ndarray:
        """What ``/dmp/weights`` carries: the weights (the dmp node has the catch settings)."""
        return self.dmp.weights

    def copy(self) -> "CatchingPolicy":
        return CatchingPolicy(self.dmp.copy(), self.catch)

    def save(self, path) -> Path:
        """A DMP file (:meth:`DMP.save`) whose metadata holds the catch settings: :func:`load_policy`
        reads it back as this policy, ``DMP.load`` as its DMP."""
        dmp = self.dmp.copy()
        dmp.metadata = {**dmp.metadata, METADATA_KEY: self.catch.as_parameters()}
        return dmp.save(path)


def load_policy(path):
    """The policy in a DMP file: a CatchingPolicy when its metadata holds catch settings
    (written by :meth:`CatchingPolicy.save`), else the DMP."""
    dmp = DMP.load(path)
    spec = dmp.metadata.get(METADATA_KEY)
    if spec is None:
        return dmp
    dmp.metadata = {k: v for k, v in dmp.metadata.items() if k != METADATA_KEY}
    return CatchingPolicy(dmp, catch_settings(spec))


def with_catch(policy, catch):
    """``policy`` (a DMP or CatchingPolicy) running with ``catch`` (:func:`catch_settings`'s
    spec): a CatchingPolicy, or the bare DMP for ``"none"``."""
    dmp = policy.dmp if isinstance(policy, CatchingPolicy) else policy
    settings = catch_settings(catch)
    return CatchingPolicy(dmp, settings) if settings.active else dmp
