"""The record of one episode: time series of states, references and poses, one row per
control tick - what every transport returns, the bag holds, and the reward is computed from."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["EpisodeRecord"]

@dataclass
class EpisodeRecord:
    """Time series of one episode, one row per control tick (the reset state first).

    Attributes
    ----------
    t : ndarray, (n,)
        s since the episode's start.
    q, qd, effort : ndarray, (n, n_joints)
        Measured joint positions (rad), velocities (rad/s), applied torques (N m).
    q_ref : ndarray, (n, n_joints)
        Reference positions (rad) answered at each tick (the last row repeats the hold).
    ball_pos, cup_pos : ndarray, (n, 3)
        Ball centre and rim centre (m, world).
    cup_axis : ndarray, (n, 3)
        Unit vector out of the cup's opening (world).
    info : dict
        Transport-specific facts (weights hash, stamps, episode parameters, ...).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    q_ref: np.ndarray
    ball_pos: np.ndarray
    cup_pos: np.ndarray
    cup_axis: np.ndarray
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)
