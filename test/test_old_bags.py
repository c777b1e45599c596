"""A run recorded before the package was reorganised (test/data/run_recorded_at_9208dd5.mcap:
the learner node at commit 9208dd5, 1 episode, seed 5) still lists, replays and resumes."""
import sys
from pathlib import Path

import numpy as np
import pytest

from ballcup_ros import learn
from ballcup_ros.io import replay
from ballcup_ros.io.bag import BagReader

OLD = Path(__file__).resolve().parent / "data" / "run_recorded_at_9208dd5.mcap"


def test_the_old_bag_lists_and_its_episode_rescores_to_the_recorded_return():
    reader = BagReader(OLD)
    (info,) = replay.list_episodes(reader)
    record = replay.read_episode_record(reader, info)
    assert record.q.shape[1] == 7 and len(record) > 1500
    assert replay.recompute_result(record).reward == pytest.approx(info.ret, abs=1e-12)


def test_resuming_the_old_run_continues_it_bit_for_bit():
    uninterrupted = learn(2, 5, evaluate_final=False, catch="none")   # the DMP alone, as then
    resumed = learn(2, 5, evaluate_final=False, resume_from=OLD)       # a bag without a catch: none
    np.testing.assert_array_equal(resumed.returns, uninterrupted.returns)
    np.testing.assert_array_equal(resumed.weights, uninterrupted.weights)


@pytest.mark.ros
def test_the_replay_executable_lists_the_old_bag(spawn):
    child = spawn.run([sys.executable, "-m", "ballcup_ros", "replay", "--ros-args", "-p", f"bag:={OLD}",
                       "-p", "list:=true"], timeout=60)
    assert child.returncode == 0, child.output()
    assert "explore" in child.stdout() and "0.0099" in child.stdout()
