"""The learner's recording: one raw subscription per stream, shared by the episode client and
the recorder; the bytes kept during the episode and written after it, in arrival order, under
the joint states' stamps as log times; nothing the client took is missing from the bag, and
messages holding NaN or inf are kept out of it."""
import math

import numpy as np
import pytest

from ballcup_ros.io.bag import BagReader, BagWriter
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.ros.interfaces import BALL_POSE, CUP_POSE, DMP_REFERENCE, JOINT_STATES, STREAMED

from _graph import ComposedGraph, dmp_file  # noqa: F401 (fixture)

pytestmark = pytest.mark.ros


class _Log:
    def __init__(self):
        self.warnings = []

    def warn(self, text):
        self.warnings.append(text)


@pytest.fixture(scope="module")
def recorded(dmp_file, tmp_path_factory):
    """A composed graph whose client records as the learner does; one episode run, then a NaN
    ball pose published between episodes; the bag closed. Yields (graph, record, bag path,
    recorder, messages the client's joint-state subscription took)."""
    from geometry_msgs.msg import PoseStamped

    from ballcup_ros.ros.learner_support import drain, start_recording, take_episode_tail
    from ballcup_ros.ros.nodes._ros import qos
    g = ComposedGraph(["-p", f"dmp:dmp_file:={dmp_file}"])
    try:
        g.robot.wait_for_robot(15)
        path = tmp_path_factory.mktemp("recording") / "episodes"
        writer, log = BagWriter(path), _Log()
        recorder = start_recording(g.robot, writer, 10.0, log)
        # taken before and not yet let go: written at the first flush too
        before = g.robot._js_arrived - len(g.robot._raw["js"])
        rec = g.robot.run(DMP.load(dmp_file).weights)
        take_episode_tail(g.executor, g.robot)
        pub = g.client.create_publisher(PoseStamped, BALL_POSE, qos("state"))
        bad = PoseStamped()
        bad.pose.position.x = float("nan")
        pub.publish(bad)
        g.spin(0.3)
        taken = g.robot._js_arrived - before
        drain(g.executor, g.robot)
        writer.close()
        yield g, rec, path, recorder, taken, log
    finally:
        g.close()


def test_each_stream_is_subscribed_once_by_the_recording_client(recorded):
    """(/dmp/done, once per episode, is the client's typed subscription and the recorder's.)"""
    g, _, _, recorder, *_ = recorded
    assert set(g.robot.stream_subscriptions) == {JOINT_STATES, BALL_POSE, CUP_POSE, DMP_REFERENCE}
    for topic in STREAMED:
        subs = [i for i in g.client.get_subscriptions_info_by_topic(topic) if i.node_name == "episode_client"]
        assert len(subs) == 1, (topic, len(subs))


def test_the_bag_holds_every_message_the_client_took_under_its_stamp(recorded):
    g, rec, path, recorder, taken, log = recorded
    assert not log.warnings
    bag = BagReader(path)
    states = list(bag.messages(JOINT_STATES))
    assert len(states) == taken == recorder.counts[JOINT_STATES]
    # the log time of a joint state is its own stamp (the latest state at its arrival)
    for m in states:
        s = m.message.header.stamp
        assert m.log_time_ns == s.sec * 1_000_000_000 + s.nanosec
    # the episode's rows are in the bag, bit for bit
    first, last = rec.info["first_stamp_ns"], rec.info["last_stamp_ns"]
    in_episode = [m for m in states if first <= m.log_time_ns <= last]
    np.testing.assert_array_equal(np.array([m.message.position for m in in_episode]), rec.q)
    # every stream recorded, and written in arrival order: log times never run backwards in the file
    for topic in (BALL_POSE, CUP_POSE, DMP_REFERENCE, "/effort_controller/commands"):
        assert recorder.counts[topic] > len(rec) // 2, topic
    times = [m.log_time_ns for m in bag.raw_messages(STREAMED)]
    assert times == sorted(times)


def test_a_nonfinite_message_is_kept_out_of_the_bag_and_counted(recorded):
    g, rec, path, recorder, *_ = recorded
    assert recorder.dropped == {BALL_POSE: 1}
    bag = BagReader(path)
    balls = list(bag.messages(BALL_POSE))
    assert len(balls) == recorder.counts[BALL_POSE]
    assert all(math.isfinite(m.message.pose.position.x) for m in balls)


def test_an_aborted_try_is_written_to_the_bag(dmp_file, tmp_path):
    """A try the dmp node aborts half-way still leaves its messages in the bag, written when the
    client lets them go; the next episode's follow."""
    from ballcup_ros.ros.clients.dmp_episode_client import RobotError
    from ballcup_ros.ros.learner_support import drain, start_recording
    g = ComposedGraph(["-p", f"dmp:dmp_file:={dmp_file}"])
    try:
        g.robot.wait_for_robot(15)
        writer = BagWriter(tmp_path / "episodes")
        recorder = start_recording(g.robot, writer, 10.0, _Log())
        dmp_node = g.node("dmp")

        def abort_half_way():
            if dmp_node.player.active and dmp_node.stats["references"] > 500:
                dmp_node._abort("stopped by the test")
                timer.cancel()
        timer = g.client.create_timer(0.01, abort_half_way)
        weights = DMP.load(dmp_file).weights
        with pytest.raises(RobotError, match="stopped by the test"):
            g.robot.run(weights)
        written = recorder.counts[JOINT_STATES]
        assert written > 500                            # the try's states, in the bag already
        assert not g.robot._raw["js"]                   # and let go
        rec = g.robot.run(weights)
        drain(g.executor, g.robot)
        writer.close()
        stamps = [m.log_time_ns for m in BagReader(tmp_path / "episodes").raw_messages(JOINT_STATES)]
        assert len(stamps) == recorder.counts[JOINT_STATES] > written + len(rec) - 1
        assert rec.info["first_stamp_ns"] in stamps
    finally:
        g.close()


def test_a_driver_streaming_unusable_states_is_as_silent_as_one_streaming_none():
    """The client's silence watch counts taken joint states without decoding them, but looks at
    the newest one: a stream of states naming other joints ends a movement's wait as RobotLost
    (data_timeout 0.5 s), a stream of good ones does not."""
    import time

    from sensor_msgs.msg import JointState

    from ballcup_ros.ros.clients.dmp_episode_client import RobotLost
    from ballcup_ros.ros.interfaces import JOINT_STATES
    from ballcup_ros.ros.nodes._ros import qos
    g = ComposedGraph(factories=[])
    try:
        driver = g.rclpy.create_node("other_driver", context=g.ctx)
        g.executor.add_node(driver)
        pub = driver.create_publisher(JointState, JOINT_STATES, qos("state"))
        good = JointState(name=list(g.robot.joint_names), position=[0.0] * 7, velocity=[0.0] * 7)
        bad = JointState(name=[f"joint_{c}" for c in "abcdefg"], position=[0.0] * 7, velocity=[0.0] * 7)
        robot = g.robot
        for msg, lost in ((good, False), (bad, True)):
            timer = driver.create_timer(0.01, lambda m=msg: pub.publish(m))
            robot.js_silence.arm()
            robot._watching = True              # as during a movement
            try:
                if lost:
                    with pytest.raises(RobotLost):
                        robot.spin_until(lambda: False, 3.0, "the test")
                else:
                    until = time.monotonic() + 1.5
                    robot.spin_until(lambda: time.monotonic() > until, 3.0, "the test")
            finally:
                robot._watching = False
                driver.destroy_timer(timer)
        assert robot.faults["robot_lost"] == 1
        g.executor.remove_node(driver)
        driver.destroy_node()
    finally:
        g.close()
