"""The one robot description: URDF joints and limits, armature and the cup from
config/robot.yaml feed MuJoCo, Pinocchio and the nodes alike; bad values and moved names are
refused naming the parameter."""
import numpy as np
import pytest

from ballcup_ros import BallCupSim, InverseDynamics, RobotDescription
from ballcup_ros.common.params import ParameterError
from ballcup_ros.robot.description import joint_limits, load_robot_config, robot_description
from ballcup_ros.sim.config import load_sim_config


def test_joint_names_and_count_come_from_the_urdf():
    robot = robot_description()
    assert robot.joint_names == list(joint_limits().names) and robot.n_joints == 7
    assert robot.armature.shape == (7,) and robot.cup.mass == 0.13


def test_sim_and_controller_are_built_from_the_same_description():
    sim, ctrl = BallCupSim(), InverseDynamics()
    assert sim.robot is ctrl.robot is robot_description()      # the shipped one, cached
    np.testing.assert_array_equal(sim.model.dof_armature[:7], ctrl.model.armature)
    cup = sim.model.body("cup")
    assert cup.mass[0] == ctrl.robot.cup.inertia()[0]


def test_a_changed_cup_reaches_sim_and_controller():
    robot = robot_description({"cup": {"mass": 0.2}})
    assert isinstance(robot, RobotDescription) and robot.cup.mass == 0.2
    sim, ctrl = BallCupSim(robot=robot), InverseDynamics(robot)
    assert sim.model.body("cup").mass[0] == pytest.approx(0.2)
    nominal_ctrl, nominal_sim = InverseDynamics(), BallCupSim(robot=robot)
    for _ in range(100):                   # 0.2 s of gravity compensation
        sim.step(ctrl.gravity(sim.q))
        nominal_sim.step(nominal_ctrl.gravity(nominal_sim.q))
    assert np.abs(sim.qd).max() < 1e-4                 # the matching model holds the arm
    assert np.abs(nominal_sim.qd).max() > 0.1          # the shipped cup's model does not


@pytest.mark.parametrize("overrides, name", [
    ({"armature": [0.1] * 6}, "armature"),
    ({"armature": [0.1] * 6 + [-1.0]}, "armature"),
    ({"cup": {"mass": -1.0}}, "cup.mass"),
    ({"urdf": "/nonexistent/arm.urdf"}, "urdf"),
    ({"colour": "red"}, "colour"),
])
def test_bad_robot_values_are_refused_naming_them(overrides, name):
    with pytest.raises(ParameterError) as err:
        load_robot_config(overrides)
    assert err.value.name == name


@pytest.mark.parametrize("overrides, name", [
    ({"armature": [0.1] * 7}, "armature"),
    ({"cup": {"mass": 0.2}}, "cup.mass"),
    ({"joint_names": ["a"] * 7}, "joint_names"),
])
def test_names_that_left_the_sim_config_name_their_new_place(overrides, name):
    with pytest.raises(ParameterError, match="moved to") as err:
        load_sim_config(overrides)
    assert err.value.name == name
    assert "robot.yaml" in str(err.value) or "URDF" in str(err.value)


def test_the_start_posture_must_have_one_angle_per_joint():
    with pytest.raises(ParameterError, match="7 angles"):
        load_sim_config({"start_posture": [0.0] * 6})


@pytest.mark.process
def test_the_public_api_is_exported_lazily(spawn):
    import sys
    code = ("import sys, ballcup_ros\n"
            "heavy = [m for m in ('mujoco', 'pinocchio', 'rclpy') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "from ballcup_ros import BallCupSim, InverseDynamics, DMP, PoWER, learn, rollout\n"
            "print('OK')\n")
    child = spawn.run([sys.executable, "-c", code], timeout=120)
    assert child.returncode == 0 and "OK" in child.stdout(), child.output()
