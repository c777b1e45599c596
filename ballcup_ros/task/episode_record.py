"""The record of one episode: time series of states, references and poses, one row per
control tick - what every transport returns, the bag holds, and the reward is computed from."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["EpisodeRecord"]

_SERIES = ("t", "q", "qd", "effort", "q_ref", "ball_pos", "cup_pos", "cup_axis")


def _same(a, b) -> bool:
    """Equality of nested dicts, lists and arrays (arrays bit for bit, NaN equal to NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return bool(a == b)


@dataclass(eq=False)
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

    def __eq__(self, other) -> bool:
        """Equal when every series is equal bit for bit (NaN = NaN) and the infos are equal."""
        if not isinstance(other, EpisodeRecord):
            return NotImplemented
        return all(_same(getattr(self, k), getattr(other, k)) for k in _SERIES) and _same(self.info, other.info)

    __hash__ = None
