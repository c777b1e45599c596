"""The foundation's core imports and works without rclpy (ROS 2 stays in ballcup_ros.ros.nodes).

Each check runs in a fresh interpreter where ``import rclpy`` raises ImportError
(``sys.modules['rclpy'] = None``). Add new core modules to CORE_MODULES.
"""
from __future__ import annotations

import sys

import pytest

#: modules that must import without rclpy (extend as the core grows)
CORE_MODULES = [
    "ballcup_ros",
    "ballcup_ros.ros.executables",
    "ballcup_ros.ros.dds",
    "ballcup_ros.common.resources",
    "ballcup_ros.common.params",
    "ballcup_ros.sim.config",
    "ballcup_ros.robot.cup",
    "ballcup_ros.sim.model",
    "ballcup_ros.sim.simulator",
    "ballcup_ros.robot.dynamics",
    "ballcup_ros.motion.dmp",
    "ballcup_ros.task.reward",
    "ballcup_ros.learning.policy_search",
    "ballcup_ros.learning.power",
    "ballcup_ros.learning.reinforce",
    "ballcup_ros.learning.enac",
    "ballcup_ros.learning.erwr",
    "ballcup_ros.learning.finite_differences",
    "ballcup_ros.learning.cmaes",
    "ballcup_ros.task.episode",
    "ballcup_ros.learning.loop",
    "ballcup_ros.io.reporting",
    "ballcup_ros.io.bag",
    "ballcup_ros.motion.min_jerk",
    "ballcup_ros.robot.joint_map",
    "ballcup_ros.robot.description",
    "ballcup_ros.io.replay",
    "ballcup_ros.learning.resume",
    "ballcup_ros.io.render",
    "ballcup_ros.task.ballistic",
    "ballcup_ros.robot.kinematics",
    "ballcup_ros.learning.sarsa",
    "ballcup_ros.learning.swingup",
    "ballcup_ros.robot.safety",
    "ballcup_ros.io.monitor",
]

_BLOCK_RCLPY = "import sys\nsys.modules['rclpy'] = None   # any import of rclpy fails\n"
_NO_RCLPY_LOADED = ("loaded = sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'"
                    " and sys.modules[m] is not None)\n"
                    "assert not loaded, loaded\n")


@pytest.mark.parametrize("module", CORE_MODULES)
def test_core_module_imports_without_rclpy(spawn, module):
    code = _BLOCK_RCLPY + f"import importlib\nimportlib.import_module({module!r})\n" \
        + _NO_RCLPY_LOADED + "print('OK')\n"
    child = spawn.run([sys.executable, "-c", code], name=module, timeout=120)
    assert child.returncode == 0 and "OK" in child.stdout(), child.output()


def test_sim_and_inverse_dynamics_work_without_rclpy(spawn):
    code = _BLOCK_RCLPY + (
        "from ballcup_ros.sim.simulator import BallCupSim\n"
        "from ballcup_ros.robot.dynamics import InverseDynamics\n"
        "sim, ctrl = BallCupSim(), InverseDynamics()\n"
        "sim.step(ctrl.gravity(sim.q))\n"
    ) + _NO_RCLPY_LOADED + "print('OK')\n"
    child = spawn.run([sys.executable, "-c", code], timeout=120)
    assert child.returncode == 0 and "OK" in child.stdout(), child.output()
