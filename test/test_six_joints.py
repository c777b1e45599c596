"""A robot with another joint count needs only a URDF and a robot description file: the shipped
arm with its last joint fixed (6 joints) runs a 6-row DMP directly and over topics, and both
paths give the same episode bit for bit."""
import re

import numpy as np
import pytest

from ballcup_ros import BallCupSim, DMP, InverseDynamics
from ballcup_ros.common import resources
from ballcup_ros.common.params import ParameterError, load_defaults
from ballcup_ros.robot.description import robot_from_file
from ballcup_ros.task.episode import DirectRobot, default_dmp

N = 6


#: the catch's joint acceleration limits of the six-joint arm (the shipped arm's first six)
SIX_ACCELERATIONS = load_defaults("catch")["catch.max_acceleration"][:N]

@pytest.fixture(scope="module")
def six(tmp_path_factory):
    """The 6-joint URDF, its robot file, a 6-row DMP and the node parameters."""
    d = tmp_path_factory.mktemp("six_joints")
    urdf = resources.urdf_path().read_text()
    urdf, n = re.subn(r'<joint name="wam_j7" type="revolute">', '<joint name="wam_j7" type="fixed">', urdf)
    assert n == 1
    (d / "wam6.urdf").write_text(urdf)
    armature = load_defaults("robot")["armature"][:N]
    (d / "robot6.yaml").write_text(f"robot:\n  ros__parameters:\n    urdf: wam6.urdf\n    armature: {armature}\n")
    shipped = default_dmp()
    t, q, _, _ = shipped.rollout()
    dmp = DMP(n_joints=N, n_basis=shipped.n_basis, duration=shipped.duration, dt=shipped.dt).fit(t, q[:, :N])
    dmp.save(str(d / "dmp6.yaml"))
    sim_cfg, torque_cfg = load_defaults("sim"), load_defaults("torque")
    start = sim_cfg["start_posture"][:N]
    kp, kd = torque_cfg["kp"][:N], torque_cfg["kd"][:N]
    robot_file = str(d / "robot6.yaml")
    (d / "params.yaml").write_text(
        f"sim:\n  ros__parameters:\n    robot_config: {robot_file}\n    start_posture: {start}\n"
        f"torque:\n  ros__parameters:\n    robot_config: {robot_file}\n    kp: {kp}\n    kd: {kd}\n"
        f"dmp:\n  ros__parameters:\n    robot_config: {robot_file}\n    dmp_file: {d / 'dmp6.yaml'}\n"
        f"    catch:\n      max_acceleration: {SIX_ACCELERATIONS}\n")
    return {"dir": d, "robot_file": robot_file, "dmp": dmp, "start": start, "kp": kp, "kd": kd,
            "params": str(d / "params.yaml")}


def direct_episode(six, catch="none"):
    """The six-joint episode on the direct path, with the catch the dmp node of ``six["params"]``
    runs (its accelerations for six joints) or without one."""
    robot = robot_from_file(six["robot_file"])
    sim = BallCupSim({"start_posture": six["start"]}, robot=robot)
    ctrl = InverseDynamics(robot, kp=six["kp"], kd=six["kd"])
    policy = six["dmp"]
    if catch != "none":
        from ballcup_ros.task.catch import CatchingPolicy, catch_settings
        policy = CatchingPolicy(policy, catch_settings({"max_acceleration": SIX_ACCELERATIONS}))
    return DirectRobot(sim, ctrl).run(policy)


def test_the_description_has_six_joints(six):
    robot = robot_from_file(six["robot_file"])
    assert robot.n_joints == N and robot.joint_names == [f"wam_j{i}" for i in range(1, 7)]
    assert InverseDynamics(robot, kp=six["kp"], kd=six["kd"]).model.nq == N
    assert BallCupSim({"robot_config": six["robot_file"], "start_posture": six["start"]}).model.nu == N


def test_a_short_episode_runs_directly_on_six_joints(six):
    rec = direct_episode(six)
    assert rec.q.shape[1] == N and rec.q_ref.shape[1] == N
    t, q_ref, _, _ = six["dmp"].rollout()
    rms = np.sqrt(np.mean((rec.q[:len(t)] - q_ref) ** 2))
    assert rms < 0.05, rms                              # the arm tracks its reference
    assert np.ptp(rec.ball_pos[:, 2]) > 0.05            # and the ball moved with it


def test_seven_joint_values_are_refused_on_six(six):
    robot = robot_from_file(six["robot_file"])
    with pytest.raises(ParameterError, match="6 angles"):
        BallCupSim(robot=robot)                         # the shipped 7-joint start posture
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        InverseDynamics(robot)                          # the shipped 7 gains


@pytest.mark.ros
def test_the_same_episode_over_topics(six, free_domain_id):
    from _graph import ComposedGraph

    from ballcup_ros.ros.clients.dmp_episode_client import RosRobot
    g = ComposedGraph(["--params-file", six["params"]], domain_id=free_domain_id)
    try:
        names = robot_from_file(six["robot_file"]).joint_names
        robot = RosRobot(g.client, g.executor, names, six["dmp"].n_basis)
        robot.wait_for_robot(15)
        ros = robot.run(six["dmp"].weights)
        direct = direct_episode(six, catch="model")
        assert ros.q.shape[1] == N and len(ros) == len(direct)
        np.testing.assert_array_equal(ros.q, direct.q)
        np.testing.assert_allclose(ros.ball_pos, direct.ball_pos, rtol=0, atol=1e-9)
    finally:
        g.close()
