"""Catch metrics of a learning run, from its per-episode successes (no ROS): the episode of the
first catch and of regular success (the first window of 10 episodes with at least 8 catches),
the figures every learning benchmark and the seed compare."""
from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = ["CatchIndices", "first_catch_index", "regular_success_index"]


def first_catch_index(successes) -> Optional[int]:
    """1-based index of the first True, or None."""
    hits = np.flatnonzero(np.asarray(successes, dtype=bool))
    return int(hits[0]) + 1 if hits.size else None


def regular_success_index(successes, window: int = 10, required: int = 8) -> Optional[int]:
    """1-based index of the last episode of the first ``window`` consecutive episodes with at
    least ``required`` successes, or None."""
    s = np.asarray(successes, dtype=int)
    if s.size < window:
        return None
    counts = np.convolve(s, np.ones(window, dtype=int), mode="valid")
    hits = np.flatnonzero(counts >= required)
    return int(hits[0]) + window if hits.size else None


class CatchIndices:
    """``first_catch`` and ``regular_success`` of any history with a ``successes`` sequence."""

    successes: np.ndarray

    @property
    def first_catch(self) -> Optional[int]:
        """1-based number of the first episode that caught the ball, or None."""
        return first_catch_index(self.successes)

    @property
    def regular_success(self) -> Optional[int]:
        """1-based number of the last episode of the first window of 10 with >= 8 catches."""
        return regular_success_index(self.successes)
