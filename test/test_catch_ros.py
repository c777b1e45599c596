"""The catch over topics: the dmp node runs the direct path's CatchingDMPSource on the poses it
pairs with each joint state, bit for bit with the direct episode in lockstep; the learner's catch
is checked against the dmp node's; learned coupling gains and the catch are refused together."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from _graph import ComposedGraph
from _realtime import sim_late_share, skip_unless_real_time
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.task.catch import CatchingPolicy, catch_settings
from ballcup_ros.task.episode import DirectRobot, evaluate

pytestmark = pytest.mark.ros

SWING_UP = Path(__file__).resolve().parent / "fixtures" / "swing_up.yaml"


@pytest.fixture(scope="module")
def graph():
    """The lockstep graph composed in this process, the dmp node with its shipped catch."""
    g = ComposedGraph()
    g.robot.wait_for_robot(15)
    g.robot.expected_catch = catch_settings()
    yield g
    g.close()


@pytest.mark.parametrize("length", [0.40, 0.42])
def test_a_caught_episode_over_topics_is_the_direct_one_bit_for_bit(graph, length):
    """The learned swing-up (its own string, and one 2 cm longer: a correction of ~12 cm): the
    same joints, references, ball and cup at every tick as the direct episode, the same catch."""
    swing_up = DMP.load(SWING_UP)
    if length == 0.40:
        ros = graph.robot.run(swing_up.weights)
    else:
        other = ComposedGraph(["-p", f"sim:string.length:={length}"])
        try:
            other.robot.wait_for_robot(15)
            other.robot.expected_catch = catch_settings()
            ros = other.robot.run(swing_up.weights)
        finally:
            other.close()
    from ballcup_ros.sim.simulator import BallCupSim
    robot = DirectRobot(BallCupSim({"string": {"length": length}}))
    direct = robot.run(CatchingPolicy(swing_up, catch_settings()))
    for key in ("q", "qd", "q_ref", "ball_pos", "cup_pos"):
        assert np.array_equal(getattr(ros, key), getattr(direct, key)), key
    over_topics, here = ros.info["done"]["catch"], direct.info["catch"]
    assert over_topics == {k: v for k, v in here.items() if k != "torque_saturations"}
    assert here["handed_off"] and here["clipped_ticks"] == 0
    assert evaluate(ros, robot.cup_geometry).success
    assert ros.info["start"]["catch"] and not ros.info["start"]["coupled"]


def test_a_dmp_node_with_another_catch_is_refused_by_the_learners_client(graph):
    """The policy is the DMP *and* its catch: a client expecting another catch stops the
    movement at once and says what to change (a real arm's dmp node started otherwise)."""
    from ballcup_ros.ros.clients.dmp_episode_client import StartRefused
    graph.robot.expected_catch = catch_settings({"max_drop": 0.1})
    try:
        with pytest.raises(StartRefused, match="another catch"):
            graph.robot.run(DMP.load(SWING_UP).weights)
    finally:
        graph.robot.expected_catch = catch_settings()
    assert not graph.node("dmp").player.active


def test_coupled_weights_on_a_dmp_node_with_a_catch_are_refused_by_name(graph):
    from ballcup_ros.ros.clients.dmp_episode_client import StartRefused
    from ballcup_ros.task.coupled import CoupledPolicy
    from ballcup_ros.motion.coupling import CouplingGains
    dmp = DMP.load(SWING_UP)
    gains = CouplingGains(dmp.n_joints, 6, 3)
    gains.flat = np.full(gains.flat.size, 1e-3)
    policy = CoupledPolicy(dmp, gains, np.zeros((dmp.n_steps + 1, 6)))
    graph.robot.send_expected_perception(policy.expected)
    with pytest.raises(StartRefused, match="coupling gains\\) and the catch together"):
        graph.robot.run(policy.rows)
    assert not graph.node("dmp").player.active


def test_the_learner_learns_with_the_catch_as_learn_does_and_records_it(spawn, tmp_path):
    """``learner`` over topics with the catch (the default): the returns of ``learn()``, the
    catch's settings in the bag (``catch`` record), its facts in every episode record."""
    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.learning.loop import learn
    from ballcup_ros.learning.resume import load_resume_point
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=2", "-p", "seed:=1", "-p", "evaluate_final:=false",
                      "-p", "catch.max_drop:=0.12", "-p", f"output_dir:={out}")
    assert child.wait(timeout=240) == 0, child.output()
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    history = json.loads((run / "history.json").read_text())
    direct = learn(2, seed=1, evaluate_final=False, catch={"max_drop": 0.12})
    assert history["returns"] == direct.returns.tolist()
    bag = BagReader(run / "episodes")
    point = load_resume_point(run / "episodes")
    assert point.catch == catch_settings({"max_drop": 0.12})
    episodes = [{k: json.loads(v) for k, v in values.items()} for _, values in bag.metadata("episode")]
    assert all(e["catch"]["mode"] == "model" and "handed_off" in e["catch"] for e in episodes), episodes
    # re-simulated with the bag's catch, the episodes depart from the recorded ones by nothing
    from ballcup_ros.io.replay import list_episodes, resimulate
    departures = resimulate(bag, [e for e in list_episodes(bag) if e.kind == "explore"])
    assert len(departures) == 2 and all(d.max_m == 0.0 and d.resimulated_return == d.recorded_return
                                        for d in departures)
    # a resumed run takes the recorded catch; another one on the command line is refused by name
    refused = spawn.run([sys.executable, "-m", "ballcup_ros", "learner", "--ros-args", "-p", "episodes:=3",
                         "-p", f"resume_from:={run / 'episodes'}", "-p", "catch.max_drop:=0.15",
                         "-p", f"output_dir:={tmp_path / 'again'}"], timeout=60)
    assert refused.returncode == 2 and "catch.max_drop" in refused.stderr(), refused.output()


@pytest.mark.realtime
def test_on_the_hardware_like_sim_the_catch_runs_on_late_lossy_mocap_without_a_safety_stop(spawn, ros_env,
                                                                                             free_domain_id, tmp_path):
    """The sim's hardware mode (joint states on the node's clock with jitter, motion capture at
    200 Hz, 3 ms late, best effort, 1 % lost), the torque node in realtime, the dmp node on its
    defaults (coupling.sync and qos.poses auto: the newest samples, best effort), the learner on
    the running graph: the learned swing-up is handed to the catch, which plans on the flight
    predicted to each state's stamp; nothing is clipped and the torque node never brakes."""
    from ballcup_ros.io.bag import BagReader
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    nodes = [spawn.exe("sim", "--ros-args", "-p", "mode:=hardware", env=env),
             spawn.exe("torque", "--ros-args", "-p", "timing:=realtime", env=env),
             # the guard against lost states is tested on its own (test_real_arm.py): on a loaded
             # machine the dmp node's subscription drops states it was too busy to take
             spawn.exe("dmp", "--ros-args", "-p", f"dmp_file:={SWING_UP}", "-p", "max_stamp_step:=0.5", env=env)]
    for child in nodes:
        child.wait_for("ready", timeout=30, stream="stderr")
    out = tmp_path / "runs"
    learner = spawn.run([sys.executable, "-m", "ballcup_ros", "learner", "--ros-args", "-p", "use_sim:=false",
                         "-p", "episodes:=1", "-p", "sigma:=1e-9", "-p", "evaluate_final:=false",
                         "-p", f"dmp_file:={SWING_UP}", "-p", f"output_dir:={out}",
                         # four processes at 500 Hz on two cores, the catch planning in the dmp
                         # node: up to 4 % of the ticks on a reference older than two states
                         # (measured) - judged by test_arm_health.py; a safety stop still aborts
                         "-p", "host_check.duration:=0", "-p", "health.max_late_share:=1.0"], env=env, timeout=180)
    assert learner.returncode == 0, learner.output()
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    (episode,) = [{k: json.loads(v) for k, v in values.items()} for _, values in
                  BagReader(run / "episodes").metadata("episode")]
    catch = episode["catch"]
    client = ComposedGraph(factories=[], domain_id=free_domain_id)
    try:
        late_share = sim_late_share(client.status("/sim/status"))
    finally:
        client.close()
    torque = nodes[1].stderr()
    for child in nodes:
        assert child.stop() == 0 and not child.killed, child.output()
    # what holds however late the host runs: the string measured at rest, nothing clipped
    assert catch["clipped_ticks"] == 0 and abs(catch["string_length"] - 0.40) < 0.01, catch
    skip_unless_real_time(late_share, "the catch on a live flight", "the hardware-like sim")
    assert catch["handed_off"] and catch["replans"] >= 1, catch
    assert "safety stop" not in torque, torque
    if catch["stale"]:
        # the sim's mocap comes every 5 ms, 1 % lost: a newest sample 40 ms old at the dmp node is a
        # stall of the sim or of the dmp node (one stall barely moves the late share); the catch then
        # decayed to the DMP's path without a brake (checked above), as it must
        pytest.skip(f"the catch's whole flight not measured: {catch['note']} at the dmp node; it needs a "
                    "machine that keeps real time")
