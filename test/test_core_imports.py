"""The foundation's core imports and works without rclpy (ROS 2 stays in ballcup_ros.ros.nodes).

Each check runs in a fresh interpreter where ``import rclpy`` raises ImportError
(``sys.modules['rclpy'] = None``). CORE_MODULES lists every module below ``ros/``.
"""
from __future__ import annotations

import sys

import pytest

from test_architecture import GRAPH

pytestmark = pytest.mark.process

#: every module below the ros layer (from the package's files, so a new one is checked too),
#: the lazy top level and the DDS defaults the entry points apply before rclpy starts
CORE_MODULES = ["ballcup_ros", "ballcup_ros.ros.executables", "ballcup_ros.ros.dds",
                "ballcup_ros.ros.interfaces"] + sorted(
    m for m in GRAPH if m != "ballcup_ros" and m.split(".")[1] not in ("ros", "__main__"))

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
