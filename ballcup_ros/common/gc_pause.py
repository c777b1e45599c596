"""Python's garbage collector kept out of the control loop.

A collection walks the tracked objects of its generations: in a learner process the rclpy,
numpy and MuJoCo start-up state plus an episode's worth of messages, which the speed issue
(#18) measured at 30-50 us per 2 ms tick and a full pass per episode. :func:`freeze_startup` moves what exists after
start-up out of the collector's sight; :func:`collection_paused` holds collections off while an
episode runs (its objects are freed by reference counting; the few cycles wait for the next
collection, between episodes).
"""
from __future__ import annotations

import gc
import threading
from contextlib import contextmanager

__all__ = ["freeze_startup", "collection_paused"]

# pauses may overlap (the robots of a batch run their episodes in threads of their own): the
# first one in disables the collector, the last one out restores it
_lock = threading.Lock()
_depth = 0
_was_enabled = False


def freeze_startup() -> None:
    """Collect once, then freeze every surviving object (never scanned again)."""
    gc.collect()
    gc.freeze()


@contextmanager
def collection_paused(collect_after: bool = True):
    """No automatic collections inside the block; afterwards the collector is as it was, and
    with ``collect_after`` the garbage of the block is collected at once. Blocks may overlap
    (in several threads): the collector comes back when the last of them ends."""
    global _depth, _was_enabled
    with _lock:
        if _depth == 0:
            _was_enabled = gc.isenabled()
            gc.disable()
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            last = _depth == 0
            if last and _was_enabled:
                gc.enable()
        if last and collect_after:
            gc.collect()
