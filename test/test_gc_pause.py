"""The garbage collector kept out of the control loop (ballcup_ros.common.gc_pause)."""
import gc

import pytest

from ballcup_ros.common.gc_pause import collection_paused, freeze_startup


def test_collections_are_paused_inside_and_restored_after_even_on_an_error():
    assert gc.isenabled()
    with collection_paused():
        assert not gc.isenabled()
    assert gc.isenabled()
    with pytest.raises(RuntimeError):
        with collection_paused():
            raise RuntimeError("an aborted episode")
    assert gc.isenabled()
    gc.disable()
    try:
        with collection_paused():
            pass
        assert not gc.isenabled()                    # left as it was
    finally:
        gc.enable()


def test_garbage_of_the_block_is_collected_after_it():
    class Node:
        pass
    with collection_paused():
        a, b = Node(), Node()
        a.other, b.other = b, a                      # a cycle: only the collector frees it
        del a, b
        assert any(type(o) is Node for o in gc.get_objects())
    assert not any(type(o) is Node for o in gc.get_objects())


def test_freeze_moves_the_start_up_objects_out_of_the_collectors_sight():
    try:
        freeze_startup()
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()


def test_overlapping_pauses_keep_the_collector_off_until_the_last_one_ends():
    first, second = collection_paused(), collection_paused()
    first.__enter__()
    second.__enter__()
    first.__exit__(None, None, None)                 # another thread's episode still runs
    assert not gc.isenabled()
    second.__exit__(None, None, None)
    assert gc.isenabled()
