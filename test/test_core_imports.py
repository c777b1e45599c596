"""The foundation's core imports and works without rclpy (ROS 2 stays in ballcup_ros.nodes).

Each check runs in a fresh interpreter where ``import rclpy`` raises ImportError
(``sys.modules['rclpy'] = None``). Add new core modules to CORE_MODULES.
"""
from __future__ import annotations

import sys

import pytest

#: modules that must import without rclpy (extend as the core grows)
CORE_MODULES = [
    "ballcup_ros",
    "ballcup_ros.executables",
    "ballcup_ros.ros_env",
    "ballcup_ros.resources",
    "ballcup_ros.params",
    "ballcup_ros.sim_config",
    "ballcup_ros.toy",
    "ballcup_ros.model",
    "ballcup_ros.sim",
    "ballcup_ros.dynamics",
    "ballcup_ros.dmp",
    "ballcup_ros.reward",
    "ballcup_ros.policy_search",
    "ballcup_ros.power",
    "ballcup_ros.reinforce",
    "ballcup_ros.enac",
    "ballcup_ros.erwr",
    "ballcup_ros.finite_differences",
    "ballcup_ros.cmaes",
    "ballcup_ros.episode",
    "ballcup_ros.learning",
    "ballcup_ros.reporting",
    "ballcup_ros.bag",
    "ballcup_ros.goto",
    "ballcup_ros.joint_map",
    "ballcup_ros.robot",
    "ballcup_ros.replay",
    "ballcup_ros.resume",
    "ballcup_ros.render",
    "ballcup_ros.ballistic",
    "ballcup_ros.cartesian",
    "ballcup_ros.sarsa",
    "ballcup_ros.swingup",
    "ballcup_ros.safety",
    "ballcup_ros.monitor",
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
        "from ballcup_ros.sim import BallCupSim\n"
        "from ballcup_ros.dynamics import InverseDynamics\n"
        "sim, ctrl = BallCupSim(), InverseDynamics()\n"
        "sim.step(ctrl.gravity(sim.q))\n"
    ) + _NO_RCLPY_LOADED + "print('OK')\n"
    child = spawn.run([sys.executable, "-c", code], timeout=120)
    assert child.returncode == 0 and "OK" in child.stdout(), child.output()
