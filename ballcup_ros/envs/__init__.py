"""Gymnasium environments of the task (``gymnasium`` from PyPI, pinned in requirements.txt).

Importing this package registers them (``import ballcup_ros`` does not import gymnasium):

===================================  =============================================================
``ballcup_ros/BallInCup-v0``          episodic: one step = one movement, action = the DMP's
                                      weights (:mod:`ballcup_ros.envs.episodic`)
``ballcup_ros/BallInCupStep-v0``      step-based: one step = one 2 ms control tick, action = joint
                                      accelerations or torques (:mod:`ballcup_ros.envs.step`)
``ballcup_ros/BallInCupRos-v0``       the episodic one driving a ROS 2 graph, the simulated one or
                                      a real arm (:mod:`ballcup_ros.ros.gym_env`)
``ballcup_ros/BallInCupStepRos-v0``   the step-based one on the lockstep simulated graph
===================================  =============================================================

In a fresh interpreter, without importing anything first, name the module in the id as
Gymnasium 1.x does for third-party packages (it dropped its entry-point plugins in 1.0):
``gymnasium.make("ballcup_ros.envs:ballcup_ros/BallInCup-v0")``.
"""
from __future__ import annotations

from gymnasium.envs.registration import register, registry

__all__ = ["ENV_IDS"]

#: id -> entry point
ENV_IDS = {
    "ballcup_ros/BallInCup-v0": "ballcup_ros.envs.episodic:BallInCupEnv",
    "ballcup_ros/BallInCupStep-v0": "ballcup_ros.envs.step:BallInCupStepEnv",
    "ballcup_ros/BallInCupRos-v0": "ballcup_ros.ros.gym_env:BallInCupRosEnv",
    "ballcup_ros/BallInCupStepRos-v0": "ballcup_ros.ros.gym_env:BallInCupStepRosEnv",
}

for _id, _entry in ENV_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point=_entry)
