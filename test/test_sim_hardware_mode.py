"""The sim node's hardware mode: jittered, strictly increasing stamps on the node's clock, motion
capture at its own rate, late and lossy, best effort. The timing logic without ROS
(:mod:`ballcup_ros.ros.logic.hardware_timing`), the parameters, and one run of the node."""
import json
import time

import numpy as np
import pytest

from _graph import ComposedGraph
from ballcup_ros.common.params import ParameterError
from ballcup_ros.ros.logic.hardware_timing import HardwareTiming, JitteredStamps, LatencyQueue
from ballcup_ros.sim.config import load_sim_config

DT_NS = 2_000_000


# -- stamps ---------------------------------------------------------------------------------------

def test_stamps_are_the_clock_plus_jitter_of_the_given_std():
    stamps = JitteredStamps(0.0002, np.random.default_rng(0))
    now = 10**12 + np.arange(5000) * DT_NS
    got = np.array([stamps(int(t)) for t in now])
    jitter = (got - now) * 1e-9
    assert np.std(jitter) == pytest.approx(0.0002, rel=0.05)
    assert abs(np.mean(jitter)) < 2e-5
    assert np.all(np.diff(got) > 0) and stamps.bumped == 0
    assert np.mean(got % DT_NS == 0) < 0.01                 # off the 2 ms grid


def test_stamps_stay_strictly_increasing_when_the_jitter_would_reorder_them():
    stamps = JitteredStamps(0.001, np.random.default_rng(1))
    now = 10**12 + np.arange(2000) * 1000                  # 1 us apart, jitter 1 ms
    got = np.array([stamps(int(t)) for t in now])
    assert np.all(np.diff(got) > 0)
    assert stamps.bumped > 100                               # many were previous + 1 ns
    assert np.any(np.diff(got) == 1)
    back = stamps(0)                                         # the clock ran backwards
    assert back == got[-1] + 1


def test_no_jitter_gives_the_clock_itself_and_never_a_negative_stamp():
    stamps = JitteredStamps(0.0, np.random.default_rng(0))
    assert [stamps(t) for t in (5, 9, 9, 20)] == [5, 9, 10, 20]
    assert JitteredStamps(0.001, np.random.default_rng(0))(0) >= 0
    with pytest.raises(ValueError):
        JitteredStamps(-1e-4, np.random.default_rng(0))


# -- the latency queue ---------------------------------------------------------------------------

def test_the_latency_queue_releases_samples_when_due_and_in_order():
    queue = LatencyQueue(0.003)
    for k in range(5):
        assert queue.push(k * 5_000_000, k) == k * 5_000_000 + 3_000_000
    assert queue.pop_due(2_999_999) == []
    assert queue.pop_due(3_000_000) == [0]
    assert queue.next_due_ns() == 8_000_000
    assert queue.pop_due(14_000_000) == [1, 2]               # two were due by then, oldest first
    assert len(queue) == 2
    assert queue.pop_due(10**12) == [3, 4] and len(queue) == 0 and queue.next_due_ns() is None


def test_the_latency_queue_keeps_capture_order_and_is_bounded():
    queue = LatencyQueue(0.0, maxlen=3)
    queue.push(10, "a")
    queue.push(5, "b")                                       # the clock ran backwards
    assert queue.pop_due(7) == []                            # b waits behind a
    assert queue.pop_due(10) == ["a", "b"]
    for k in range(5):
        queue.push(k, k)
    assert queue.overflowed == 2 and queue.pop_due(100) == [2, 3, 4]


# -- loss, and the whole timing ------------------------------------------------------------------

def test_loss_fractions_are_as_set():
    hw = HardwareTiming(stamp_jitter=0.0, mocap_latency=0.0, mocap_loss=0.1, state_loss=0.2, seed=1)
    published = [hw.joint_state(k * DT_NS)[1] for k in range(10000)]
    assert 1 - np.mean(published) == pytest.approx(0.2, abs=0.02)
    released = []
    for k in range(10000):
        hw.capture(k * 5_000_000, {"ball": k, "cup": -k})
        released += hw.due(k * 5_000_000)
    lost = hw.counts["mocap_lost"] / hw.counts["mocap_samples"]
    assert hw.counts["mocap_samples"] == 20000 and lost == pytest.approx(0.1, abs=0.01)
    assert len(released) == 20000 - hw.counts["mocap_lost"] == hw.counts["mocap_released"]
    assert {body for body, _, _ in released} == {"ball", "cup"}


def test_the_state_at_a_reset_is_never_lost():
    hw = HardwareTiming(state_loss=0.5, seed=0)
    assert all(hw.joint_state(k * DT_NS, keep=True)[1] for k in range(200))
    assert hw.counts["states_lost"] == 0


def test_a_capture_shares_one_stamp_and_is_released_a_latency_later():
    hw = HardwareTiming(stamp_jitter=0.0002, mocap_latency=0.003, mocap_loss=0.0, seed=0)
    stamp = hw.capture(10**9, {"ball": "b0", "cup": "c0"})
    assert abs(stamp - 10**9) < 2_000_000
    assert hw.due(10**9 + 2_999_999) == []
    assert hw.due(10**9 + 3_000_000) == [("ball", stamp, "b0"), ("cup", stamp, "c0")]


def run_timing(seed, extra_captures=0):
    hw = HardwareTiming(stamp_jitter=0.0002, mocap_latency=0.003, mocap_loss=0.3, state_loss=0.3,
                        seed=seed)
    for k in range(extra_captures):
        hw.capture(k, {"ball": k})
    states = [hw.joint_state(10**9 + k * DT_NS) for k in range(300)]
    for k in range(100):
        hw.capture(2 * 10**9 + k * 5_000_000, {"ball": k, "cup": k})
    return states, hw.due(10**15)


def test_timing_is_deterministic_under_a_seed_and_each_stream_is_its_own():
    states, mocap = run_timing(7)
    assert run_timing(7) == (states, mocap)
    other_states, other_mocap = run_timing(8)
    assert other_states != states and other_mocap != mocap
    # the joint states' draws do not depend on how many motion capture samples were taken
    assert run_timing(7, extra_captures=50)[0] == states


# -- parameters -------------------------------------------------------------------------------------

def test_hardware_parameters_are_validated():
    cfg = load_sim_config({"mode": "hardware"})
    assert cfg["mode"] == "hardware"
    assert cfg["hardware"] == {"stamp_jitter": 0.0002, "mocap_rate": 200.0, "mocap_latency": 0.003,
                               "mocap_loss": 0.01, "state_loss": 0.0}
    for name, value in (("hardware.mocap_loss", 0.6), ("hardware.state_loss", -0.1),
                        ("hardware.mocap_rate", 0.0), ("hardware.stamp_jitter", 0.1),
                        ("hardware.mocap_latency", 1.0), ("mode", "hard")):
        with pytest.raises(ParameterError, match=name.replace(".", r"\.")):
            load_sim_config({name: value})


# -- the node ---------------------------------------------------------------------------------------

def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.realtime
@pytest.mark.ros
def test_the_sim_node_in_hardware_mode(free_domain_id):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from ballcup_ros.ros.nodes import sim_node
    from ballcup_ros.ros.nodes._ros import qos

    g = ComposedGraph(["-p", "sim:mode:=hardware"], factories=[sim_node.make_node],
                      domain_id=free_domain_id)
    try:
        sim = g.node("sim")
        assert sim.ball_pub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert sim.js_pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        js, ball, cup = [], [], []
        g.client.create_subscription(JointState, "/joint_states", lambda m: js.append(stamp_ns(m)),
                                     qos("stream"))
        g.client.create_subscription(PoseStamped, "/ball/pose", lambda m: ball.append(stamp_ns(m)),
                                     qos("sensor"))
        g.client.create_subscription(PoseStamped, "/cup/pose", lambda m: cup.append(stamp_ns(m)),
                                     qos("sensor"))
        g.spin(1.0)                                      # discovery
        assert js and ball, "no /joint_states or /ball/pose within 1 s"
        js.clear(), ball.clear(), cup.clear()
        t0 = time.monotonic()
        g.spin(2.0)
        elapsed = time.monotonic() - t0

        stamps = np.array(js)
        assert len(stamps) > 0.3 * 500 * elapsed
        assert np.all(np.diff(stamps) > 0)                       # strictly increasing
        assert np.mean(stamps % DT_NS == 0) < 0.1                # jittered: not on a 2 ms grid
        assert np.std(np.diff(stamps)) > 1e4                     # > 10 us spread of the periods
        assert 0.3 * 200 * elapsed <= len(ball) <= 1.5 * 200 * elapsed, len(ball) / elapsed
        assert 0.3 * 200 * elapsed <= len(cup) <= 1.5 * 200 * elapsed, len(cup) / elapsed
        assert not set(ball) & set(js)                           # a clock of their own
        now = g.client.get_clock().now().nanoseconds
        assert abs(stamps[-1] - now) < 1e9                       # on the node's clock (ROS time)

        reset = g.client.create_client(Trigger, "/sim/reset")
        assert reset.wait_for_service(timeout_sec=5.0)
        future = reset.call_async(Trigger.Request())
        g.executor.spin_until_future_complete(future, timeout_sec=5.0)
        reply = json.loads(future.result().message)
        start = reply["episode_start_ns"]
        assert abs(start - g.client.get_clock().now().nanoseconds) < 1e9
        g.spin(0.2)
        assert start in js                                       # the state published at the reset
        assert np.all(np.diff(js) > 0)
        status = g.status("/sim/status")
        assert status["resets"] == 1 and status["hardware"]["mocap_captures"] > 0
    finally:
        g.close()
