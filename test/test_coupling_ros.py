"""A perceptually coupled DMP over topics: the dmp node closes the loop over /ball/pose and
/cup/pose (same stamp in lockstep), bit for bit the direct path; the policy's layout on
/dmp/weights round-trips; a coupled start without its expected perception is refused."""
import numpy as np
import pytest

from ballcup_ros.learning.loop import initial_coupled_policy
from ballcup_ros.motion.coupling import CouplingGains
from ballcup_ros.task.coupled import N_FEATURES, CoupledPolicy, policy_rows
from ballcup_ros.task.episode import DirectRobot, default_dmp

from _graph import ComposedGraph

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def coupled():
    """The shipped DMP coupled with gains large enough to move the arm by centimetres, and the
    ball expected 1 cm off where the nominal sim puts it (else the error is 0 on the nominal sim
    and so is the coupling)."""
    policy = initial_coupled_policy(default_dmp())
    rng = np.random.default_rng(4)
    policy.gains.gains = rng.normal(0.0, 300.0, policy.gains.shape)
    policy.expected[:, 0] += 0.01
    return policy


@pytest.fixture(scope="module")
def shipped_graph():
    g = ComposedGraph(["-p", "dmp:catch.mode:=none"])           # coupled DMPs run without the catch
    g.robot.wait_for_robot(15)
    yield g
    g.close()


def test_a_coupled_episode_over_topics_is_the_direct_one_bit_for_bit(shipped_graph, coupled):
    direct = DirectRobot().run(coupled)
    open_loop = DirectRobot().run(coupled.dmp)
    assert np.abs(direct.q_ref - open_loop.q_ref).max() > 0.002       # the coupling acts (mrad)
    shipped_graph.robot.send_expected_perception(coupled.expected)
    ros = shipped_graph.robot.run(coupled.rows)
    assert ros.info["start"]["coupled"] is True
    from ballcup_ros.ros.interfaces import policy_hash
    assert ros.info["start"]["weights_hash"] == policy_hash(coupled.rows, coupled.expected)
    assert ros.info["done"]["coupling"]["active"] is True
    assert len(ros) == len(direct)
    for key in ("q", "qd", "q_ref", "ball_pos", "cup_pos"):
        assert np.array_equal(getattr(ros, key), getattr(direct, key)), key
    assert not shipped_graph.robot._js and shipped_graph.robot.latest_state() is not None   # nothing kept


def test_gains_zero_run_as_the_plain_dmp(shipped_graph, coupled):
    plain = coupled.copy()
    plain.gains.gains = np.zeros(plain.gains.shape)
    ros = shipped_graph.robot.run(plain.rows)
    assert ros.info["start"]["coupled"] is False
    assert np.array_equal(ros.q, DirectRobot().run(plain.dmp).q)


def test_the_policy_round_trips_through_the_weights_message(shipped_graph, coupled):
    from ballcup_ros.ros.interfaces import policy_hash, weights_hash
    dmp = shipped_graph.node("dmp")
    digest = shipped_graph.robot.send_weights(coupled.rows)
    shipped_graph.spin(0.3)
    assert dmp.weights_digest == weights_hash(coupled.rows)
    assert digest == policy_hash(coupled.rows, coupled.expected)    # the start names gains and perception too
    assert np.array_equal(dmp.weights, coupled.weights)
    assert np.array_equal(dmp.gains, coupled.gains.gains)
    rebuilt = CoupledPolicy(coupled.dmp.copy(), CouplingGains(*dmp.gains.shape, gains=dmp.gains), dmp.expected)
    assert np.array_equal(rebuilt.params_flat, coupled.params_flat)


def test_a_coupled_start_without_a_fitting_expected_perception_is_refused(shipped_graph, coupled):
    from ballcup_ros.ros.clients.dmp_episode_client import RobotError
    dmp = shipped_graph.node("dmp")
    before = dmp.stats["rejected_movements"]
    shipped_graph.robot.send_expected_perception(coupled.expected[:-5])     # not the movement's length
    with pytest.raises(RobotError, match="expected_perception of the movement's 2037 ticks"):
        shipped_graph.robot.run(coupled.rows)
    assert dmp.stats["rejected_movements"] > before
    assert not dmp.player.active                                           # the robot did not move
    shipped_graph.robot.send_expected_perception(coupled.expected)


def test_a_foreign_expected_perception_is_outlived_and_named(shipped_graph, coupled):
    """Another publisher of /dmp/expected_perception (a second learner on the domain) whose
    message reached the dmp node after ours: the client lets the movement it did not ask for
    run out, publishes its own again and runs the episode it asked for, bit for bit."""
    from std_msgs.msg import Float64MultiArray

    from ballcup_ros.ros.interfaces import DMP_EXPECTED_PERCEPTION
    from ballcup_ros.ros.nodes._ros import qos
    robot = shipped_graph.robot
    robot.send_expected_perception(coupled.expected)
    other = shipped_graph.rclpy.create_node("other_learner", context=shipped_graph.ctx)
    try:
        pub = other.create_publisher(Float64MultiArray, DMP_EXPECTED_PERCEPTION, qos("latched"))
        foreign = Float64MultiArray(data=(coupled.expected + 0.02).ravel().tolist())
        foreign.layout = robot._expected_msg.layout
        pub.publish(foreign)
        shipped_graph.spin(0.3)
        assert not np.array_equal(shipped_graph.node("dmp").expected, coupled.expected)
        assert "2 publishers of /dmp/expected_perception" in robot.other_publishers()
        before = robot.faults["foreign_movements"]
        ros = robot.run(coupled.rows)
        assert robot.faults["foreign_movements"] == before + 1
        assert np.array_equal(ros.q, DirectRobot().run(coupled).q)
    finally:
        other.destroy_node()
    assert robot.other_publishers() == ""


def test_bad_coupled_layouts_are_rejected():
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from ballcup_ros.ros.logic.policy_message import parse_expected, parse_policy

    def msg(labels, sizes, n):
        m = Float64MultiArray(data=[0.5] * n)
        m.layout.dim = [MultiArrayDimension(label=a, size=b, stride=b) for a, b in zip(labels, sizes)]
        return m
    w, k = parse_policy(msg(("joints", "weights_gains"), (7, 31 + 30), 7 * 61), 7, 31)
    assert w.shape == (7, 31) and k.shape == (7, N_FEATURES, 5)
    w, k = parse_policy(msg(("joints", "basis"), (7, 31), 217), 7, 31)      # an old bag's layout
    assert k is None
    for labels, sizes, n in [(("joints", "weights_gains"), (7, 31 + 7), 7 * 38),   # not 6 x n
                             (("joints", "weights_gains"), (7, 31), 217),           # no gains
                             (("joints", "gains"), (7, 61), 7 * 61),
                             (("joints", "weights_gains"), (7, 61), 7 * 61 - 1)]:
        with pytest.raises(ValueError):
            parse_policy(msg(labels, sizes, n), 7, 31)
    bad = msg(("joints", "weights_gains"), (7, 61), 7 * 61)
    bad.data[3] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        parse_policy(bad, 7, 31)
    assert parse_expected(msg(("ticks", "features"), (10, 6), 60)).shape == (10, 6)
    with pytest.raises(ValueError):
        parse_expected(msg(("ticks", "features"), (10, 3), 30))
    rows = policy_rows(np.ones((7, 31)), np.arange(7 * 6 * 5.0).reshape(7, 6, 5))
    assert rows.shape == (7, 61) and rows[2, 31] == 60.0


def test_the_learner_node_learns_a_coupled_dmp_as_learn_does_and_resumes(spawn, tmp_path):
    """``learner coupling.enabled:=true`` over topics: the expected perception from one episode
    of the initial DMP on the (lockstep) robot, then the same returns and gains as
    ``learn(coupling=...)``; its bag resumes as a coupled run, to the returns of the longer run."""
    import json

    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.learning.loop import learn
    out, out2 = tmp_path / "runs", tmp_path / "resumed"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=3", "-p", "seed:=1", "-p", f"output_dir:={out}",
                      "-p", "coupling.enabled:=true", "-p", "coupling.n_basis:=3")
    assert child.wait(timeout=300) == 0, child.output()
    assert "expected perception" in child.stdout()
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    history = json.loads((run / "history.json").read_text())
    direct = learn(3, seed=1, coupling={"n_basis": 3})
    assert history["returns"] == direct.returns.tolist()
    assert np.array_equal(np.array(history["final_gains"]), direct.policy.gains.gains)
    assert np.any(direct.policy.gains.gains != 0.0)
    assert history["evaluation"]["return"] == direct.evaluation.reward
    bag = BagReader(run / "episodes")
    assert bag.metadata("coupling")[0][1]["n_basis"] == "3"
    assert "/dmp/expected_perception" in bag.topics()
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=5", "-p", f"output_dir:={out2}",
                      "-p", "evaluate_final:=false", "-p", f"resume_from:={run / 'episodes'}")
    assert child.wait(timeout=300) == 0, child.output()
    assert "expected perception" not in child.stdout()               # read from the bag
    (run2,) = [p for p in out2.iterdir() if p.is_dir()]
    resumed = json.loads((run2 / "history.json").read_text())
    assert resumed["returns"] == learn(5, seed=1, coupling={"n_basis": 3}, evaluate_final=False).returns.tolist()


def test_the_learner_refuses_coupling_with_time_credit(spawn, tmp_path):
    child = spawn.exe("learner", "--ros-args", "-p", "coupling.enabled:=true", "-p", "power.credit:=time",
                      "-p", f"output_dir:={tmp_path}")
    assert child.wait(timeout=60) == 2, child.output()
    assert "coupling.enabled" in child.stderr() and "time credit" in child.stderr()


def test_a_dmp_node_without_perception_takes_no_poses_and_refuses_a_coupled_start(coupled):
    """coupling.perception:=false (the learner's embedded sim on a plain run): no pose
    subscription on the dmp node, plain DMPs run as before, a coupled start is refused by name
    and the arm does not move."""
    from ballcup_ros.ros.clients.dmp_episode_client import RobotError, StartRefused
    from ballcup_ros.ros.interfaces import BALL_POSE, CUP_POSE
    assert not issubclass(StartRefused, RobotError)         # a configuration: not retried as a fault
    g = ComposedGraph(["-p", "dmp:coupling.perception:=false", "-p", "dmp:catch.mode:=none"])
    try:
        g.robot.wait_for_robot(15)
        dmp = g.node("dmp")
        for topic in (BALL_POSE, CUP_POSE):
            assert not [i for i in g.client.get_subscriptions_info_by_topic(topic) if i.node_name == "dmp"]
        plain = g.robot.run(coupled.dmp.weights)
        assert np.array_equal(plain.q, DirectRobot().run(coupled.dmp).q)
        g.robot.send_expected_perception(coupled.expected)
        before = dmp.stats["rejected_movements"]
        with pytest.raises(StartRefused, match=r"coupling.perception:=false"):
            g.robot.run(coupled.rows)
        assert dmp.stats["rejected_movements"] == before + 1 and not dmp.player.active
    finally:
        g.close()
