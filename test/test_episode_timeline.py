"""Episodes assembled by time (ballcup_ros.task.timeline) and the operator's reset
confirmation (ballcup_ros.ros.logic.operator): no ROS, analytic answers."""
from __future__ import annotations

import io
import os

import numpy as np
import pytest

from ballcup_ros.task.timeline import (
    Stream, StreamFault, assemble_record, check_monotonic, hold_previous, pose_rows, resample, stream_gaps)
from ballcup_ros.ros.logic.operator import OperatorAbsent, OperatorConfirmation
from ballcup_ros.task.reward import rim_reward

MS = 1_000_000
G = 9.81


def jittered_ticks(rng, first_ns, n, period_ns=2 * MS, jitter_ns=200_000):
    """A driver's stamps: its own clock (offset), a period with Gaussian jitter, monotonic."""
    t = first_ns + np.arange(n) * period_ns + rng.normal(0, jitter_ns, n).astype(np.int64)
    return np.maximum.accumulate(t + np.arange(n))      # strictly increasing


def test_samples_of_exactly_the_tick_stamps_are_used_bit_for_bit():
    rng = np.random.default_rng(0)
    ticks = np.arange(100) * 2 * MS + 10**12
    values = rng.normal(size=(100, 3)) * 1e3
    out = resample(Stream("ball", ticks, values), ticks)
    assert out.exact.all() and (out.age_ns == 0).all()
    assert out.values.tobytes() == values.tobytes()


def test_linear_motion_is_interpolated_exactly_between_mocap_samples():
    rng = np.random.default_rng(1)
    ticks = jittered_ticks(rng, 5 * 10**12, 1500)
    mocap = np.arange(ticks[0] - 20 * MS, ticks[-1] + 20 * MS, int(1e9 / 120))   # 120 Hz, own phase
    velocity = np.array([0.3, -1.2, 2.0])
    pos = lambda ns: (ns - ticks[0])[:, None] * 1e-9 * velocity   # noqa: E731
    out = resample(Stream("ball", mocap, pos(mocap)), ticks)
    np.testing.assert_allclose(out.values, pos(ticks), atol=1e-12)
    assert out.age_ns.max() <= int(1e9 / 240) + 1            # never further than half a period


def test_rim_crossing_of_a_falling_ball_on_the_interpolated_path_matches_the_analytic_time():
    rng = np.random.default_rng(2)
    first = 7 * 10**12
    ticks = jittered_ticks(rng, first, 600)                   # 1.2 s of a jittery 500 Hz driver
    z0 = 0.5                                                  # m above the rim plane, falling from rest
    mocap = first + 3 * MS + np.arange(0, 150) * int(1e9 / 120)
    tm = (mocap - first) * 1e-9
    ball = np.stack([np.zeros_like(tm), np.zeros_like(tm), z0 - 0.5 * G * tm ** 2], axis=1)
    path = resample(Stream("ball", mocap, ball), ticks).values
    n = ticks.size
    result = rim_reward((ticks - first) * 1e-9, path, np.zeros((n, 3)), np.tile([0.0, 0.0, 1.0], (n, 1)))
    assert result.crossed
    assert result.t_c == pytest.approx(np.sqrt(2 * z0 / G), abs=1e-4)   # linear interpolation: ~10 us
    assert result.miss_distance < 1e-6


def test_the_cup_axis_stays_a_unit_vector_where_interpolated():
    ticks = np.array([1, 3, 5]) * MS
    axes = np.array([[0, 0, 0, 1.0, 0, 0], [0, 0, 0, 0, 1.0, 0]])
    out = resample(Stream("cup", [0, 6 * MS], axes), ticks,
                   normalize=lambda rows: np.hstack([rows[:, :3], rows[:, 3:] / np.linalg.norm(rows[:, 3:], axis=1,
                                                                                          keepdims=True)]))
    np.testing.assert_allclose(np.linalg.norm(out.values[:, 3:], axis=1), 1.0)


def test_the_age_of_a_value_is_the_distance_to_the_nearer_sample():
    ticks = np.arange(0, 301) * 2 * MS                        # 0..600 ms
    mocap = np.concatenate([np.arange(0, 201, 5), np.arange(320, 601, 5)]) * MS   # a 120 ms hole
    out = resample(Stream("ball", mocap, np.zeros((mocap.size, 3))), ticks)
    assert out.age_ns.max() == 60 * MS
    stale = out.age_ns > 50 * MS                              # ticks 250..270 ms from both sides
    assert np.count_nonzero(stale) == 9                       # 252, 254, ..., 268 ms
    # before the first and after the last sample: the nearest one, its age the distance
    late = resample(Stream("ball", [100 * MS], np.ones((1, 3))), np.array([0, 100 * MS, 130 * MS]))
    assert list(late.age_ns) == [100 * MS, 0, 30 * MS]
    np.testing.assert_array_equal(late.values, np.ones((3, 3)))


def test_stamps_running_backwards_are_a_fault_late_samples_from_before_the_episode_are_not():
    ok = Stream("ball", [90, 95, 100, 105, 110], np.zeros((5, 1)))
    check_monotonic(ok, 100)
    late = Stream("ball", [100, 80, 105], np.zeros((3, 1)))      # 80: from before the episode
    with pytest.raises(StreamFault, match="ball stamps ran backwards"):
        check_monotonic(late, 100)                            # 100 -> 80 after the first tick
    check_monotonic(Stream("ball", [80, 100, 105], np.zeros((3, 1))), 100)
    check_monotonic(Stream("ball", [100, 100, 105], np.zeros((3, 1))), 100)   # a repeat is fine
    with pytest.raises(StreamFault, match="no ball samples"):
        resample(Stream("ball", [], np.zeros((0, 3))), np.array([1, 2]))


def test_window_sorts_and_keeps_the_last_arrival_of_a_repeated_stamp():
    s = Stream("ball", [5, 3, 3, 9, 1], [[50.0], [30.0], [31.0], [90.0], [10.0]]).window(2, 8)
    assert list(s.stamps) == [3, 5] and list(s.values[:, 0]) == [31.0, 50.0]
    with pytest.raises(ValueError, match="values must be"):
        Stream("ball", [1, 2], np.zeros((3, 1)))


def test_gaps_are_measured_in_time_per_stream():
    first, last = 0, 1000 * MS
    mocap = np.arange(first, last + 1, int(1e9 / 120))
    missing, longest, rate = stream_gaps(mocap, first, last)
    assert missing == 0 and longest == pytest.approx(1 / 120, abs=1e-4) and rate == pytest.approx(120, rel=1e-3)
    holed = mocap[(mocap < 400 * MS) | (mocap > 500 * MS)]
    missing, longest, _ = stream_gaps(holed, first, last)
    assert missing == 12 and longest == pytest.approx(0.1083, abs=1e-3)
    stopped = mocap[mocap < 700 * MS]                         # the mocap stops: the end counts
    missing, longest, _ = stream_gaps(stopped, first, last)
    assert longest == pytest.approx(0.3, abs=0.01) and missing >= 35
    js = np.arange(0, 501) * 2 * MS                           # the lockstep sim: dt known
    assert stream_gaps(js, 0, 1000 * MS, 2 * MS)[:2] == (0, 0.002)
    assert stream_gaps([], 0, 10 * MS, 2 * MS)[0] == 6


def test_references_are_held_from_the_latest_earlier_one():
    refs = Stream("ref", [10, 20], [[1.0], [2.0]])
    out = hold_previous(refs, np.array([5, 10, 15, 20, 30]))
    assert np.isnan(out[0, 0]) and list(out[1:, 0]) == [1.0, 1.0, 2.0, 2.0]


# -- a whole record ----------------------------------------------------------------------------
def _record(ticks, ball_stamps, cup_stamps=None, age_ms=50, since=None, cup_from_q=None):
    n = ticks.size
    q = np.tile(np.linspace(0, 1, 7), (n, 1))
    ball = Stream("ball", ball_stamps, pose_rows(np.stack([ball_stamps * 1e-9, 0 * ball_stamps, 0 * ball_stamps], 1)))
    cup = None if cup_stamps is None else Stream(
        "cup", cup_stamps, pose_rows(np.zeros((cup_stamps.size, 3)), np.tile([0, 0, 0, 1.0], (cup_stamps.size, 1))))
    refs = Stream("ref", ticks, q)
    return assemble_record(ticks, q, q, q, ball, cup, refs, int(ticks[0]), int(ticks[-1]), 2 * MS,
                           {"ball": age_ms * MS, "cup": age_ms * MS}, cup_from_q=cup_from_q, since_ns=since)


def test_the_record_does_not_depend_on_max_sample_age_which_only_counts():
    ticks = np.arange(100, 601, 2) * MS
    mocap = np.arange(80, 620, 8) * MS                          # 125 Hz, a sample 20 ms before the start
    short, long_ = _record(ticks, mocap, mocap, age_ms=10), _record(ticks, mocap, mocap, age_ms=50)
    assert short.ball_pos.tobytes() == long_.ball_pos.tobytes()
    np.testing.assert_allclose(short.ball_pos[:, 0], ticks * 1e-9, atol=1e-12)   # interpolated, not held
    assert short.info["stale_samples"] == {"ball": 0, "cup": 0}
    assert short.info["rates_hz"]["ball"] == pytest.approx(125, rel=0.01)
    assert short.info["gaps"] == {"joint_states": 0, "ball": 0, "cup": 0}


def test_poses_of_before_the_reset_are_not_used_and_a_stream_stopping_early_is_stale():
    ticks = np.arange(100, 601, 2) * MS
    mocap = np.concatenate([[10 * MS], np.arange(104, 500, 5) * MS])   # one sample from before the reset
    rec = _record(ticks, mocap, mocap, since=50 * MS)
    assert rec.ball_pos[0, 0] == pytest.approx(0.104)          # held from the first sample after the reset
    assert rec.info["stale_samples"]["ball"] == 26              # 550 <= t <= 600 ms: > 50 ms from 499 ms
    assert rec.info["longest_gap"]["ball"] == pytest.approx(0.101, abs=1e-3)


def test_a_driver_at_its_own_rate_misses_nothing_and_the_cup_may_come_from_kinematics():
    rng = np.random.default_rng(3)
    ticks = jittered_ticks(rng, 10**12, 400, period_ns=8 * MS)   # a 125 Hz driver
    rec = _record(ticks, ticks.copy(), None, cup_from_q=lambda q: (q[:, :3] * 0 + 1.0, np.tile([0, 0, 1.0], (len(q), 1))))
    assert rec.info["gaps"]["joint_states"] == 0 and rec.info["cup_source"] == "kinematics"
    assert rec.cup_pos.shape == (400, 3) and np.all(rec.cup_pos == 1.0)
    with pytest.raises(StreamFault, match="no cup poses"):
        _record(ticks, ticks.copy(), None)


# -- the operator ------------------------------------------------------------------------------
def test_each_line_on_stdin_confirms_one_reset_and_its_end_refuses():
    notes = []
    confirm = OperatorConfirmation(io.StringIO("\n\n"), log=notes.append)
    confirm()
    confirm()
    assert confirm.confirmed == 2 and notes == [OperatorConfirmation.PROMPT] * 2
    with pytest.raises(OperatorAbsent, match="unattended:=true"):
        confirm()


def test_a_closed_stdin_waits_and_assumes_a_still_ball_only_when_unattended():
    slept = []
    closed = io.StringIO("")
    closed.close()
    with pytest.raises(OperatorAbsent):
        OperatorConfirmation(closed, log=lambda _t: None)()
    confirm = OperatorConfirmation(closed, unattended=True, wait=1.5, log=lambda _t: None, sleep=slept.append)
    confirm()
    confirm()
    assert confirm.assumed == 2 and sum(slept) == pytest.approx(3.0)
    # unattended never asks, even where a line could be read
    never = OperatorConfirmation(io.StringIO("\n"), unattended=True, wait=0.0, log=lambda _t: None)
    never()
    assert never.confirmed == 0 and never.assumed == 1
    with pytest.raises(ValueError, match="wait"):
        OperatorConfirmation(wait=-1)


def test_a_pipe_confirms_and_a_stop_request_ends_the_wait():
    r, w = os.pipe()
    with os.fdopen(r) as reader, os.fdopen(w, "w") as writer:
        writer.write("\n")
        writer.flush()
        OperatorConfirmation(reader, log=lambda _t: None)()
        stop = OperatorConfirmation(reader, log=lambda _t: None, should_stop=lambda: True)
        with pytest.raises(KeyboardInterrupt):
            stop()                                            # nothing written: it would wait
