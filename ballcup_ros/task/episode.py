"""One episode of a DMP on the robot, and its score - the one episode implementation.

An episode is: reset the robot, stream the DMP's reference tick by tick through the
inverse-dynamics controller (the movement, then ``settle_time`` of holding the final
posture), record joint states and the ball and cup poses at every tick, score the
recording with the rim reward. Two transports run it:

* :class:`DirectRobot` (here, no ROS): BallCupSim + InverseDynamics in one loop - for
  tests, benchmarks and ``learn()``;
* ``ballcup_ros.ros.clients.dmp_episode_client.RosRobot``: the same steps over ROS 2 topics, through the
  ``sim``/``dmp``/``torque`` nodes or a real arm.

Both return an :class:`EpisodeRecord`; :func:`evaluate` turns any record - also one read
back from an MCAP bag - into an :class:`EpisodeResult`.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Optional

import numpy as np

from ballcup_ros.common import resources
from ballcup_ros.common.params import load_defaults
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.cup import CupGeometry
from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.robot.safety import SafetyLimits, TrajectoryRejected, check_trajectory
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.task.catch.policy import CatchingPolicy
from ballcup_ros.task.catch.source import CatchingDMPSource
from ballcup_ros.task.coupled import CoupledDMPSource, CoupledPolicy
from ballcup_ros.task.episode_record import EpisodeRecord
from ballcup_ros.task.reward import EpisodeScore, score_episode
from ballcup_ros.task.runner import TrajectorySource, run_episode

__all__ = ["EpisodeRecord", "EpisodeResult", "DirectRobot", "evaluate", "rollout",
           "default_dmp", "default_settle_time", "default_crossing_offset"]




@dataclass
class EpisodeResult:
    """Score of one episode.

    Attributes
    ----------
    reward : float
        The rim reward exp(-alpha d^2) at the first downward rim crossing, else 0.
    success : bool
        The ball is in the cup throughout the last 0.5 s.
    t_c : float or None
        Time (s) of the first downward rim crossing.
    miss_distance : float or None
        In-plane distance (m) between ball and rim centre at t_c.
    record : EpisodeRecord
    score : EpisodeScore
    """

    reward: float
    success: bool
    t_c: Optional[float]
    miss_distance: Optional[float]
    record: EpisodeRecord
    score: EpisodeScore

    @property
    def ball_path(self) -> np.ndarray:
        return self.record.ball_pos

    @property
    def cup_path(self) -> np.ndarray:
        return self.record.cup_pos


def evaluate(record: EpisodeRecord, cup: CupGeometry,
             crossing_offset: float | None = None) -> EpisodeResult:
    """Score a recorded episode from its poses alone (rim reward, success).

    ``crossing_offset`` (m): height of the crossing plane above the rim plane (see
    :func:`ballcup_ros.task.reward.rim_reward`); None = :func:`default_crossing_offset`.
    """
    if crossing_offset is None:
        crossing_offset = default_crossing_offset()
    score = score_episode(record.t, record.ball_pos, record.cup_pos, record.cup_axis, cup,
                          crossing_offset=crossing_offset)
    c = score.crossing
    return EpisodeResult(reward=float(score.reward), success=bool(score.success), t_c=c.t_c,
                         miss_distance=c.miss_distance, record=record, score=score)


def default_settle_time() -> float:
    """The shipped settle time (s) after a movement (``config/dmp.yaml``)."""
    return float(load_defaults("dmp")["settle_time"])


@lru_cache(maxsize=1)
def default_crossing_offset() -> float:
    """The shipped height (m) of the reward's crossing plane above the rim plane
    (``config/learner.yaml``: ``crossing_offset``, the ball radius: the ball passes the rim
    when its lowest point does)."""
    return float(load_defaults("learner")["crossing_offset"])


def default_dmp() -> DMP:
    """The shipped initial DMP (imitated from the shipped demonstration)."""
    return DMP.load(resources.data_path("initial_dmp.yaml"))


class DirectRobot:
    """The episode on BallCupSim through InverseDynamics, in one Python loop (no ROS).

    Parameters
    ----------
    sim : BallCupSim, optional
        Default: a new one with the shipped configuration.
    controller : InverseDynamics, optional
        Default: built for the same sim configuration.
    settle_time : float, optional
        s of holding the final posture after the movement (default ``config/dmp.yaml``).
    limits : SafetyLimits, optional
        A movement breaking them is not run (:class:`ballcup_ros.robot.safety.TrajectoryRejected`),
        as the ``dmp`` node refuses it; default the URDF's with the ``position_margin`` and
        ``velocity_margin`` of ``config/dmp.yaml``. The feed-forward torques are checked with ``controller``.
    """

    #: most control ticks of a reference source that does not say how many it needs (200 s)
    MAX_TICKS = 100_000

    def __init__(self, sim=None, controller=None, settle_time: float | None = None,
                 limits=None):
        self.sim = sim if sim is not None else BallCupSim()
        self.controller = controller if controller is not None else InverseDynamics(self.sim.robot)
        self.settle_time = default_settle_time() if settle_time is None else float(settle_time)
        if limits is None:
            dmp_defaults = load_defaults("dmp")
            limits = SafetyLimits.from_urdf(self.sim.robot.urdf_path,
                                            margin=float(dmp_defaults["position_margin"]),
                                            velocity_fraction=float(dmp_defaults["velocity_margin"]))
        self.limits = limits
        if self.settle_time < 0:
            raise ValueError(f"settle_time must be >= 0 s, got {self.settle_time}")
        self._kinematics = None

    @property
    def kinematics(self):
        """The rim kinematics of the controller's model (CupKinematics), built when a catch
        first needs it."""
        if self._kinematics is None:
            from ballcup_ros.robot.kinematics import CupKinematics
            self._kinematics = CupKinematics(self.controller)
        return self._kinematics

    @property
    def cup_geometry(self) -> CupGeometry:
        return self.sim.cup_geometry

    def run(self, policy) -> EpisodeRecord:
        """Reset, run ``policy`` and return the recording: a DMP (its rollout, then the settle
        time), a CatchingPolicy (the DMP's swing-up and the model-based catch,
        :mod:`ballcup_ros.task.catch`), a CoupledPolicy (the DMP closed over the ball,
        :mod:`ballcup_ros.task.coupled`) or any reference source (:mod:`ballcup_ros.task.runner`;
        at most ``MAX_TICKS`` ticks unless it says how many).

        Raises
        ------
        ballcup_ros.robot.safety.TrajectoryRejected
            The movement would break a limit (checked on the whole rollout first; the robot
            does not move).
        """
        sim, ctrl = self.sim, self.controller
        coupled = policy if isinstance(policy, CoupledPolicy) else None
        catching = policy if isinstance(policy, CatchingPolicy) else None
        if coupled is not None:
            policy = coupled.dmp
        if catching is not None:
            policy = catching.dmp
        if not isinstance(policy, DMP):
            return run_episode(sim, ctrl, policy, max_ticks=getattr(policy, "n_ticks", self.MAX_TICKS))
        dmp = policy
        if abs(dmp.dt - sim.dt) > 1e-12:
            raise ValueError(f"dmp.dt = {dmp.dt} s differs from the control period {sim.dt} s")
        t_ref, q_ref, qd_ref, qdd_ref = dmp.rollout()
        violations = check_trajectory(t_ref, q_ref, qd_ref, self.limits, qdd=qdd_ref, dynamics=ctrl)
        if violations:
            raise TrajectoryRejected(violations)
        settle = int(round(self.settle_time / sim.dt))
        if catching is not None and catching.catch.active:
            source = CatchingDMPSource(q_ref, qd_ref, qdd_ref, settle, catching.catch, self.kinematics,
                                       self.limits, sim.dt)
            return run_episode(sim, ctrl, source)
        if coupled is not None:
            source = CoupledDMPSource(coupled, settle, limits=self.limits)
        else:
            source = TrajectorySource(q_ref, qd_ref, qdd_ref, settle)
        return run_episode(sim, ctrl, source)



def rollout(dmp: DMP | None = None, sim=None, seed: int | None = None,
            crossing_offset: float | None = None, catch=None) -> EpisodeResult:
    """Run one episode of ``dmp`` on the simulated arm, directly (no ROS), and score it.

    Parameters
    ----------
    dmp : DMP, optional
        Default: the shipped initial DMP imitated from the shipped demonstration.
    sim : BallCupSim, optional
        Default: a new simulator with the shipped configuration; with ``seed`` given,
        perturbations enabled and seeded by it.
    seed : int, optional
        Seed of the simulator's perturbations (ignored when ``sim`` is given).
    crossing_offset : float, optional
        Height (m) of the reward's crossing plane above the rim plane: None = the learner's
        default (the ball radius, :func:`default_crossing_offset`); 0.0 = the rim plane itself
        (the seed's r(t_c) with the ball centre, as the demonstration's miss is quoted).
    catch : "model", "none" or mapping, optional
        The catch to run the policy with (:func:`ballcup_ros.task.catch.with_catch`); None: the
        policy's own (a CatchingPolicy's, e.g. ``history.policy``; none for a bare DMP).

    Returns
    -------
    EpisodeResult
        ``.reward``, ``.success``, ``.t_c``, ``.miss_distance``, ``.ball_path``, ``.cup_path``.
    """
    if sim is None:
        sim = (BallCupSim() if seed is None else
               BallCupSim({"perturbation": {"enabled": True}}, rng=np.random.default_rng(seed)))
    robot = DirectRobot(sim)
    policy = dmp if dmp is not None else default_dmp()
    if catch is not None:
        from ballcup_ros.task.catch.policy import with_catch
        policy = with_catch(policy, catch)
    return evaluate(robot.run(policy), robot.cup_geometry, crossing_offset)
