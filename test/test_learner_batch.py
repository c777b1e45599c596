"""``learner batch:=K``: K simulated robots in the learner's process, each in a namespace of its
own (/robot_0, /robot_1), K explored samples per update run at once; the same returns as
``learn(batch=K)`` on the direct path, every robot's topics in the bag under its namespace."""
import json

import numpy as np
import pytest

pytestmark = pytest.mark.ros

PER_ROBOT = ("/joint_states", "/ball/pose", "/cup/pose", "/dmp/reference", "/effort_controller/commands",
             "/dmp/weights", "/dmp/done", "/torque/health", "/robot_description")


def test_two_namespaced_robots_learn_as_learn_with_batch_2_does_and_the_bag_holds_both(spawn, tmp_path):
    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.learning.loop import learn
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=4", "-p", "batch:=2", "-p", "seed:=3",
                      "-p", f"output_dir:={out}")
    assert child.wait(timeout=300) == 0, child.output()
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    history = json.loads((run / "history.json").read_text())
    direct = learn(4, seed=3, batch=2)
    assert history["returns"] == direct.returns.tolist()                 # 2 updates of 2, bit for bit
    assert np.array_equal(np.array(history["final_weights"]), direct.weights)
    assert history["evaluation"]["return"] == direct.evaluation.reward
    assert history["returns"] != learn(4, seed=3, evaluate_final=False).returns.tolist()

    bag = BagReader(run / "episodes")
    topics = bag.topics()
    for ns in ("/robot_0", "/robot_1"):
        missing = [ns + t for t in PER_ROBOT if ns + t not in topics]
        assert not missing, (missing, sorted(topics))
    assert not {t for t in PER_ROBOT if t in topics}, sorted(topics)   # nothing outside the namespaces
    episodes = [{k: json.loads(v) for k, v in meta.items()} for _, meta in bag.metadata("episode")]
    learning = [e for e in episodes if e["kind"] == "explore"]
    assert [e["robot"] for e in learning] == ["/robot_0", "/robot_1", "/robot_0", "/robot_1"]
    assert [e["batch"] for e in learning] == [2, 2, 2, 2]
    assert [e["return"] for e in learning] == history["returns"]
    assert len(bag.metadata("state")) == 4                               # one per tell: it resumes
    for ns in ("/robot_0", "/robot_1"):
        stamps = np.array([m.log_time_ns for m in bag.raw_messages([ns + "/joint_states"])])
        assert stamps.size >= 2 * 2000                                   # its two episodes
        ball = next(iter(bag.messages([ns + "/ball/pose"]))).message
        assert ball.header.frame_id == ns.strip("/") + "/world"          # its frames prefixed
        for e in (e for e in learning if e["robot"] == ns):              # each episode on its own robot's clock
            assert np.count_nonzero((stamps >= e["first_stamp_ns"]) & (stamps <= e["last_stamp_ns"])) >= 1500
            # its own torque node's health of it (per robot)
            assert e["health"]["first_stamp_ns"] == e["first_stamp_ns"] and e["health"]["ticks"] >= 1500


@pytest.mark.parametrize("args, name", [
    (["-p", "batch:=2", "-p", "use_sim:=false"], "use_sim"),
    (["-p", "batch:=2", "-p", "coupling.enabled:=true"], "coupling.enabled"),
    (["-p", "batch:=0"], "batch"),
    (["-p", "batch:=2", "-p", "algorithm:=cmaes"], "algorithm"),
])
def test_the_learner_refuses_a_batch_it_cannot_run(spawn, tmp_path, args, name):
    child = spawn.exe("learner", "--ros-args", *args, "-p", f"output_dir:={tmp_path}", "-p", "robot_timeout:=2.0")
    assert child.wait(timeout=60) == 2, child.output()
    assert f"'{name}'" in child.stderr(), child.stderr()


def test_the_sarsa_learner_refuses_a_batch(spawn, tmp_path):
    child = spawn.exe("sarsa_learner", "--ros-args", "-p", "batch:=2", "-p", f"output_dir:={tmp_path}")
    assert child.wait(timeout=60) == 2, child.output()
    assert "'batch'" in child.stderr() and "inside one episode" in child.stderr(), child.stderr()


def test_a_batch_runs_bag_resumes_episode_by_episode(spawn, tmp_path):
    from ballcup_ros.learning.loop import learn
    out, again = tmp_path / "runs", tmp_path / "resumed"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=2", "-p", "batch:=2", "-p", "seed:=6",
                      "-p", "evaluate_final:=false", "-p", f"output_dir:={out}")
    assert child.wait(timeout=300) == 0, child.output()
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=3", "-p", "evaluate_final:=false",
                      "-p", f"output_dir:={again}", "-p", f"resume_from:={run / 'episodes'}")
    assert child.wait(timeout=300) == 0, child.output()
    (run2,) = [p for p in again.iterdir() if p.is_dir()]
    returns = json.loads((run2 / "history.json").read_text())["returns"]
    assert returns[:2] == learn(2, seed=6, batch=2, evaluate_final=False).returns.tolist() and len(returns) == 3
