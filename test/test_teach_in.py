"""``teach_in`` against the simulated arm: it switches the torque node to gravity compensation,
records /joint_states, /ball/pose and /cup/pose to an MCAP bag that ``fit`` reads, and
restores the mode; without a robot it fails cleanly and writes nothing."""
import json
import sys
import time

import numpy as np
import pytest

from ballcup_ros.io.bag import BagReader

from _graph import ComposedGraph

pytestmark = pytest.mark.ros

TOPICS = {"/joint_states": "sensor_msgs/msg/JointState",
          "/ball/pose": "geometry_msgs/msg/PoseStamped",
          "/cup/pose": "geometry_msgs/msg/PoseStamped"}


def test_in_process_teach_in_records_in_gravity_compensation(tmp_path):
    from ballcup_ros.ros.nodes import sim_node, teach_in, torque_node
    g = ComposedGraph(factories=[sim_node.make_node, torque_node.make_node])
    try:
        node = g.client
        params = dict(teach_in.DEFAULTS, output=str(tmp_path / "held.mcap"), duration=0.3, timeout=10.0)
        path = teach_in.record(node, g.executor, params, lambda: False, out=sys.stderr)
        assert g.node("torque").mode == "computed"                      # restored
        r = BagReader(path)
        assert r.topics() == TOPICS
        assert r.metadata("bag")[0][1]["tool"] == "teach_in"
        assert int(r.metadata("teach_in")[0][1]["messages/joint_states"]) > 50
        # the torque node's health of the recording (lockstep here: recorded, not judged)
        health = json.loads(r.metadata("teach_in")[0][1]["health"])
        assert health["kind"] == "teach_in" and health["timing"] == "lockstep" and health["ticks"] > 50
        q = np.array([m.position for _, _, _, m in r.messages(["/joint_states"])])
        # gravity compensation with nobody pushing: the arm holds its posture
        assert np.abs(q - q[0]).max() < 0.01
        assert not (tmp_path / "held.mcap.partial").exists()
        # the bag reads like any demonstration; this one has no movement, and fit says so
        from ballcup_ros.ros.nodes import fit
        with pytest.raises(fit.DemonstrationError, match="no movement"):
            fit.fit_bag(path)
    finally:
        g.close()


def test_a_recording_the_torque_node_reports_as_a_tracking_fault_writes_nothing(tmp_path, monkeypatch):
    """A realtime recording whose gravity compensation ran late (its /torque/health, faked here:
    a starved host is test_arm_health.py's) is refused, naming why; no bag is left."""
    from ballcup_ros.ros.nodes import sim_node, teach_in, torque_node
    late = dict(timing="realtime", kind="teach_in", ticks=500, period_ms=2.0, late_share=0.2, stale_share=0.0,
                worst_answer_ms=9.0, worst_gap_ms=14.0, worst_reference_age_ms=None, safety_stops=[])
    monkeypatch.setattr(teach_in.RecordingHealth, "__call__", lambda self, executor, got: late)
    g = ComposedGraph(factories=[sim_node.make_node, torque_node.make_node])
    try:
        params = dict(teach_in.DEFAULTS, output=str(tmp_path / "late.mcap"), duration=0.3, timeout=10.0)
        with pytest.raises(teach_in.TeachInError, match="tracking fault: 20% of the ticks late"):
            teach_in.record(g.client, g.executor, params, lambda: False, out=sys.stderr)
        assert g.node("torque").mode == "computed"                      # restored all the same
        assert not list(tmp_path.glob("late.mcap*"))
    finally:
        g.close()


def test_a_stalled_lockstep_sim_is_kicked_while_recording(tmp_path):
    """A lockstep sim with nobody answering its states stalls after each one (as it does when
    one command is lost to discovery): teach_in resets it whenever the states stay away for
    0.5 s, during the recording too, so the recording is not empty."""
    from ballcup_ros.ros.nodes import sim_node, teach_in
    g = ComposedGraph(factories=[sim_node.make_node])
    try:
        params = dict(teach_in.DEFAULTS, output=str(tmp_path / "kicked.mcap"), duration=2.6,
                      timeout=10.0, torque_node="")
        path = teach_in.record(g.client, g.executor, params, lambda: False, out=sys.stderr)
        r = BagReader(path)
        assert int(r.metadata("teach_in")[0][1]["messages/joint_states"]) >= 1
    finally:
        g.close()


@pytest.mark.realtime
def test_teach_in_executable_on_the_console(spawn, ros_env, free_domain_id, tmp_path):
    import subprocess
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    for exe in ("sim", "torque"):
        spawn.exe(exe, env=env).wait_for("ready", timeout=30, stream="stderr")
    out = tmp_path / "demo.mcap"
    # a loaded machine can take more than the default 10 s to discover /torque/set_parameters
    child = spawn([sys.executable, "-m", "ballcup_ros.ros.nodes.teach_in", "--ros-args",
                   "-p", f"output:={out}", "-p", "timeout:=30.0"], env=env, stdin=subprocess.PIPE,
                  name="teach_in")
    child.wait_for("press Enter to START", timeout=60)
    child.popen.stdin.write(b"\n")
    child.popen.stdin.flush()
    child.wait_for("RECORDING", timeout=10)
    time.sleep(3.0)                  # a slow machine's lockstep pair takes a while to stream states
    child.popen.stdin.write(b"\n")
    child.popen.stdin.close()
    assert child.wait(30) == 0, child.output()
    assert "mode = gravity_comp" in child.stdout() and "mode = computed" in child.stdout()
    r = BagReader(out)
    assert r.topics() == TOPICS
    assert r.message_count("/joint_states") > 10


def test_teach_in_without_a_robot_fails_and_writes_nothing(spawn, ros_env, free_domain_id, tmp_path):
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    out = tmp_path / "none.mcap"
    child = spawn.run([sys.executable, "-m", "ballcup_ros.ros.nodes.teach_in", "--ros-args",
                       "-p", f"output:={out}", "-p", "duration:=0.5", "-p", "timeout:=1.0"],
                      env=env, timeout=60)
    assert child.returncode == 1, child.output()
    assert "no service /torque/set_parameters" in child.stderr()
    assert list(tmp_path.glob("none.mcap*")) == []
    bad = spawn.run([sys.executable, "-m", "ballcup_ros.ros.nodes.teach_in", "--ros-args",
                     "-p", "duration:=-1.0"], env=env, timeout=60)
    assert bad.returncode == 2 and "duration" in bad.stderr()
