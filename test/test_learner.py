"""The learner executable as a user runs it (embedded simulated robot)."""
import json
import signal
import time

import pytest

from _graph import SWING_TICKS, dmp_file  # noqa: F401 (fixture)

pytestmark = pytest.mark.ros


def run_dirs(base):
    return sorted(p for p in base.iterdir() if p.is_dir())


def test_learner_runs_episodes_and_writes_its_outputs(spawn, tmp_path, dmp_file):
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=3", "-p", f"output_dir:={out}",
                      "-p", f"dmp_file:={dmp_file}", "-p", "seed:=7")
    assert child.wait(timeout=180) == 0, child.output()
    lines = [l for l in child.stdout().splitlines() if l.startswith("episode ")]
    assert len(lines) == 3 and lines[0].startswith("episode 1/3") and "left" in lines[-1]
    (run,) = run_dirs(out)
    assert run.name.endswith("-seed7")
    for name in ("learning_curve.png", "best_episode.png", "summary.txt", "history.json"):
        assert (run / name).stat().st_size > 0, name
    history = json.loads((run / "history.json").read_text())
    assert history["seed"] == 7 and len(history["returns"]) == 3
    assert len(history["final_weights"]) == 7 and len(history["final_weights"][0]) == 31


def test_learner_without_a_robot_exits_non_zero(spawn, tmp_path, ros_env, free_domain_id, dmp_file):
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    t0 = time.monotonic()
    child = spawn.run([*_exe("learner"), "--ros-args", "-p", "use_sim:=false", "-p", "robot_timeout:=2.0",
                       "-p", f"output_dir:={tmp_path}", "-p", f"dmp_file:={dmp_file}"], env=env, timeout=60)
    assert child.returncode == 1, child.output()
    assert "no robot" in child.stderr() and "/joint_states" in child.stderr()
    assert time.monotonic() - t0 < 30


def test_learner_bad_parameter_exits_2(spawn, tmp_path):
    out = tmp_path / "runs"
    child = spawn.run([*_exe("learner"), "--ros-args", "-p", "episodes:=0", "-p", f"output_dir:={out}"],
                      timeout=60)
    assert child.returncode == 2 and "parameter 'episodes'" in child.stderr(), child.output()
    assert not out.exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_learner_stopped_by_a_signal_finishes_its_outputs(spawn, tmp_path, dmp_file, sig):
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=100", "-p", f"output_dir:={out}",
                      "-p", f"dmp_file:={dmp_file}")
    child.wait_for(r"episode +2/100", timeout=120)
    child.send_signal(sig)
    assert child.wait(timeout=20) == 0, child.output()
    (run,) = run_dirs(out)
    history = json.loads((run / "history.json").read_text())
    assert 2 <= len(history["returns"]) < 100
    assert (run / "learning_curve.png").exists() and (run / "summary.txt").exists()


def _exe(name):
    import sys
    return [sys.executable, "-m", "ballcup_ros", name]


def _bag_of(out):
    (run,) = run_dirs(out)
    return run / "episodes"


def test_learner_bag_holds_every_episode_twice_and_decodes_independently(spawn, tmp_path, dmp_file):
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from ballcup_ros.io.bag import BagReader
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=2", "-p", f"output_dir:={out}",
                      "-p", f"dmp_file:={dmp_file}", "-p", "seed:=3")
    assert child.wait(timeout=180) == 0, child.output()
    bag = BagReader(_bag_of(out))
    assert bag.complete and bag.damage is None
    episodes = [dict(v) for _, v in bag.metadata("episode")]
    assert len(episodes) == 3                          # 2 learning episodes + the final evaluation
    for key in ("index", "return", "success", "t_c", "seed", "weights"):
        assert key in episodes[0]
    assert json.loads(episodes[0]["seed"]) == 3 and len(json.loads(episodes[0]["weights"])) == 7 * 31
    live = [json.loads(m.message.data) for m in bag.messages(["/learner/episode"])]
    assert [e["index"] for e in live] == [json.loads(e["index"]) for e in episodes]
    (run_meta,) = [v for _, v in bag.metadata("bag")]
    assert run_meta["seed"] == "3"
    # an independent reader decodes every message
    counts = {}
    with AnyReader([Path(_bag_of(out))], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts["/joint_states"] == counts["/ball/pose"] == counts["/cup/pose"] >= 3 * (SWING_TICKS - 1)
    assert counts["/learner/episode"] == 3
    # the arm's health per movement: one /torque/health per reset and episode; lockstep, never judged
    assert counts["/torque/health"] >= 3
    for ep in episodes:
        health = json.loads(ep["health"])
        assert health["timing"] == "lockstep" and health["safety_stops"] == [] and health["held_ticks"] == 0
        assert health["ticks"] == json.loads(ep["last_stamp_ns"]) // 2_000_000 - json.loads(ep["first_stamp_ns"]) // 2_000_000 + 1


def test_learner_killed_keeps_every_completed_episode(spawn, tmp_path, dmp_file):
    from ballcup_ros.io.bag import BagReader, repair
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=100", "-p", f"output_dir:={out}",
                      "-p", f"dmp_file:={dmp_file}")
    child.wait_for(r"episode +3/100", timeout=180)
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=10)
    bag = BagReader(_bag_of(out))
    assert not bag.complete
    episodes = bag.metadata("episode")
    assert len(episodes) >= 3
    fixed = tmp_path / "repaired.mcap"
    repair(_bag_of(out), fixed)
    again = BagReader(fixed)
    assert again.complete and len(again.metadata("episode")) == len(episodes)
