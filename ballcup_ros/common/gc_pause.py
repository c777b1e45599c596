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
from contextlib import contextmanager

__all__ = ["freeze_startup", "collection_paused"]


def freeze_startup() -> None:
    """Collect once, then freeze every surviving object (never scanned again)."""
    gc.collect()
    gc.freeze()


@contextmanager
def collection_paused(collect_after: bool = True):
    """No automatic collections inside the block; afterwards the collector is as it was, and
    with ``collect_after`` the garbage of the block is collected at once."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
        if collect_after:
            gc.collect()
