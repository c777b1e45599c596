"""Node executables as a user runs them: bad parameters stop them before they do anything,
signals stop them promptly, realtime mode with its watchdog, the composed executable."""
import signal
import time

import numpy as np
import pytest

from _graph import ComposedGraph, dmp_file  # noqa: F401 (fixture)
from _realtime import sim_late_share, skip_unless_real_time

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("exe, args, name", [
    ("sim", ["-p", "string.length:=-1.0"], "string.length"),
    ("sim", ["-p", "mode:=fast"], "mode"),
    ("sim", ["-p", "physics_timestep:=0.0015"], "physics_timestep"),
    ("sim", ["-p", "start_posture:=[0.0, 1.0]"], "start_posture"),
    ("sim", ["-p", "no_such_parameter:=1"], "no_such_parameter"),
    ("torque", ["-p", "kp:=[1.0, 2.0]"], "kp"),
    ("torque", ["-p", "kd:=[0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]"], "kd"),
    ("torque", ["-p", "mode:=torque"], "mode"),
    ("torque", ["-p", "watchdog_timeout:=-0.1"], "watchdog_timeout"),
    ("dmp", ["-p", "dmp_file:=/nonexistent/dmp.yaml"], "dmp_file"),
    ("dmp", ["-p", "settle_time:=-1.0"], "settle_time"),
    ("dmp", ["-p", "joint_names:=[a, b, c, d, e, f, g]"], "joint_names"),
    ("sim", ["-p", "armature:=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]"], "armature"),
    ("torque", ["-p", "cup.mass:=0.2"], "cup.mass"),
])
def test_bad_parameter_exits_non_zero_naming_it(spawn, exe, args, name):
    child = spawn.run([*spawn_argv(exe), "--ros-args", *args], timeout=60)
    assert child.returncode == 2, child.output()
    err = child.stderr()
    assert f"parameter '{name}'" in err and "expected" in err, err
    assert "ready" not in err                       # it stopped before doing anything
    if name in ("joint_names", "armature", "cup.mass"):  # moved to the robot description
        assert "moved to" in err and ("config/robot.yaml" in err or "URDF" in err), err


def spawn_argv(exe):
    import sys
    return [sys.executable, "-m", "ballcup_ros", exe]


@pytest.mark.parametrize("exe", ["sim", "torque", "control_graph"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_nodes_exit_promptly_on_signals(spawn, ros_env, free_domain_id, dmp_file, exe, sig):
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    args = ["--ros-args", "-p", f"dmp:dmp_file:={dmp_file}"] if exe == "control_graph" else []
    child = spawn.exe(exe, *args, env=env)
    child.wait_for("ready", timeout=30, stream="stderr")
    t0 = time.monotonic()
    child.send_signal(sig)
    assert child.wait(timeout=5.0) == 0, child.output()
    assert time.monotonic() - t0 < 5.0


def test_composed_executable_runs_an_episode(spawn, ros_env, free_domain_id, dmp_file):
    from ballcup_ros.motion.dmp import DMP
    from ballcup_ros.task.episode import DirectRobot
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    child = spawn.exe("control_graph", "--ros-args", "-p", f"dmp:dmp_file:={dmp_file}", env=env)
    for _ in range(3):
        child.wait_for("ready", timeout=30, stream="stderr")
    client = ComposedGraph(factories=[], domain_id=free_domain_id)
    try:
        client.robot.wait_for_robot(20)
        dmp = DMP.load(dmp_file)
        rec = client.robot.run(dmp.weights)
        np.testing.assert_allclose(rec.ball_pos, DirectRobot().run(dmp).ball_pos, rtol=0, atol=1e-9)
    finally:
        client.close()


@pytest.mark.realtime
def test_realtime_mode_tracks_and_the_watchdog_holds(spawn, ros_env, free_domain_id, dmp_file):
    from ballcup_ros.motion.dmp import DMP
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    children = [spawn.exe("sim", "--ros-args", "-p", "mode:=realtime", env=env),
                spawn.exe("torque", "--ros-args", "-p", "timing:=realtime", env=env),
                # the guard against lost states is tested on its own: on a loaded machine the dmp
                # node's subscription drops states it was too busy to take
                spawn.exe("dmp", "--ros-args", "-p", f"dmp_file:={dmp_file}", "-p", "max_stamp_step:=0.5",
                          env=env)]
    for child in children:
        child.wait_for("ready", timeout=30, stream="stderr")
    client = ComposedGraph(factories=[], domain_id=free_domain_id)
    try:
        client.robot.wait_for_robot(20)
        rec = client.robot.run(DMP.load(dmp_file).weights)
        assert np.ptp(rec.q_ref, axis=0).max() > 0.3
        late_share = sim_late_share(client.status("/sim/status"))
        # after the movement nothing streams references: the watchdog holds the posture
        client.spin(1.0)
        q_now = client.robot.latest_state()
        held = np.asarray(q_now.position)
        assert np.max(np.abs(held - rec.q[-1])) < 0.02
        torque = client.status("/torque/status")
        sim = client.status("/sim/status")
        assert torque["watchdog_holds"] >= 1
        assert sim["steps"] > len(rec)             # the sim kept running on the wall clock
    finally:
        client.close()
    skip_unless_real_time(late_share, "tracking in realtime", "the 500 Hz realtime sim")
    rms = float(np.sqrt(np.nanmean((rec.q - rec.q_ref) ** 2)))
    assert rms < 0.03, rms                         # zero-order hold of late references
