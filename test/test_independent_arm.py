"""Checks of test/independent_arm.py, the stand-in for a real arm driver and mocap system:
that it shares no code with the project, and that it offers the streams and the physics a
real set-up would (rates, joint order, its own clock, best-effort mocap, brakes, gravity)."""
from __future__ import annotations

import ast
import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from _realtime import skip_unless_real_time

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

HERE = Path(__file__).resolve().parent
SCRIPT = HERE / "independent_arm.py"
URDF = HERE.parent / "ballcup_ros" / "urdf" / "wam7.urdf"
JOINTS = [f"wam_j{i}" for i in range(1, 8)]
START = np.array([0.0, 0.4, 0.0, 1.2, 0.0, 0.0, 0.0])   # the driver's parked posture (its default)
ALLOWED = {"rclpy", "sensor_msgs", "geometry_msgs", "std_msgs", "rosgraph_msgs", "numpy",
           "pinocchio"}


def test_imports_nothing_of_the_project():
    tree = ast.parse(SCRIPT.read_text())
    modules = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "relative import"
            modules.append(node.module)
        elif isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) \
                in ("__import__", "import_module"):
            pytest.fail("dynamic import in independent_arm.py")
    tops = {m.split(".")[0] for m in modules}
    assert "ballcup_ros" not in tops
    assert tops <= ALLOWED | set(sys.stdlib_module_names), tops - ALLOWED
    local = {p.stem for p in HERE.glob("*.py")}
    assert not tops & local, tops & local            # nothing from test/
    assert ".yaml" not in SCRIPT.read_text() and "config" not in tops


class Listener:
    """An rclpy node of the test process, spun by a background thread."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy, self.ctx = rclpy, Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("independent_arm_check", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except (ExternalShutdownException, Exception):   # shut down under us at the end
            pass

    def record(self, msg_type, topic, best_effort=False, depth=100):
        """A list that fills with (receipt time.time(), message) of ``topic``."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        got = []
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                         else ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(msg_type, topic, lambda m: got.append((time.time(), m)), qos)
        return got

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)
        self.thread.join(2.0)


@pytest.fixture
def listener():
    lis = Listener()
    yield lis
    lis.close()


def start_arm(spawn, *args):
    child = spawn([sys.executable, str(SCRIPT), "--urdf", str(URDF), *args], name="independent_arm")
    child.wait_for(r"arm_driver ready", timeout=20, stream="stderr")
    return child


def wait_until(predicate, timeout, what, child):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"no {what} after {timeout} s\n{child.output()}")
        time.sleep(0.02)


def stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def stamp_ns(msg) -> int:
    """Exact, for order: a late tick's catch-up stamps may be 1 ns apart, equal as float seconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def by_name(msg, field="position"):
    return dict(zip(msg.name, getattr(msg, field)))


def test_joint_states_come_at_rate_in_reversed_order_on_the_drivers_clock(spawn, listener, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    states = listener.record(JointState, "/joint_states")
    cups = listener.record(PoseStamped, "/cup/pose", best_effort=True)
    child = start_arm(spawn, "--stats-file", str(tmp_path / "stats.json"))
    wait_until(lambda: len(states) > 10, 15, "/joint_states", child)
    n0 = len(states)
    time.sleep(2.0)
    got = list(states)                          # a snapshot: the spinning thread appends
    window = got[n0:]
    assert len(window) > 0.1 * 500 * 2.0, len(window)
    msgs = [m for _, m in got]
    assert all(list(m.name) == JOINTS[::-1] for m in msgs)
    assert np.all(np.diff([stamp_ns(m) for m in msgs]) > 0)
    stamps = np.array([stamp(m) for m in msgs])
    offset = np.median(stamps - np.array([t for t, _ in got]))
    assert abs(offset - 1000.0) < 5.0, offset     # the driver's clock; a listener that lags adds to it
    assert len(cups) > 20                       # the cup is tracked by default
    assert child.stop() == 0, child.output()
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["ticks"] >= len(window) and stats["commands"] == 0
    assert stats["published_states"] >= len(msgs) and stats["mocap_samples"] > 0
    skip_unless_real_time(stats["missed_deadlines"] / max(1, stats["ticks"]), "the state rate",
                          "the 500 Hz arm stand-in")
    assert len(window) > 0.5 * 500 * 2.0, len(window)
    assert abs(offset - 1000.0) < 0.5, offset


def test_ball_pose_is_best_effort_at_mocap_rate_and_no_cup(spawn, listener):
    from geometry_msgs.msg import PoseStamped
    balls = listener.record(PoseStamped, "/ball/pose", best_effort=True)
    cups = listener.record(PoseStamped, "/cup/pose", best_effort=True)
    child = start_arm(spawn, "--no-cup")
    wait_until(lambda: len(balls) > 5, 15, "/ball/pose", child)
    n0 = len(balls)
    time.sleep(2.0)
    got = list(balls)
    assert len(got) - n0 > 0.5 * 120 * 2.0, len(got) - n0
    assert np.all(np.diff([stamp_ns(m) for _, m in got]) > 0)
    assert all(m.header.frame_id == "world" for _, m in got)
    assert cups == [] and listener.node.count_publishers("/cup/pose") == 0
    # the ball is not reachable with a reliable subscription (the publisher is best effort)
    assert listener.node.get_publishers_info_by_topic("/ball/pose")[0].qos_profile.reliability.name \
        == "BEST_EFFORT"
    assert child.stop() == 0, child.output()


def test_brakes_hold_gravity_compensation_holds_zero_torque_falls(spawn, listener, tmp_path):
    import pinocchio as pin
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    model = pin.buildModelFromUrdf(str(URDF))
    g = pin.computeGeneralizedGravity(model, model.createData(), START)
    assert np.all(np.abs(g) < model.effortLimit)         # not clipped by the driver
    states = listener.record(JointState, "/joint_states", depth=10)
    pub = listener.node.create_publisher(Float64MultiArray, "/effort_controller/commands",
                                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    child = start_arm(spawn, "--stats-file", str(tmp_path / "stats.json"))
    wait_until(lambda: len(states) > 10 and pub.get_subscription_count() > 0, 15,
               "/joint_states and a matched command subscription", child)

    def q_now(field="position"):
        m = by_name(states[-1][1], field)
        return np.array([m[j] for j in JOINTS])

    time.sleep(0.5)                                       # no command: brakes hold the start
    np.testing.assert_allclose(q_now(), START, atol=1e-12)
    assert np.all(q_now("velocity") == 0)

    pub.publish(Float64MultiArray(data=[0.0] * 3))        # wrong length: refused, still braked
    pub.publish(Float64MultiArray(data=g.tolist()))
    t_end, worst = time.monotonic() + 1.0, 0.0
    while time.monotonic() < t_end:
        worst = max(worst, float(np.abs(q_now() - START).max()))
        time.sleep(0.01)
    assert worst < 0.05, worst
    np.testing.assert_allclose(q_now("effort"), g, atol=1e-9)   # effort = applied torques

    pub.publish(Float64MultiArray(data=[0.0] * 7))        # motors off: the arm falls
    t_end, moved = time.monotonic() + 1.5, 0.0
    while time.monotonic() < t_end and moved <= 0.05:
        moved = float(np.abs(q_now() - START).max())
        time.sleep(0.01)
    assert moved > 0.05, moved

    child.send_signal(signal.SIGTERM)                     # SIGTERM ends it cleanly, too
    assert child.wait(5.0) == 0, child.output()
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["commands"] == 2 and stats["rejected_commands"] == 1, stats
