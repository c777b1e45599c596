"""The torque node's lockstep join: a reference is answered with the joint state of the same
stamp, whichever of the two arrives first (DDS does not order messages across topics).

Both sides are kept by stamp, at most ``depth`` of each; a reference whose state never comes
is dropped when the pending queue overflows, and counted.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Optional

__all__ = ["StampJoin"]


class StampJoin:
    """Pairs of (state, reference) with equal stamps (ns).

    Parameters
    ----------
    depth : int
        How many unmatched states and how many unmatched references are kept.
    """

    def __init__(self, depth: int = 50):
        self.depth = int(depth)
        self._states: OrderedDict[int, Any] = OrderedDict()
        self._pending: OrderedDict[int, Any] = OrderedDict()
        self.dropped = 0          # references dropped without a state of their stamp

    def state(self, stamp_ns: int) -> Optional[Any]:
        """The kept state of this stamp, or None."""
        return self._states.get(stamp_ns)

    def add_state(self, stamp_ns: int, state) -> Optional[Any]:
        """Keep a state; returns the reference of the same stamp that was waiting for it."""
        self._states[stamp_ns] = state
        while len(self._states) > self.depth:
            self._states.popitem(last=False)
        return self._pending.pop(stamp_ns, None)

    def add_reference(self, stamp_ns: int, reference) -> tuple[Optional[Any], int]:
        """The state of the reference's stamp, or None (the reference waits for it); and how many
        waiting references this call dropped (0 or 1)."""
        state = self._states.get(stamp_ns)
        if state is not None:
            return state, 0
        self._pending[stamp_ns] = reference
        dropped = 0
        while len(self._pending) > self.depth:
            self._pending.popitem(last=False)
            dropped += 1
        self.dropped += dropped
        return None, dropped
