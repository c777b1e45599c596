"""The control graph over real ROS 2 topics: tracking, direct == ROS, separate processes,
bad input, and a different sim stand-in behind the same dmp and torque nodes."""
import mujoco
import numpy as np
import pytest

from ballcup_ros.task.episode import DirectRobot
from ballcup_ros.sim.simulator import BallCupSim

from _graph import SWING_S, ComposedGraph, dmp_file, graph  # noqa: F401 (fixtures)

pytestmark = pytest.mark.ros


def cup_reference(q_ref):
    """Rim-centre positions of reference postures, by MuJoCo kinematics."""
    sim = BallCupSim()
    m, d = sim.model, sim.data
    site = m.site("cup_rim").id
    out = np.empty((len(q_ref), 3))
    for i, q in enumerate(q_ref):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        out[i] = d.site_xpos[site]
    return out


def test_streamed_reference_is_tracked(graph, dmp_file):
    from ballcup_ros.motion.dmp import DMP
    rec = graph.robot.run(DMP.load(dmp_file).weights)
    assert rec.info["gaps"] == {"joint_states": 0, "ball": 0, "cup": 0}
    err = rec.q - rec.q_ref                # each state against the reference that answered it
    joint_rms = float(np.sqrt(np.mean(err ** 2)))
    cup_rms = float(np.sqrt(np.mean(np.sum((rec.cup_pos - cup_reference(rec.q_ref)) ** 2, axis=1))))
    assert joint_rms <= 0.01, joint_rms
    assert cup_rms <= 0.005, cup_rms
    assert np.ptp(rec.q_ref, axis=0).max() > 0.3          # it really moved


def test_direct_and_ros_give_the_same_ball_path(graph, dmp_file):
    from ballcup_ros.motion.dmp import DMP
    dmp = DMP.load(dmp_file)
    status0 = graph.status("/sim/status")
    ros = graph.robot.run(dmp.weights)
    direct = DirectRobot().run(dmp)
    assert len(ros) == len(direct)
    np.testing.assert_allclose(ros.ball_pos, direct.ball_pos, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ros.q, direct.q)
    assert np.abs(ros.t - direct.t).max() < 1e-12
    status = graph.status("/sim/status")
    steps = status["steps"] - status0["steps"]
    commands = status["commands"] - status0["commands"]
    assert steps == commands == len(direct) - 1


def test_stamps_and_clock_never_run_backwards(graph, dmp_file):
    from ballcup_ros.motion.dmp import DMP
    w = DMP.load(dmp_file).weights
    a = graph.robot.run(w)
    b = graph.robot.run(w)
    start_a = a.info["first_stamp_ns"]
    start_b = b.info["first_stamp_ns"]
    assert start_b > start_a + a.t[-1] * 1e9
    assert np.all(np.diff(a.t) > 0)


def test_weights_of_another_shape_are_rejected(graph):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    dmp = graph.node("dmp")
    before, seq = dmp.stats["rejected_weights"], dmp.weights_seq
    from ballcup_ros.ros.nodes._ros import qos
    pub = graph.client.create_publisher(Float64MultiArray, "/dmp/weights", qos("latched"))
    bad = Float64MultiArray(data=[0.0] * (7 * 30))
    bad.layout.dim = [MultiArrayDimension(label="joints", size=7, stride=210),
                      MultiArrayDimension(label="basis", size=30, stride=30)]
    pub.publish(bad)
    graph.spin(0.5)
    assert dmp.stats["rejected_weights"] == before + 1
    assert dmp.weights_seq == seq
    graph.client.destroy_publisher(pub)


def test_start_reply_names_the_weights(graph, dmp_file):
    from ballcup_ros.motion.dmp import DMP
    from ballcup_ros.ros.interfaces import weights_hash
    w = DMP.load(dmp_file).weights * 0.5
    rec = graph.robot.run(w)
    assert rec.info["start"]["weights_hash"] == weights_hash(w)
    assert rec.info["start"]["duration"] == SWING_S
    assert len(rec.info["start"]["start"]) == 7


# -- the three nodes as separate processes ------------------------------------------------------

def test_separate_processes_give_the_same_episode(spawn, ros_env, free_domain_id, dmp_file):
    from ballcup_ros.motion.dmp import DMP
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))   # apart from the module's graph
    children = [spawn.exe("sim", env=env), spawn.exe("torque", env=env),
                spawn.exe("dmp", "--ros-args", "-p", f"dmp_file:={dmp_file}", env=env)]
    for child in children:
        child.wait_for("ready", timeout=30, stream="stderr")
    client = ComposedGraph(factories=[], domain_id=free_domain_id)   # only the episode client
    try:
        client.robot.wait_for_robot(20)
        dmp = DMP.load(dmp_file)
        rec = client.robot.run(dmp.weights)
        direct = DirectRobot().run(dmp)
        np.testing.assert_allclose(rec.ball_pos, direct.ball_pos, rtol=0, atol=1e-9)
        status = client.status("/sim/status")
        assert status["steps"] == status["commands"] == len(direct) - 1
    finally:
        client.close()
    for child in children:
        assert child.stop() is not None      # exits on SIGINT within the grace period
        assert child.returncode == 0, child.output()


# -- bad input from a separate publisher ---------------------------------------------------------

def test_graph_survives_bad_commands_and_references(graph, dmp_file):
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from ballcup_ros.motion.dmp import DMP
    from ballcup_ros.ros.nodes._ros import qos

    ctx_node = graph.client
    commands = []
    sub = ctx_node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                       lambda m: commands.append(np.array(m.data)), qos("stream"))
    cmd_pub = ctx_node.create_publisher(Float64MultiArray, "/effort_controller/commands", qos("state"))
    ref_pub = ctx_node.create_publisher(JointTrajectory, "/dmp/reference", qos("state"))
    graph.spin(0.5)
    sim0, torque0 = graph.status("/sim/status"), graph.status("/torque/status")
    bad_commands = [[float("nan")] + [0.0] * 6, [float("inf")] * 7, [0.0] * 3, [0.0] * 9]
    for data in bad_commands:
        cmd_pub.publish(Float64MultiArray(data=data))
    stamp = graph.node("sim")._js.header.stamp
    for pos, vel, acc in (([float("nan")] * 7, [0.0] * 7, [0.0] * 7),
                          ([0.0] * 7, [float("inf")] * 7, [0.0] * 7),
                          ([0.0] * 5, [0.0] * 5, [0.0] * 5)):
        msg = JointTrajectory(points=[JointTrajectoryPoint(positions=pos, velocities=vel, accelerations=acc)])
        msg.header.stamp = stamp
        ref_pub.publish(msg)
    graph.spin(1.0)
    sim1, torque1 = graph.status("/sim/status"), graph.status("/torque/status")
    assert sim1["rejected"] - sim0["rejected"] == len(bad_commands)
    assert torque1["rejected_references"] - torque0["rejected_references"] == 3
    # the graph still runs a whole episode, and every torque it sent was finite
    rec = graph.robot.run(DMP.load(dmp_file).weights)
    assert rec.info["gaps"] == {"joint_states": 0, "ball": 0, "cup": 0}
    graph.spin(0.2)
    torque2 = graph.status("/torque/status")
    assert torque2["commands"] - torque1["commands"] == len(rec) - 1
    # the only non-finite commands on the topic are the two this test sent
    assert sum(1 for c in commands if c.shape == (7,) and not np.all(np.isfinite(c))) == 2
    assert np.all(np.isfinite(graph.node("sim").sim.data.qpos))
    for thing in (sub, cmd_pub, ref_pub):
        (ctx_node.destroy_subscription if thing is sub else ctx_node.destroy_publisher)(thing)


def test_a_dmp_node_without_joint_states_refuses_to_start_and_the_client_says_why(dmp_file):
    """A dmp node whose /joint_states subscription has matched no publisher yet (discovery can
    take seconds on a loaded host) refuses /dmp/start instead of starting a movement it cannot
    answer; the episode client asks again, resetting the sim (which publishes its state again),
    and names the cause when it never gets one."""
    from ballcup_ros.motion.dmp import DMP
    from ballcup_ros.ros.clients.dmp_episode_client import RobotError
    from ballcup_ros.ros.interfaces import NO_STATE_YET
    g = ComposedGraph(["-p", f"dmp:dmp_file:={dmp_file}", "-r", "dmp:/joint_states:=/unmatched/joint_states"])
    try:
        g.robot.wait_for_robot(15)
        reply = g.robot.call(g.robot.start_client)
        assert not reply.success and reply.message == NO_STATE_YET
        g.robot.no_state_wait = 1.0
        with pytest.raises(RobotError, match="the dmp node has had no /joint_states"):
            g.robot.run(DMP.load(dmp_file).weights)
        assert g.robot.faults["stateless_starts"] >= 3
        assert g.node("dmp").stats["motions"] == 0                 # nothing was started
    finally:
        g.close()
