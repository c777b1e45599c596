"""ballcup_ros: robot ball-in-a-cup learning (Kober & Peters) on ROS 2 Jazzy.

The algorithm core (``sim``, ``dynamics``, ``dmp``, ``power``, ``reward``, ``episode``, ``learning``)
imports without rclpy; the ROS 2 nodes live in ``ballcup_ros.ros.nodes``.
Heavy submodules are imported lazily, so ``import ballcup_ros`` stays cheap.
"""
from __future__ import annotations

import importlib
import os
import sys

# MuJoCo picks its OpenGL backend when it is first imported, and any module of the package can
# be the first to import it: offscreen EGL (what the episode renderer needs without a display)
# is the default unless the user set MUJOCO_GL.
if "mujoco" not in sys.modules:
    os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

_LAZY = {
    # name -> module that defines it
    "BallCupSim": "ballcup_ros.sim.simulator",
    "InverseDynamics": "ballcup_ros.robot.dynamics",
    "rollout": "ballcup_ros.task.episode",
    "learn": "ballcup_ros.learning.loop",
    "DMP": "ballcup_ros.motion.dmp",
    "PoWER": "ballcup_ros.learning.power",
    "RobotDescription": "ballcup_ros.robot.description",
}


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ballcup_ros' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
