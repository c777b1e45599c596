"""The nodes' logic without ROS: the dmp node's motion player and the torque node's stamp join,
driven with plain numbers."""
import numpy as np
import pytest

from ballcup_ros.ros.logic.motion_player import MotionPlayer
from ballcup_ros.ros.logic.stamp_join import StampJoin

DT_NS = 2_000_000


def trajectory(n=5, joints=3):
    t = np.arange(n) * 0.002
    q = np.outer(np.arange(n), np.ones(joints)).astype(float)
    return t, q, q + 100, q + 200


def test_each_state_gets_the_sample_at_its_stamp_then_the_hold_then_done():
    player = MotionPlayer(0.002, settle_ticks=2)
    player.begin("movement", trajectory(), weights_seq=4, weights_hash="abc")
    t0 = 10 * DT_NS
    got = [player.answer(t0 + k * DT_NS) for k in range(7)]
    assert [s.q[0] for s in got[:5]] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert got[5].q == [4.0] * 3 and got[5].qd == [0.0] * 3 and got[6].qdd == [0.0] * 3
    assert got[3].elapsed == pytest.approx(0.006)
    assert not player.active
    assert player.done == {"kind": "movement", "motion_id": 1, "weights_seq": 4, "weights_hash": "abc",
                           "ticks": 7, "first_stamp_ns": t0, "last_stamp_ns": t0 + 6 * DT_NS}


def test_a_lost_state_skips_its_sample_and_a_repeated_one_gets_no_answer():
    player = MotionPlayer(0.002, settle_ticks=0)
    player.begin("goto_start", trajectory())
    assert player.answer(0).q[0] == 0.0
    assert player.answer(2 * DT_NS).q[0] == 2.0          # the state at 1 dt was lost
    assert player.answer(2 * DT_NS) is None               # repeated
    assert player.answer(DT_NS) is None                   # reordered: answered already
    assert player.active and player.done is None


def test_stamps_running_backwards_and_aborts():
    player = MotionPlayer(0.002, settle_ticks=0)
    assert not player.ran_backwards(5, 10)                # no motion
    player.begin("movement", trajectory())
    assert not player.ran_backwards(5, 10)                # not yet answered
    player.answer(100)
    assert player.ran_backwards(50, 100) and not player.ran_backwards(102, 100)
    record = player.abort("stopped")
    assert record["aborted"] == "stopped" and record["ticks"] == 1 and record["last_stamp_ns"] == 100
    assert not player.active and player.answer(200) is None


def test_motion_ids_count_up():
    player = MotionPlayer(0.002, settle_ticks=0)
    assert player.begin("goto_start", trajectory()).motion_id == 1
    player.abort("x")
    assert player.begin("movement", trajectory()).motion_id == 2


def test_the_join_pairs_equal_stamps_in_either_order():
    join = StampJoin(depth=3)
    assert join.add_state(1, "s1") is None
    assert join.add_reference(1, "r1") == ("s1", 0)       # state first
    assert join.add_reference(2, "r2") == (None, 0)       # reference first: it waits
    assert join.add_state(2, "s2") == "r2"
    assert join.add_state(2, "s2 again") is None          # answered once


def test_the_join_drops_references_whose_state_never_comes():
    join = StampJoin(depth=2)
    results = [join.add_reference(s, f"r{s}") for s in (10, 11, 12, 13)]
    assert [d for _, d in results] == [0, 0, 1, 1] and join.dropped == 2
    assert join.add_state(10, "late") is None             # its reference was dropped
    assert join.add_state(13, "s13") == "r13"


def test_the_sim_clock_goes_on_across_resets_and_idle_ticks():
    from ballcup_ros.ros.logic.sim_bookkeeping import SimClock
    clock = SimClock(0.002)
    assert clock.now_ns(0) == 0 and clock.now_ns(10) == 20_000_000
    start = clock.reset(10)                       # after 10 steps: one period later
    assert start == 22_000_000 and clock.now_ns(0) == start
    clock.idle()
    assert clock.now_ns(0) == start + 2_000_000
    assert clock.reset(0) > start                 # never backwards, even without a step


def test_the_command_hold_brakes_until_a_valid_command_then_keeps_the_last_valid_one():
    from ballcup_ros.ros.logic.sim_bookkeeping import CommandHold
    hold = CommandHold(3)
    assert hold.receive([1.0, 2.0]) == (None, "expected 3 torques, got 2")     # braked
    assert hold.tick() == (None, False)
    tau, fault = hold.receive([1.0, 2.0, 3.0])
    assert fault is None and tau.tolist() == [1.0, 2.0, 3.0]
    tau, fault = hold.receive([float("nan"), 0.0, 0.0])
    assert fault.startswith("non-finite") and tau.tolist() == [1.0, 2.0, 3.0]   # the last valid one
    assert hold.tick()[1] is False and hold.tick()[1] is True                  # fresh, then late
    hold.reset()
    assert hold.tick() == (None, False)


# -- the dmp node's perception for a coupled movement ---------------------------------------------

def test_perception_same_stamp_waits_for_both_poses_of_the_stamp():
    from ballcup_ros.ros.logic.perception_join import PerceptionJoin
    join = PerceptionJoin("same_stamp")
    join.ball.add(100, (1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0))
    assert join.lookup(100) is None                         # the cup of that stamp is not here yet
    join.cup.add(98, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    assert join.lookup(100) is None                         # another stamp's cup is not used
    join.cup.add(100, (0.5, 0.5, 0.5, 0.0, 1.0, 0.0, 0.0))
    ball, cup, quat, stamps = join.lookup(100)
    assert stamps == (100, 100)
    assert ball.tolist() == [1.0, 2.0, 3.0] and cup.tolist() == [0.5, 0.5, 0.5] and quat.tolist() == [0, 1, 0, 0]


def test_perception_latest_takes_the_newest_sample_before_the_state_and_names_an_old_one():
    from ballcup_ros.ros.logic.perception_join import PerceptionJoin
    join = PerceptionJoin("latest", max_age=0.01)
    assert "no /ball/pose" in join.too_old(1_000_000_000)
    for stamp in (990_000_000, 995_000_000, 1_004_000_000):        # mocap at its own rate, one ahead
        join.ball.add(stamp, (stamp / 1e9, 0, 0, 1, 0, 0, 0))
        join.cup.add(stamp, (0, 0, 0, 1, 0, 0, 0))
    ball, _, _, stamps = join.lookup(1_000_000_000)
    assert ball[0] == 0.995 and stamps == (995_000_000, 995_000_000)     # not the later sample
    assert join.too_old(1_000_000_000) is None
    assert "older than the joint state" in join.too_old(1_020_000_000)
    with pytest.raises(ValueError, match="sync"):
        PerceptionJoin("nearest")


def test_a_coupled_motion_is_sampled_from_its_source_and_lost_states_step_it():
    class CountingSource:
        def __init__(self):
            self.k, self.seen = 0, []

        def tick(self, obs):
            self.seen.append(obs)
            self.k += 1
            return np.full(7, float(self.k)), np.zeros(7), np.zeros(7)

        def info(self):
            return {"coupling": {"active": True}}
    player = MotionPlayer(0.002, settle_ticks=0)
    source = CountingSource()
    player.begin("movement", trajectory(), source=source)
    assert player.wants_observation
    assert player.answer(1_000_000, "o0").q[0] == 1.0
    assert player.answer(1_000_000 + 3 * 2_000_000, "o3").q[0] == 4.0     # two states lost: stepped too
    assert source.seen == ["o0", None, None, "o3"]
    assert player.answer(1_000_000 + 2_000_000, "late") is None          # already answered
    # a state past the end (the last ones lost, or a slow driver) answers the final tick and ends it
    last = player.answer(1_000_000 + 9 * 2_000_000, "o9")
    assert last.q[0] == 5.0 and source.k == 5 and not player.active and player.done["ticks"] == 5
