"""The SARSA route over ROS 2 topics: the same episode as the direct path bit for bit, and the
``sarsa_learner`` executable as a user runs it (outputs, bag, Q-table in and out, bad input)."""
import json

import numpy as np
import pytest

from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.sim.config import load_sim_config
from ballcup_ros.learning.swingup import build_episode, load_sarsa_config, run_direct

from _graph import ComposedGraph
from _swingup import PUMPING_OPTIONS, pumping
from ballcup_ros.robot.description import robot_description

pytestmark = pytest.mark.ros


def test_direct_and_ros_give_the_same_sarsa_episodes(free_domain_id):
    from ballcup_ros.ros.nodes import sim_node, torque_node
    from ballcup_ros.ros.clients.sarsa_episode_client import SarsaRosRobot
    cfg = load_sarsa_config({"epsilon": 1.0, **PUMPING_OPTIONS})
    g = ComposedGraph(factories=[sim_node.make_node, torque_node.make_node], domain_id=free_domain_id)
    try:
        robot = SarsaRosRobot(g.client, g.executor, robot_description().joint_names)
        robot.wait_for_robot(15)
        for seed, pump in ((3, True), (4, False)):
            ros_ep, _ = build_episode(cfg, np.random.default_rng(seed))
            direct_ep, _ = build_episode(cfg, np.random.default_rng(seed))
            if pump:
                pumping(ros_ep), pumping(direct_ep)
            ros = robot.run(ros_ep)
            direct = run_direct(BallCupSim(), InverseDynamics(), direct_ep)
            assert ros.info["gaps"] == {"joint_states": 0, "ball": 0, "cup": 0}
            assert len(ros) == len(direct)
            np.testing.assert_array_equal(ros.ball_pos, direct.ball_pos)
            np.testing.assert_array_equal(ros.q, direct.q)
            np.testing.assert_array_equal(ros_ep.agent.q, direct_ep.agent.q)   # learned the same
            assert ros_ep.outcome == direct_ep.outcome
            if pump:
                assert ros_ep.t_handoff is not None            # both phases ran over the topics
            status = g.status("/sim/status")
            assert status["steps"] == status["commands"]
    finally:
        g.close()


def _exe(name):
    import sys
    return [sys.executable, "-m", "ballcup_ros", name]


def test_sarsa_learner_runs_episodes_records_them_and_continues_from_its_table(spawn, tmp_path):
    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.learning.sarsa import SarsaAgent
    out = tmp_path / "runs"
    child = spawn.exe("sarsa_learner", "--ros-args", "-p", "episodes:=2", "-p", f"output_dir:={out}",
                      "-p", "seed:=7", "-p", "swing_timeout:=1.0")
    assert child.wait(timeout=120) == 0, child.output()
    lines = [l for l in child.stdout().splitlines() if l.startswith("episode ")]
    assert len(lines) == 2 and lines[0].startswith("episode 1/2")
    (run,) = sorted(p for p in out.iterdir() if p.is_dir())
    for name in ("learning_curve.png", "summary.txt", "history.json", "q_table.npz",
                 "episodes/metadata.yaml", "episodes/episodes_0.mcap"):
        assert (run / name).stat().st_size > 0, name
    history = json.loads((run / "history.json").read_text())
    assert history["seed"] == 7 and len(history["returns"]) == 2 and history["algorithm"] == "sarsa"
    bag = BagReader(run / "episodes")
    assert bag.complete
    episodes = [dict(v) for _, v in bag.metadata("episode")]
    assert len(episodes) == 3                          # 2 learning episodes + the greedy one
    assert [json.loads(e["kind"]) for e in episodes] == ["explore", "explore", "evaluate"]
    live = [json.loads(m.message.data) for m in bag.messages(["/learner/episode"])]
    assert [e["index"] for e in live] == [0, 1, -1]
    refs = sum(1 for _ in bag.messages(["/dmp/reference"]))
    states = sum(1 for _ in bag.messages(["/joint_states"]))
    assert refs > 3 * 400 and states >= refs              # one reference per answered state
    q, visits, meta = SarsaAgent.read(run / "q_table.npz")
    assert q.shape == (324, 5) and visits.sum() > 0 and meta["extra"]["seed"] == 7

    # the sim-to-real step's mechanics: a changed embedded sim, starting from that table
    out2 = tmp_path / "runs2"
    child = spawn.exe("sarsa_learner", "--ros-args", "-p", "episodes:=1", "-p", f"output_dir:={out2}",
                      "-p", f"q_table_in:={run / 'q_table.npz'}", "-p", "evaluate_final:=false",
                      "-p", "sim_overrides:='{\"string.length\": 0.35}'", "-p", "swing_timeout:=1.0",
                      "-p", "record:=false")
    assert child.wait(timeout=120) == 0, child.output()
    assert "string 0.350 m" in child.stderr()
    (run2,) = sorted(p for p in out2.iterdir() if p.is_dir())
    q2, visits2, meta2 = SarsaAgent.read(run2 / "q_table.npz")
    assert visits2.sum() > visits.sum() and meta2["extra"]["q_table_in"].endswith("q_table.npz")


@pytest.mark.parametrize("args, name", [
    (["-p", "alpha:=0.0"], "alpha"),
    (["-p", "accelerations:=[1.0, 2.0]"], "accelerations"),
    (["-p", "q_table_in:=/nonexistent/q.npz"], "q_table_in"),
    (["-p", "sim_overrides:='{\"string.length\": 5.0}'"], "sim_overrides"),
])
def test_sarsa_learner_bad_parameter_exits_2(spawn, tmp_path, args, name):
    out = tmp_path / "runs"
    child = spawn.run([*_exe("sarsa_learner"), "--ros-args", *args, "-p", f"output_dir:={out}"], timeout=60)
    assert child.returncode == 2 and f"parameter '{name}'" in child.stderr(), child.output()
    assert not out.exists()
