"""The Gymnasium environments over ROS 2: ``ballcup_ros/BallInCupRos-v0``, the episodic
environment (:mod:`ballcup_ros.envs.episodic`) driving a ROS 2 graph - the simulated arm in
lockstep, composed in this process (``use_sim=True``, the default, on a DDS domain of its own),
or a running graph (``use_sim=False``: a real arm's driver, motion capture and the ``dmp`` and
``torque`` nodes, or ``control_graph``) - and ``ballcup_ros/BallInCupStepRos-v0``, the
step-based environment (:mod:`ballcup_ros.envs.step`) on the composed lockstep sim only.

Observation, action, reward and info are the direct environment's (the table in
:mod:`ballcup_ros.envs.episodic`). ``reset()`` brings the robot to the start (``/sim/reset``;
on a real arm ``/dmp/goto_start`` and the operator's Enter, or ``unattended``) and observes the
measured joints and ball; ``step(action)`` runs the movement through the episode client the
learner uses (:class:`ballcup_ros.ros.clients.dmp_episode_client.RosRobot`), the weights
checked against the robot's limits first: a refused action returns reward 0 with
``info["refused"]`` and does not move the robot. With the lockstep sim it returns what the
direct environment returns for the same actions, bit for bit; perturbations are the sim node's
business (its parameters), not this environment's.

The step-based one answers each state with the reference of the agent's acceleration
(:class:`ballcup_ros.ros.clients.step_client.RosStepper`, the lockstep protocol of the SARSA
client) and returns what the direct step environment returns for the same actions. A real
arm does not wait for each answer, so over ROS on a real arm only the episodic variant is
offered.

Each environment initialises a ROS context of its own (its node and, with ``use_sim``, the sim,
torque and dmp nodes on one executor); close it with :meth:`close`.
"""
from __future__ import annotations

from typing import Optional

import gymnasium as gym
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

from ballcup_ros.envs.episodic import DEFAULT_WEIGHT_BOUND, BallInCupEnv
from ballcup_ros.envs.step import DEFAULT_FLOOR_HEIGHT, BallInCupStepEnv
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.description import robot_description
from ballcup_ros.robot.kinematics import CupKinematics
from ballcup_ros.robot.safety import LimitCheck
from ballcup_ros.ros.clients.dmp_episode_client import RobotTimeout, RosRobot
from ballcup_ros.ros.clients.step_client import RosStepper
from ballcup_ros.ros.dds import apply_dds_defaults
from ballcup_ros.ros.learner_support import operator_confirmation
from ballcup_ros.ros.logic.tick_health import is_tracking_fault
from ballcup_ros.ros.nodes import dmp_node, sim_node, torque_node
from ballcup_ros.task.catch.settings import catch_settings

__all__ = ["BallInCupRosEnv", "BallInCupStepRosEnv", "RosGraph"]


class RosGraph:
    """A ROS context of its own with the environment's node and, with ``use_sim``, the sim,
    torque and dmp nodes composed on one executor (at most one such graph per process: two
    would share the DDS domain).

    Parameters
    ----------
    use_sim : bool
        Compose the simulated arm (lockstep) on a private DDS domain, or join the running graph
        on the environment's ``ROS_DOMAIN_ID``.
    catch : CatchSettings, optional
        The composed dmp node's catch (default its shipped one).
    """

    _composed: Optional["RosGraph"] = None

    def __init__(self, use_sim: bool, catch=None):
        if use_sim and RosGraph._composed is not None:
            raise RuntimeError("an environment with use_sim=True is already open in this process (its "
                               "simulated graph would share the DDS domain): close it first, or use a "
                               "process per environment")
        self.use_sim = bool(use_sim)
        apply_dds_defaults(private_domain=self.use_sim)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.nodes, self.executor = [], None
        if self.use_sim:
            RosGraph._composed = self
        try:
            self.node = rclpy.create_node("gym_env", context=self.context)
            self.nodes.append(self.node)
            if self.use_sim:
                own = {"use_global_arguments": False, "context": self.context}
                catch_params = [] if catch is None else [Parameter(k, value=v) for k, v in catch.as_parameters().items()]
                self.nodes += [sim_node.make_node(**own), torque_node.make_node(**own),
                               dmp_node.make_node(**own, parameter_overrides=catch_params)]
            self.executor = EventsExecutor(context=self.context)
            for n in self.nodes:
                self.executor.add_node(n)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Destroy the nodes, shut the executor and the context down (idempotent)."""
        for n in self.nodes:
            try:
                n.destroy_node()
            except Exception:  # noqa: BLE001 - keep tearing down
                pass
        self.nodes = []
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
            self.executor = None
        if self.context is not None:
            self.context.try_shutdown()
            self.context = None
        if RosGraph._composed is self:
            RosGraph._composed = None


class BallInCupRosEnv(BallInCupEnv):
    """The episodic environment over ROS 2 topics (see the module docstring).

    Parameters
    ----------
    use_sim : bool
        Compose the simulated arm (sim, torque, dmp nodes, lockstep) in this process on a
        private DDS domain (True), or use the running graph on the environment's
        ``ROS_DOMAIN_ID`` (False).
    relative, weight_bound, dmp, crossing_offset, catch, render_mode :
        As :class:`~ballcup_ros.envs.episodic.BallInCupEnv`. ``dmp`` must be the one the dmp
        node runs (its start, goal and duration; the shipped one by default); so must ``catch``
        (with ``use_sim=False`` the running dmp node's catch is checked at every movement).
    robot_timeout : float
        s to wait for the robot's first joint states.
    episode_timeout : float
        s an episode may take.
    unattended, unattended_wait :
        A real arm without an operator: wait ``unattended_wait`` s after the return to the start
        instead of asking for Enter on stdin (the learner's parameters of the same names).
    max_late_share : float
        A realtime movement with more of its ticks late or stale than this share, or with a
        safety stop (its /torque/health), is a tracking fault: reward 0, ``truncated`` True,
        ``info["tracking_fault"]`` says why (the learner's ``health.max_late_share``).
    """

    def __init__(self, *, use_sim: bool = True, relative: bool = True,
                 weight_bound: float = DEFAULT_WEIGHT_BOUND, dmp: Optional[DMP] = None,
                 crossing_offset: Optional[float] = None, render_mode: Optional[str] = None,
                 robot_timeout: float = 30.0, episode_timeout: float = 60.0,
                 unattended: bool = False, unattended_wait: float = 10.0, catch="model",
                 max_late_share: float = 0.05):
        super().__init__(relative=relative, weight_bound=weight_bound, dmp=dmp,
                         crossing_offset=crossing_offset, render_mode=render_mode, catch=catch)
        self.episode_timeout = float(episode_timeout)
        if not 0.0 <= max_late_share <= 1.0:
            raise ValueError(f"max_late_share must be in [0, 1], got {max_late_share!r}")
        self.max_late_share = float(max_late_share)
        self.robot_model = robot_description()
        self.check = LimitCheck(self.dmp, self.robot_model)
        self.catch = catch_settings(catch)
        self.graph = RosGraph(use_sim, self.catch)
        try:
            self.client = RosRobot(self.graph.node, self.graph.executor, self.robot_model.joint_names,
                                   self.dmp.n_basis, self.dmp.dt,
                                   confirm_reset=operator_confirmation(unattended, unattended_wait),
                                   cup_from_q=CupKinematics(robot=self.robot_model).rim_path)
            self.client.expected_catch = self.catch
            self.client.wait_for_robot(robot_timeout)
        except BaseException:
            self.close()
            raise
        self._reset_info: Optional[dict] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Bring the robot to the start and observe it; ``seed`` seeds ``np_random`` only (the
        graph's randomness is its nodes' own)."""
        gym.Env.reset(self, seed=seed)
        try:
            self._reset_info = self.client.reset()
            q, ball = self.client.start_observation()
        except RobotTimeout as exc:
            raise RuntimeError(f"the robot did not come back to the start: {exc}") from None
        self._obs = np.concatenate([q, ball])
        self._last_record, self._last_tick = None, None
        return self._obs.copy(), {"episode_params": {}, "reset": self._reset_info}

    def _run(self, weights: np.ndarray):
        self.check(weights)                                 # TrajectoryRejected: nothing moves
        info, self._reset_info = self._reset_info, None
        return self.client.run(weights, timeout=self.episode_timeout, reset_info=info)

    def _cup(self):
        return self.robot_model.cup

    def _tracking_fault(self, record) -> Optional[str]:
        return is_tracking_fault(record.info.get("health"), self.max_late_share)

    def close(self):
        super().close()
        if getattr(self, "graph", None) is not None:
            self.graph.close()


class BallInCupStepRosEnv(BallInCupStepEnv):
    """The step-based environment on the lockstep simulated graph composed in this process
    (acceleration control, plain or residual; see the module docstring).

    Parameters
    ----------
    residual, max_acceleration, dmp, floor_height, crossing_offset, render_mode :
        As :class:`~ballcup_ros.envs.step.BallInCupStepEnv`.
    robot_timeout : float
        s to wait for the graph's first joint states.
    step_timeout : float
        s to wait for each next state.
    """

    def __init__(self, *, residual: bool = False, max_acceleration=None, dmp: Optional[DMP] = None,
                 floor_height: float = DEFAULT_FLOOR_HEIGHT, crossing_offset: Optional[float] = None,
                 render_mode: Optional[str] = None, robot_timeout: float = 30.0, step_timeout: float = 10.0):
        super().__init__(residual=residual, max_acceleration=max_acceleration, dmp=dmp,
                         floor_height=floor_height, crossing_offset=crossing_offset, render_mode=render_mode)
        self.graph = RosGraph(use_sim=True)
        try:
            self.stepper = RosStepper(self.graph.node, self.graph.executor, self.sim.robot.joint_names,
                                      self.sim.dt, self.max_ticks, timeout=step_timeout)
            self.stepper.wait_for_robot(robot_timeout)
        except BaseException:
            self.close()
            raise

    def close(self):
        super().close()
        if getattr(self, "graph", None) is not None:
            self.graph.close()
