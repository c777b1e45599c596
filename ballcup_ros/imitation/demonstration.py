"""A synthetic, human-like ball-in-a-cup demonstration for the simulated arm (no rclpy).

The seed's demonstration is a person moving the arm in gravity compensation. The
simulated arm has no person, so this module plays one, the way a person would:

1. **Plan the cup's motion in task space** from an *imperfect model of the toy*. The
   cup's rim centre moves in the vertical x-z plane in front of the robot (the plane the
   start posture points into), its opening kept up, as a sum of minimum-jerk
   submovements - the classic description of human reaching (Flash & Hogan 1985;
   overlapping submovements, Flash & Henis 1991)::

       p(t) = p0 + sum_k D_k s((t - t_k) / T_k),   s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1]

   with onset ``t_k``, duration ``T_k`` and displacement ``D_k`` (x, z) of each
   submovement; the whole movement lasts at most :data:`MOVE_DURATION` (3 s) and starts
   and ends at rest. The plan's parameters are found by a derivative-free optimiser
   (:func:`cma_es`, CMA-ES from the ``cma`` package, seeded) that maximises the catch on the
   **planner's model of the toy** (:class:`PlannerToy`): the very MuJoCo cup, ball and
   string of ``config/sim.yaml``, but with the string length the planner *believes*
   (default :data:`BELIEVED_STRING_LENGTH` = 0.38 m instead of the nominal 0.40 m), the
   cup moved kinematically along the plan by a "hand" (no arm). The optimised plan
   catches the ball on that model; on the nominal toy it misses because of the mismatch.
2. **Map the cup path to joints** by inverse kinematics on the Pinocchio model of
   :class:`ballcup_ros.robot.dynamics.InverseDynamics` (:class:`CupIK`): position and
   orientation of the rim frame, a posture task towards the start posture in the null
   space, Newton steps with damped least squares at every 2 ms sample, within the URDF's
   joint limits.
3. **Add a person's variability**: smooth, low-amplitude random perturbations of every
   joint's path (:func:`smooth_noise`, seeded, zero at the start and the end) - the
   recording adds the sensors' noise (the sim's joint measurement noise) on top.
4. **Record** it "through the same path" as a kinesthetic teach-in: the joint path is
   streamed as the reference of the ``torque`` node (computed-torque mode, standing in for
   the person's hand) on the ``sim`` node, and ``/joint_states``, ``/ball/pose``,
   ``/cup/pose`` are recorded to MCAP by the ``teach_in`` recorder
   (``ballcup_ros.ros.nodes.make_demo``). :func:`track_direct` is the same execution without
   ROS (for checks and tests).

Everything is deterministic under the seed. See ``docs/imitation.md``.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

import cma
import mujoco
import mujoco.rollout
import numpy as np
import pinocchio as pin

from ballcup_ros.common import resources
from ballcup_ros.common.params import flatten
from ballcup_ros.imitation.fitting import fit_bag, read_demonstration, trim
from ballcup_ros.learning.cmaes import GeneratorRandn
from ballcup_ros.motion.cross_validation import cross_validate_n_basis
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.motion.min_jerk import min_jerk_profile
from ballcup_ros.robot.cup import restitution_to_dampratio
from ballcup_ros.robot.description import joint_limits
from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.sim import model as scene
from ballcup_ros.sim.config import load_sim_config
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.task.episode import rollout
from ballcup_ros.task.reward import rim_heights, score_episode
from ballcup_ros.task.runner import TrajectorySource, run_episode

__all__ = [
    "MOVE_DURATION", "REST_BEFORE", "REST_AFTER", "BELIEVED_STRING_LENGTH", "DT",
    "N_SUBMOVEMENTS", "CupPlan", "plan_from_vector", "PlannerToy", "ToyOutcome",
    "plan_cost", "cma_es", "optimise_plan", "CupIK", "IKResult", "smooth_noise",
    "JointReference", "track_direct", "TrackResult", "Demonstration", "generate",
    "demonstration_from_plan", "nominal_recording_config",
]

DT = 0.002                    #: s, sampling of every path here (the 500 Hz control period)
MOVE_DURATION = 3.0           #: s, the movement lasts at most this long (the seed: ~3 s)
REST_BEFORE = 0.5             #: s at rest before the movement (the operator is ready)
REST_AFTER = 1.0              #: s at rest after it (holding the cup, the ball settles)
BELIEVED_STRING_LENGTH = 0.38  #: m, the planner's belief (the shipped demonstration's); the nominal toy has 0.40 m
N_SUBMOVEMENTS = 5            #: minimum-jerk submovements of a plan

#: bounds of one submovement's parameters: onset fraction, duration (s), dx, dz (m)
_SUB_LO = np.array([0.0, 0.20, -0.30, -0.30])
_SUB_HI = np.array([1.0, 1.00, 0.30, 0.30])
#: the rim may move within this box around its start (m, x and z)
WORKSPACE_LO = np.array([-0.35, -0.35])
WORKSPACE_HI = np.array([0.15, 0.20])
#: largest cup acceleration of a plan (m/s^2); a person's hand reaches 20-40 m/s^2
MAX_CUP_ACCELERATION = 30.0
#: planar joint ranges a plan must keep (rad): shoulder pitch, elbow (not near straight,
#: where the arm is singular), wrist pitch (URDF limits minus a margin)
#: fraction of the URDF's joint velocity limits a plan may use
SPEED_FRACTION = 0.9
PLANAR_LIMITS = {"wam_j2": (-1.9, 1.9), "wam_j4": (0.8, 2.6), "wam_j6": (-1.45, 1.45)}


# ============================================================================ the plan

@dataclass(frozen=True)
class CupPlan:
    """The cup's planned motion: a sum of minimum-jerk submovements of the rim centre.

    Parameters
    ----------
    onsets, durations : ndarray, (K,)
        Start time (s from the movement start) and duration (s) of each submovement.
    displacements : ndarray, (K, 2)
        Displacement (m) of each submovement along world x and z.
    origin : ndarray, (3,)
        Rim centre at the start (m, world).
    rotation : ndarray, (3, 3)
        The cup's orientation, kept throughout (z out of the opening).
    """

    onsets: np.ndarray
    durations: np.ndarray
    displacements: np.ndarray
    origin: np.ndarray
    rotation: np.ndarray

    @property
    def end_time(self) -> float:
        """s: when the last submovement ends (the cup is at rest from then on)."""
        return float(np.max(self.onsets + self.durations))

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rim centre position (n, 3) m, velocity (n, 3) m/s, acceleration (n, 3) m/s^2 at
        times ``t`` (s from the movement start; before 0 and after the end: at rest)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u = (t[:, None] - self.onsets[None, :]) / self.durations[None, :]
        s, ds, dds = min_jerk_profile(u)
        inside = (u > 0.0) & (u < 1.0)
        ds, dds = ds * inside, dds * inside
        d2 = np.zeros((len(t), 3))
        v2, a2 = np.zeros_like(d2), np.zeros_like(d2)
        for axis, col in ((0, 0), (2, 1)):
            dk = self.displacements[:, col]
            d2[:, axis] = s @ dk
            v2[:, axis] = (ds / self.durations) @ dk
            a2[:, axis] = (dds / self.durations ** 2) @ dk
        return self.origin + d2, v2, a2

    def to_dict(self) -> dict:
        """JSON-serialisable description."""
        return {"onsets": self.onsets.tolist(), "durations": self.durations.tolist(),
                "displacements": self.displacements.tolist(), "origin": self.origin.tolist(),
                "rotation": self.rotation.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping) -> "CupPlan":
        """Inverse of :meth:`to_dict`."""
        return cls(np.asarray(d["onsets"], float), np.asarray(d["durations"], float),
                   np.asarray(d["displacements"], float).reshape(-1, 2),
                   np.asarray(d["origin"], float), np.asarray(d["rotation"], float))


def plan_from_vector(x, origin, rotation, move_duration: float = MOVE_DURATION) -> CupPlan:
    """A plan from the optimiser's vector ``x`` (K * 4 values in [0, 1], clipped).

    Each submovement is (onset fraction, duration, dx, dz) scaled to the bounds
    ``_SUB_LO .. _SUB_HI``; the onset is ``fraction * (move_duration - duration)`` so that
    every submovement ends within the movement.
    """
    x = np.clip(np.asarray(x, dtype=float).reshape(-1, 4), 0.0, 1.0)
    p = _SUB_LO + x * (_SUB_HI - _SUB_LO)
    durations = p[:, 1]
    onsets = p[:, 0] * (move_duration - durations)
    order = np.argsort(onsets, kind="stable")
    return CupPlan(onsets[order], durations[order], p[order, 2:4],
                   np.asarray(origin, float).copy(), np.asarray(rotation, float).copy())


# ============================================================================ the planner's toy

@dataclass
class ToyOutcome:
    """What happened to the ball in one simulated run (sampled every DT).

    Attributes
    ----------
    t : ndarray, (n,)   s from the start of the recording (rest, movement, rest).
    ball_pos, cup_pos, cup_axis : ndarray, (n, 3)   m / unit vector, world.
    reward, miss_distance, t_c, success
        As :func:`ballcup_ros.task.reward.score_episode` gives them.
    h_max : float
        Highest height (m) of the ball centre above the rim plane.
    first_contact : float or None
        Time (s) the ball first touched anything (cup, floor, arm), when known.
    in_cup_fraction : float or None
        Fraction of the samples from the rim crossing to the end with the ball in the cup.
    """

    t: np.ndarray
    ball_pos: np.ndarray
    cup_pos: np.ndarray
    cup_axis: np.ndarray
    reward: float
    miss_distance: Optional[float]
    t_c: Optional[float]
    success: bool
    h_max: float
    first_contact: Optional[float] = None
    in_cup_fraction: Optional[float] = None

    @property
    def clean(self) -> bool:
        """True when the ball crossed the rim plane before touching anything."""
        return self.t_c is not None and (self.first_contact is None or self.first_contact >= self.t_c)


def score_paths(t, ball_pos, cup_pos, cup_axis, cup, first_contact=None) -> ToyOutcome:
    """Score recorded ball and rim paths with the project's reward and success test."""
    sc = score_episode(t, ball_pos, cup_pos, cup_axis, cup)
    h = rim_heights(ball_pos, cup_pos, cup_axis)
    frac = None
    if sc.crossing.index is not None:
        frac = float(np.mean(sc.in_cup[sc.crossing.index + 1:]))
    return ToyOutcome(t=np.asarray(t), ball_pos=np.asarray(ball_pos), cup_pos=np.asarray(cup_pos),
                      cup_axis=np.asarray(cup_axis), reward=float(sc.reward),
                      miss_distance=sc.crossing.miss_distance, t_c=sc.crossing.t_c,
                      success=bool(sc.success), h_max=float(h.max()), first_contact=first_contact,
                      in_cup_fraction=frac)


class PlannerToy:
    """The planner's model of the toy: the project's MuJoCo cup, ball and string, with the
    cup moved by a "hand" along a :class:`CupPlan` (no arm).

    The cup body, the ball and the string tendon are built by the same code as the
    simulator's scene (``ballcup_ros.sim.model``) from a sim configuration with the planner's
    beliefs as overrides (e.g. ``{"string": {"length": 0.42}}``). The hand is a body on
    three slide joints with a huge armature (1e6 kg: the ball cannot push it), driven by
    actuators that apply ``M (a_plan + kp (x_plan - x) + kd (v_plan - v))`` - the plan's
    acceleration fed forward with a stiff PD (200 rad/s) - so the cup follows the plan to
    micrometres and the ball feels exactly the planned motion. Runs go through
    ``mujoco.rollout`` (C, several runs in parallel threads).

    Parameters
    ----------
    beliefs : mapping, optional
        Overrides of ``config/sim.yaml`` (toy parameters the planner believes).
    q0 : array_like, (7,), optional
        Arm posture that places the cup at the start (default: the start posture).
    """

    _OMEGA = 200.0      # rad/s, bandwidth of the hand's PD

    def __init__(self, beliefs: Mapping[str, Any] | None = None, q0=None):

        self.beliefs = dict(beliefs or {})
        cfg = load_sim_config(self.beliefs)
        self.config = cfg
        arm = BallCupSim()                       # nominal arm: only to place the hand
        arm.reset(q0)
        fid = arm.model.body("flange").id
        mujoco.mj_kinematics(arm.model, arm.data)
        flange_pos, flange_quat = arm.data.xpos[fid].copy(), arm.data.xquat[fid].copy()
        self.origin = arm.cup_pos
        self.rotation = arm.cup_orientation

        spec = mujoco.MjSpec()
        spec.option.timestep = cfg["physics_timestep"]
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        solref = [cfg["contact"]["timeconst"], restitution_to_dampratio(cfg["contact"]["restitution"])]
        friction = [cfg["contact"]["friction"], 0.005, 0.0001]
        floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                        size=[3, 3, 0.1])
        scene._as_obstacle(floor, solref, friction)
        hand = spec.worldbody.add_body(name="hand", pos=flange_pos)
        mass_hand = 1.0
        big = 1e6
        kp, kd = self._OMEGA ** 2, 2.0 * self._OMEGA
        for i, axis in enumerate(np.eye(3)):
            joint = hand.add_joint(name=f"hand_{'xyz'[i]}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
            joint.armature = big
            act = spec.add_actuator(name=f"hand_{'xyz'[i]}", target=f"hand_{'xyz'[i]}",
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            act.gainprm[0] = big
            act.biasprm[:3] = [0.0, -big * kp, -big * kd]
        hand.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], mass=mass_hand,
                      contype=0, conaffinity=0)
        hand.add_body(name="flange", quat=flange_quat)
        scene._add_cup(spec, arm.robot, solref, friction)
        scene._add_ball_and_string(spec, cfg, solref, friction)
        ball = spec.body("ball")
        ball.add_site(name="ball_touch", size=[cfg["ball"]["radius"] + 0.002, 0, 0])
        spec.add_sensor(name="ball_touch", type=mujoco.mjtSensor.mjSENS_TOUCH,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname="ball_touch")
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.n_substeps = int(round(DT / cfg["physics_timestep"]))
        self.cup = arm.robot.cup
        self.string_length = float(cfg["string"]["length"])
        self._kp, self._kd = kp, kd
        self._mj = mujoco
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        anchor = d.site_xpos[m.site("cup_anchor").id].copy()
        d.qpos[3:6] = anchor - [0.0, 0.0, self.string_length]
        d.qpos[6:10] = [1.0, 0.0, 0.0, 0.0]
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.initial_state = np.empty(mujoco.mj_stateSize(m, self._spec))
        mujoco.mj_getState(m, d, self.initial_state, self._spec)

    def controls(self, plan: CupPlan, n_steps: int, rest_before: float) -> np.ndarray:
        """Actuator inputs (n_steps, 3) that make the hand follow ``plan``."""
        t = np.arange(n_steps) * self.model.opt.timestep - rest_before
        p, v, a = plan.sample(t)
        return a + self._kp * (p - plan.origin) + self._kd * v

    def simulate(self, plan: CupPlan, rest_before: float = REST_BEFORE,
                 rest_after: float = REST_AFTER, move_duration: float = MOVE_DURATION) -> ToyOutcome:
        """Run the plan (rest, movement, rest) and score it."""
        return simulate_batch([self], [plan], rest_before, rest_after, move_duration)[0][0]


def simulate_batch(toys: Sequence[PlannerToy], plans: Sequence[CupPlan],
                   rest_before: float = REST_BEFORE, rest_after: float = REST_AFTER,
                   move_duration: float = MOVE_DURATION, datas: Sequence | None = None,
                   offsets: Sequence | None = None) -> list[list[ToyOutcome]]:
    """Every plan on every toy (toys of one scene differing in parameters only), by one
    ``mujoco.rollout`` call; ``datas`` (one MjData per thread) runs them in parallel.

    ``offsets`` (one per toy, None or ``(dp, dv, da)`` arrays (n_steps, 3) on the physics
    steps) add a perturbation to the hand's path on that toy (see :func:`path_wobble`).

    Returns
    -------
    list of lists
        ``out[i][j]``: plan i on toy j.
    """

    toy0 = toys[0]
    m0 = toy0.model
    h = m0.opt.timestep
    ns = toy0.n_substeps
    n = int(round((rest_before + move_duration + rest_after) / DT)) + 1
    n_steps = (n - 1) * ns
    ctrl = np.stack([toy0.controls(p, n_steps, rest_before) for p in plans])        # (P, S, 3)
    models = [toy.model for _ in plans for toy in toys]
    control = np.repeat(ctrl, len(toys), axis=0)
    for j, off in enumerate(offsets or ()):
        if off is not None:
            dp, dv, da = (np.asarray(a)[:n_steps] for a in off)
            control[j::len(toys)] += da + toy0._kp * dp + toy0._kd * dv
    init = np.stack([toy.initial_state for _ in plans for toy in toys])
    datas = list(datas) if datas else [toy0.data]
    state, sensor = mujoco.rollout.rollout(models, datas, init, control)
    nq = m0.nq
    t = np.arange(n) * DT
    out = []
    for i, plan in enumerate(plans):
        axis = plan.rotation[:, 2]
        row = []
        for j, toy in enumerate(toys):
            k = i * len(toys) + j
            qpos = state[k, ns - 1::ns, 1:1 + nq]                                   # after each tick
            hand = np.vstack([np.zeros(3), qpos[:, 0:3]])
            ball = np.vstack([toy.initial_state[1 + 3:1 + 6], qpos[:, 3:6]])
            touch = np.nonzero(sensor[k, :, 0] > 0.0)[0]
            first = float((touch[0] + 1) * h) if touch.size else None
            row.append(score_paths(t, ball, plan.origin + hand, np.broadcast_to(axis, (n, 3)),
                                   toy.cup, first))
        out.append(row)
    return out


def path_wobble(rng: np.random.Generator, n_steps: int, h: float, amplitude: float,
                correlation_time: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth random perturbation of the hand's path in x and z: offsets (n_steps, 3) m,
    their velocity and acceleration, RMS ``amplitude``, zero and at rest at the start."""
    t = np.arange(n_steps) * h
    sig = correlation_time / h
    half = int(math.ceil(4 * sig))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sig) ** 2)
    dp = np.zeros((n_steps, 3))
    for axis in (0, 2):
        w = np.convolve(rng.standard_normal(n_steps + 2 * half), kernel, mode="valid")
        dp[:, axis] = w / np.sqrt(np.mean(w ** 2)) * amplitude
    ramp = np.clip(t / 0.3, 0.0, 1.0)
    dp *= (ramp * ramp * (3 - 2 * ramp))[:, None]             # smooth start from rest
    dv = np.gradient(dp, h, axis=0)
    da = np.gradient(dv, h, axis=0)
    return dp, dv, da


class PlanarArm:
    """Fast feasibility of an upright cup path for the arm moving in its x-z plane.

    With joints 1, 3, 5 at 0 (the start posture's) the WAM is planar: shoulder pitch
    (j2), elbow (j4) and wrist pitch (j6) rotate about parallel axes. With the cup's
    orientation fixed, the wrist centre moves rigidly with the rim, the elbow angle
    follows from the shoulder-wrist distance (a table of the arm's kinematics, offsets
    included), j2 from the direction and j6 from the constant pitch sum
    ``j2 + j4 + j6``. Used to keep the optimiser's plans reachable within
    :data:`PLANAR_LIMITS`; the real mapping is :class:`CupIK`.
    """

    def __init__(self, q0=None):

        arm = BallCupSim()
        m, d = arm.model, arm.data
        q0 = np.asarray(arm.config["start_posture"] if q0 is None else q0, dtype=float)
        wrist, shoulder = m.body("wrist_yaw_link").id, m.body("shoulder_pitch_link").id
        theta = np.linspace(0.25, 3.1, 400)
        dist, ang = np.empty_like(theta), np.empty_like(theta)
        for i, th in enumerate(theta):
            d.qpos[:7] = q0
            d.qpos[1], d.qpos[3] = 0.0, th
            mujoco.mj_kinematics(m, d)
            v = d.xpos[wrist] - d.xpos[shoulder]
            dist[i], ang[i] = np.linalg.norm(v[[0, 2]]), math.atan2(v[0], v[2])
        order = np.argsort(dist)
        self._dist, self._theta, self._ang = dist[order], theta[order], ang[order]
        d.qpos[:7] = q0
        mujoco.mj_kinematics(m, d)
        self.shoulder = d.xpos[shoulder].copy()
        self.rim_to_wrist = d.xpos[wrist] - arm.cup_pos            # constant while upright
        self.pitch_sum = q0[1] + q0[3] + q0[5]
        # the arm's collision geometry (capsules/cylinders) as segments at j2 = j4 = 0:
        # link of j2 (upper arm) turns about the shoulder, the forearm also about the elbow
        d.qpos[:7] = q0
        d.qpos[1] = d.qpos[3] = 0.0
        mujoco.mj_kinematics(m, d)
        elbow_body = m.body("forearm_link").id
        self.elbow0 = d.xpos[elbow_body][[0, 2]].copy()
        self._segments = []            # (moves_with, a (2,), b (2,), radius)
        sizes = {}
        for g in range(m.ngeom):
            body = m.body(m.geom_bodyid[g]).name
            if body not in ("base_link", "upper_arm_link", "forearm_link"):
                continue
            if int(m.geom_type[g]) not in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
                continue
            r, half = m.geom_size[g][:2]
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            c = d.geom_xpos[g]
            a, b = (c - half * axis)[[0, 2]], (c + half * axis)[[0, 2]]
            kind = {"base_link": 0, "upper_arm_link": 1, "forearm_link": 2}[body]
            self._segments.append((kind, a, b, float(r)))
            sizes[body] = float(r)
        self.shoulder_xz = self.shoulder[[0, 2]]
        #: rad/s, allowed speeds of j2, j4, j6: SPEED_FRACTION of the URDF's limits
        self.max_speed = SPEED_FRACTION * joint_limits().velocity[[1, 3, 5]]

    @staticmethod
    def _rotate(v, angle):
        """Rotate x-z vectors (n, 2) about +y by ``angle`` (n,): x' = x c + z s, z' = -x s + z c."""
        c, s_ = np.cos(angle), np.sin(angle)
        return np.stack([v[..., 0] * c + v[..., 1] * s_, -v[..., 0] * s_ + v[..., 1] * c], axis=-1)

    def segments(self, joints) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """The arm's collision segments (x-z endpoints (n, 2) each, and radius) at planar
        joint angles ``joints`` (n, 3) = j2, j4, j6."""
        j2, j4 = joints[:, 0], joints[:, 1]
        sh = self.shoulder_xz
        elbow = sh + self._rotate(np.broadcast_to(self.elbow0 - sh, (len(j2), 2)), j2)
        out = []
        for kind, a, b, r in self._segments:
            if kind == 0:
                pa, pb = np.broadcast_to(a, (len(j2), 2)), np.broadcast_to(b, (len(j2), 2))
            elif kind == 1:
                pa = sh + self._rotate(np.broadcast_to(a - sh, (len(j2), 2)), j2)
                pb = sh + self._rotate(np.broadcast_to(b - sh, (len(j2), 2)), j2)
            else:
                pa = elbow + self._rotate(np.broadcast_to(a - self.elbow0, (len(j2), 2)), j2 + j4)
                pb = elbow + self._rotate(np.broadcast_to(b - self.elbow0, (len(j2), 2)), j2 + j4)
            out.append((pa, pb, r))
        return out

    def clearance(self, rim, ball, ball_radius: float) -> float:
        """Smallest gap (m) between the ball and the arm's collision geometry along a run
        (rim and ball centres (n, 3), sampled together); negative = they touch."""
        j = self.joints(rim)
        if np.isnan(j).any():
            return -1.0
        p = np.asarray(ball, float)[:, [0, 2]]
        gap = np.inf
        for a, b, r in self.segments(j):
            ab = b - a
            u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
            dist = np.linalg.norm(p - (a + u[:, None] * ab), axis=1)
            gap = min(gap, float(dist.min()) - r - ball_radius)
        return gap

    def joints(self, rim) -> np.ndarray:
        """(n, 3) planar joint angles j2, j4, j6 (rad) putting the rim at ``rim`` (n, 3)."""
        v = np.asarray(rim, float) + self.rim_to_wrist - self.shoulder
        r = np.hypot(v[:, 0], v[:, 2])
        # distance decreases with the elbow angle beyond ~0.3 rad: invert the table there
        j4 = np.interp(r, self._dist, self._theta)
        phi = np.interp(j4, self._theta[np.argsort(self._theta)], self._ang[np.argsort(self._theta)])
        j2 = np.arctan2(v[:, 0], v[:, 2]) - phi
        j6 = self.pitch_sum - j2 - j4
        out = np.stack([j2, j4, j6], axis=1)
        out[r > self._dist.max()] = np.nan                           # out of reach
        return out


def plan_violation(plan: CupPlan, arm: "PlanarArm | None" = None,
                   move_duration: float = MOVE_DURATION) -> float:
    """How far a plan leaves what the arm and a hand can do; 0 when feasible.

    Sum of: the rim's excursion beyond the workspace box (m), the largest planar joint
    angle beyond :data:`PLANAR_LIMITS` (rad; 1 when out of reach) and the acceleration
    beyond :data:`MAX_CUP_ACCELERATION` (in units of 100 m/s^2).
    """
    t = np.arange(0.0, move_duration + 1e-9, 0.01)
    p, _, a = plan.sample(t)
    rel = (p - plan.origin)[:, [0, 2]]
    out = float((np.maximum(rel - WORKSPACE_HI, 0.0) + np.maximum(WORKSPACE_LO - rel, 0.0)).max())
    acc = np.linalg.norm(a, axis=1)
    out += max(0.0, float(acc.max()) - MAX_CUP_ACCELERATION) / 100.0
    if arm is not None:
        j = arm.joints(p)
        if np.isnan(j).any():
            return out + 1.0
        lo = np.array([v[0] for v in PLANAR_LIMITS.values()])
        hi = np.array([v[1] for v in PLANAR_LIMITS.values()])
        out += float((np.maximum(j - hi, 0.0) + np.maximum(lo - j, 0.0)).max())
        speed = np.abs(np.diff(j, axis=0)) / 0.01
        out += float(np.maximum(speed - arm.max_speed, 0.0).max()) / 10.0
    return out


#: m: the ball must pass the arm's links (base, upper arm, forearm) at least this far
ARM_CLEARANCE = 0.02
#: s: a catch must be made this long before the end of the run to be seen as one
CATCH_MARGIN = 0.7


def plan_cost(outcome: ToyOutcome, violation: float = 0.0) -> float:
    """Cost of an outcome for the optimiser (lower is better).

    * a catch (ball in the cup for the last 0.5 s): ``-1 + miss`` (miss at the rim
      crossing, m), or ``-0.5 + miss`` when the ball touched the cup before it crossed
      the rim plane (it bounced in: luck, not a plan);
    * a downward rim crossing without a catch: ``miss + 0.3 (1 - f) + 0.5 late``, ``f``
      the fraction of the time after the crossing the ball spent in the cup, ``late``
      how much later (s) than :data:`CATCH_MARGIN` before the end it crossed;
    * no crossing: ``1 + how far the ball stayed below the rim plane`` (m);
    plus ``10 * violation`` (workspace, acceleration, joint ranges and speeds).
    """
    if outcome.t_c is None:
        cost = 1.0 + max(0.0, -outcome.h_max)
    elif outcome.success:
        cost = outcome.miss_distance - (1.0 if outcome.clean else 0.5)
    else:
        late = max(0.0, outcome.t_c - (float(outcome.t[-1]) - CATCH_MARGIN))
        cost = outcome.miss_distance + 0.3 * (1.0 - (outcome.in_cup_fraction or 0.0)) + 0.5 * late
    return float(cost + 10.0 * violation)


# ============================================================================ the optimiser

def cma_es(fun: Callable[[np.ndarray], float], x0, sigma0: float, rng: np.random.Generator,
           max_evals: int, popsize: int | None = None, bounds=(0.0, 1.0),
           map_fn: Callable | None = None, stop_below: float | None = None,
           log: Callable[[str], None] | None = None) -> tuple[np.ndarray, float, dict]:
    """Minimise ``fun`` by CMA-ES from the ``cma`` package, within box ``bounds``.

    cma draws its deviates from a private Generator seeded by one integer drawn from
    ``rng`` (``ballcup_ros.learning.cmaes.GeneratorRandn``; cma's own ``seed`` option would reseed
    numpy's global state), so the run is deterministic for a given ``rng`` state.

    Parameters
    ----------
    fun : callable
        ``fun(x) -> float`` (ignored when ``map_fn`` evaluates batches).
    x0 : array_like, (n,)
        Initial mean.
    sigma0 : float
        Initial step size.
    rng : numpy.random.Generator
    max_evals : int
        Budget of function evaluations.
    popsize : int, optional
        lambda (default cma's ``4 + 3 ln n``).
    map_fn : callable, optional
        ``map_fn(fun, list_of_x) -> list of f`` (e.g. a process pool's ordered map).
    stop_below : float, optional
        Stop as soon as the best value is below this.

    Returns
    -------
    best_x, best_f, info
        ``info``: evaluations, generations, final sigma, best value per generation.
    """

    x0 = np.asarray(x0, dtype=float)
    opts = {"bounds": [bounds[0], bounds[1]], "maxfevals": int(max_evals), "seed": np.nan,
            "randn": GeneratorRandn(int(rng.integers(0, 2 ** 63 - 1))), "verbose": -9,
            "verb_disp": 0, "verb_log": 0, "tolx": 1e-6}
    if popsize:
        opts["popsize"] = int(popsize)
    if stop_below is not None:
        opts["ftarget"] = float(stop_below)
    es = cma.CMAEvolutionStrategy(x0, float(sigma0), opts)
    mapper = map_fn or (lambda f, xs: [f(x) for x in xs])
    history = []
    while not es.stop():
        xs = es.ask()
        fs = [float(v) for v in mapper(fun, [np.asarray(x) for x in xs])]
        es.tell(xs, fs)
        history.append(float(es.result.fbest))
        if log is not None:
            log(f"gen {es.countiter:3d} evals {es.countevals:5d} best {es.result.fbest:+.4f} "
                f"gen-best {min(fs):+.4f} sigma {es.sigma:.3f}")
    return (np.asarray(es.result.xbest, dtype=float), float(es.result.fbest),
            {"evaluations": int(es.countevals), "generations": int(es.countiter),
             "sigma": float(es.sigma), "history": history})


#: string-length offsets (m) around the belief at which every candidate is tried: the
#: planner wants a catch that does not hinge on the last millimetre of its belief
ROBUST_OFFSETS = (-0.003, 0.0, 0.003)
#: m, RMS of the wobbles of the cup's path the plan must tolerate, and how many are tried
PATH_WOBBLE = 0.003
N_WOBBLES = 3
_WORKER: dict = {}


def _make_toys(beliefs, offsets=ROBUST_OFFSETS) -> list[PlannerToy]:
    flat = flatten(dict(beliefs))
    length = float(flat.get("string.length", 0.40))
    toys = []
    for off in offsets:
        var = dict(flat)
        var["string.length"] = length + off
        toys.append(PlannerToy(var))
    return toys


class _Objective:
    """The optimiser's batch objective: plans from vectors, feasibility, robust toy cost.

    A candidate's cost is :func:`plan_cost` on the believed toy; when that is below
    ``ROBUST_BELOW`` (the ball comes down within 20 cm of the rim centre, or is caught),
    the mean of the costs on all the toys of :data:`ROBUST_OFFSETS` and on the believed
    toy with :data:`N_WOBBLES` smooth random wobbles (RMS :data:`PATH_WOBBLE`) of the
    cup's path.
    """

    ROBUST_BELOW = 0.2

    def __init__(self, beliefs, threads: int = 1, seed: int = 0):
        self.toys = _make_toys(beliefs)
        self.toy = self.toys[len(self.toys) // 2]
        # the believed toy again, with the hand's path wobbling by a few millimetres: an arm
        # never follows a plan exactly, and the catch should not hinge on it
        rng = np.random.default_rng([int(seed), 2])
        n_steps = int(round((MOVE_DURATION + REST_AFTER) / self.toy.model.opt.timestep))
        self.wobbles = [path_wobble(rng, n_steps, self.toy.model.opt.timestep, PATH_WOBBLE)
                        for _ in range(N_WOBBLES)]
        self.arm = PlanarArm()
        self.ball_radius = float(self.toy.config["ball"]["radius"])
        self.datas = [mujoco.MjData(self.toy.model) for _ in range(max(1, threads))]

    def plan(self, x) -> CupPlan:
        return plan_from_vector(x, self.toy.origin, self.toy.rotation)

    def __call__(self, fun, xs) -> list[float]:          # the map_fn of cma_es
        plans = [self.plan(x) for x in xs]
        viol = [plan_violation(p, self.arm) for p in plans]
        costs = [2.0 + 10.0 * v for v in viol]
        todo = [i for i, v in enumerate(viol) if v <= 0.05]     # far outside: not simulated
        if not todo:
            return costs
        centre = simulate_batch([self.toy], [plans[i] for i in todo], rest_before=0.0,
                                datas=self.datas)
        for i, row in zip(todo, centre):
            costs[i] = self.cost(row[0], viol[i])
        # only candidates that bring the ball down near the rim on the believed toy are
        # worth the runs with the other string lengths
        close = [i for i in todo if costs[i] < self.ROBUST_BELOW]
        others = [toy for toy in self.toys if toy is not self.toy] + [self.toy] * len(self.wobbles)
        offsets = [None] * (len(self.toys) - 1) + list(self.wobbles)
        if close and others:
            res = simulate_batch(others, [plans[i] for i in close], rest_before=0.0, datas=self.datas,
                                 offsets=offsets)
            for i, row in zip(close, res):
                costs[i] = float(np.mean([costs[i]] + [self.cost(o, viol[i]) for o in row]))
        return costs

    def cost(self, outcome: ToyOutcome, violation: float) -> float:
        """:func:`plan_cost`, and a ball that would hit the arm before it comes down through
        the rim plane is no catch (what happens after a miss does not matter)."""
        cost = plan_cost(outcome, violation)
        end = len(outcome.t) if outcome.t_c is None else int(outcome.t_c / DT) + 1
        gap = self.arm.clearance(outcome.cup_pos[:end:5], outcome.ball_pos[:end:5], self.ball_radius)
        if gap < ARM_CLEARANCE:
            cost = max(cost, 0.0) + 0.5 + 10.0 * (ARM_CLEARANCE - gap)
        return cost


#: a restart whose best cost is below this (most of the toy variants catch) is checked on
#: the planner's arm model; the first that catches there is the plan
ACCEPT_BELOW = -0.7


def optimise_plan(seed: int, beliefs: Mapping[str, Any] | None = None, *, max_evals: int = 2000,
                  restarts: int = 8, n_sub: int = N_SUBMOVEMENTS, threads: int = 2,
                  log: Callable[[str], None] | None = None) -> tuple[CupPlan, dict]:
    """Find a plan that catches the ball on the planner's toy, by CMA-ES with restarts.

    Every candidate is run on the planner's toy with the believed string length and
    with that length :data:`ROBUST_OFFSETS` shorter and longer (the planner wants a catch
    that does not hinge on the last millimetre of its belief); its cost is the mean of
    :func:`plan_cost` over the three runs. Candidates beyond the arm's reach, speeds or
    the workspace (:func:`plan_violation`) are penalised.

    Parameters
    ----------
    seed : int
        Seeds everything (initial means and the optimiser's samples).
    beliefs : mapping, optional
        The planner's toy (default: string length :data:`BELIEVED_STRING_LENGTH`).
    max_evals : int
        Evaluation budget of each restart.
    restarts : int
        Independent CMA-ES runs from random initial means (each stops early once every
        toy variant catches with a mean miss below 1.5 cm). A run whose best cost is below
        :data:`ACCEPT_BELOW` is checked on the planner's arm model
        (:func:`check_on_planners_arm`); the first that catches there too is the plan
        (``info["accepted"]``), else the lowest cost of all runs is returned.
    threads : int
        Threads of ``mujoco.rollout`` (the result does not depend on it).

    Returns
    -------
    plan, info
        The best plan and the optimiser's facts (costs, evaluations, time).
    """
    beliefs = {"string": {"length": BELIEVED_STRING_LENGTH}} if beliefs is None else dict(beliefs)
    rng = np.random.default_rng(seed)
    objective = _Objective(beliefs, threads, seed)
    t0 = time.perf_counter()
    runs = []
    accepted = None
    for r in range(restarts):
        x0 = rng.uniform(0.2, 0.8, size=4 * n_sub)
        x, f, info = cma_es(None, x0, 0.25, rng, max_evals, map_fn=objective,
                            stop_below=-0.985, log=log)
        run = {"restart": r, "cost": f, "evaluations": info["evaluations"], "x": x.tolist()}
        runs.append(run)
        if log is not None:
            log(f"restart {r}: best cost {f:+.4f} after {info['evaluations']} evaluations")
        if f < ACCEPT_BELOW:
            # the plan as the person's arm would execute it, still on the believed toy
            check = check_on_planners_arm(objective.plan(x), beliefs)
            run["planners_arm"] = check
            if log is not None:
                log(f"restart {r}: on the planner's arm model: {check}")
            if check["success"]:
                accepted = run
                break
    best = accepted or min(runs, key=lambda run: run["cost"])
    plan = objective.plan(best["x"])
    return plan, {"cost": best["cost"], "accepted": accepted is not None,
                  "runs": [{k: v for k, v in run.items() if k != "x"} for run in runs],
                  "evaluations": int(sum(run["evaluations"] for run in runs)),
                  "seconds": time.perf_counter() - t0, "beliefs": beliefs,
                  "robust_offsets": list(ROBUST_OFFSETS), "path_wobble": PATH_WOBBLE,
                  "n_wobbles": N_WOBBLES, "x": best["x"]}


def check_on_planners_arm(plan: CupPlan, beliefs: Mapping[str, Any]) -> dict:
    """Run ``plan`` (IK, no variability) on the simulated arm with the *believed* toy
    through the computed-torque controller; the catch the planner expects."""
    demo = demonstration_from_plan(plan, 0, beliefs, noise_amplitude=0.0)
    tr = track_direct(demo.reference, sim=BallCupSim(beliefs))
    o = tr.outcome
    return {"success": bool(o.success), "miss_distance": o.miss_distance, "clipped": int(tr.clipped)}


# ============================================================================ inverse kinematics

@dataclass
class IKResult:
    """Joint path of :meth:`CupIK.solve`.

    Attributes
    ----------
    q : ndarray, (n, 7)
        rad.
    position_error : ndarray, (n,)
        |rim centre(q) - target| (m).
    orientation_error : ndarray, (n,)
        Angle (rad) between the cup's orientation and the target.
    within_limits : bool
        Every sample within the URDF's joint limits.
    """

    q: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    within_limits: bool


class CupIK:
    """Inverse kinematics of the cup's rim frame on the Pinocchio model of the arm.

    The model is :class:`ballcup_ros.robot.dynamics.InverseDynamics`'s (the URDF with the cup
    payload); a frame ``cup_rim`` is added at the rim centre (the ``cup_anchor`` frame
    moved by the cup's ``rim_z`` along its axis), the point ``BallCupSim.cup_pos`` and
    ``/cup/pose`` report.

    Parameters
    ----------
    robot : RobotDescription or mapping, optional
        The arm and its cup (default the shipped one).
    posture : array_like, (n_joints,), optional
        Rest posture of the null-space task (default: the sim's start posture).
    """

    def __init__(self, robot=None, posture=None):

        self._pin = pin
        idyn = InverseDynamics(robot)
        model = idyn.model
        anchor = model.frames[model.getFrameId("cup_anchor")]
        rim_z = idyn.robot.cup.rim_z
        self.frame = model.addFrame(pin.Frame(
            "cup_rim", anchor.parentJoint, anchor.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, rim_z])),
            pin.FrameType.OP_FRAME))
        self.model = model
        self.data = model.createData()
        limits = idyn.robot.limits
        self.lower, self.upper = limits.lower, limits.upper
        posture = load_sim_config(robot=idyn.robot)["start_posture"] if posture is None else posture
        self.posture = np.asarray(posture, dtype=float)

    def rim_pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Rim centre (3,) m and cup orientation (3, 3) at joint positions ``q``."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pose = self.data.oMf[self.frame]
        return pose.translation.copy(), pose.rotation.copy()

    def solve(self, p, rotation, q_init=None, *, iterations: int = 2, damping: float = 1e-6,
              posture_gain: float = 0.02, limit_margin: float = 0.02) -> IKResult:
        """Joint path that puts the rim centre on ``p`` with the orientation ``rotation``.

        At every sample: predict from the previous two solutions, then ``iterations``
        Newton steps ``dq = J^T (J J^T + damping I)^-1 e + N posture_gain (posture - q)``
        (``e``: position and orientation error, ``J``: the rim frame's 6 x 7 Jacobian in
        world-aligned axes, ``N``: its null-space projector), clamped to the joint limits
        (minus ``limit_margin``).

        Parameters
        ----------
        p : ndarray, (n, 3)
            Rim centre path (m, world), sampled densely (every 2 ms).
        rotation : ndarray, (3, 3) or (n, 3, 3)
            Cup orientation(s).
        q_init : array_like, (7,), optional
            Posture at the first sample (default: the start posture).
        """
        pin = self._pin
        p = np.asarray(p, dtype=float)
        n = len(p)
        rots = np.broadcast_to(np.asarray(rotation, dtype=float), (n, 3, 3))
        q = np.asarray(self.posture if q_init is None else q_init, dtype=float).copy()
        lo, hi = self.lower + limit_margin, self.upper - limit_margin
        out = np.empty((n, 7))
        pos_err, rot_err = np.empty(n), np.empty(n)
        model, data, frame = self.model, self.data, self.frame
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        eye6 = damping * np.eye(6)
        eye7 = np.eye(7)
        e = np.empty(6)
        for k in range(n):
            if k >= 2:
                q = np.clip(2.0 * out[k - 1] - out[k - 2], lo, hi)
            for _ in range(iterations):
                jac = pin.computeFrameJacobian(model, data, q, frame, world)  # joint placements too
                pose = pin.updateFramePlacement(model, data, frame)
                e[:3] = p[k] - pose.translation
                e[3:] = pin.log3(rots[k] @ pose.rotation.T)
                jjt = jac @ jac.T + eye6
                jpinv = jac.T @ np.linalg.inv(jjt)
                dq = jpinv @ e + (eye7 - jpinv @ jac) @ (posture_gain * (self.posture - q))
                q = np.clip(q + dq, lo, hi)
            pin.framesForwardKinematics(model, data, q)
            pose = data.oMf[frame]
            pos_err[k] = np.linalg.norm(p[k] - pose.translation)
            rot_err[k] = np.linalg.norm(pin.log3(rots[k] @ pose.rotation.T))
            out[k] = q
        within = bool(np.all(out >= self.lower) and np.all(out <= self.upper))
        return IKResult(q=out, position_error=pos_err, orientation_error=rot_err, within_limits=within)


# ============================================================================ a person's variability

def smooth_noise(rng: np.random.Generator, t, amplitude, correlation_time: float,
                 t_on: float, t_off: float, ramp: float = 0.25) -> np.ndarray:
    """Smooth random perturbations of a joint path, zero outside the movement.

    White Gaussian noise filtered by a Gaussian kernel of standard deviation
    ``correlation_time`` (s), scaled to unit RMS per joint over the movement, times
    ``amplitude`` (rad, per joint or one for all), times a window that rises smoothly
    (raised cosine over ``ramp`` s) after ``t_on`` and falls before ``t_off``: the path
    starts and ends exactly at rest as planned.

    Parameters
    ----------
    rng : numpy.random.Generator
    t : ndarray, (n,)
        Sample times (s), evenly spaced.
    amplitude : float or array_like (7,)
        RMS of the perturbation during the movement (rad).
    correlation_time : float
        s; 0.1 s gives wobbles of a few Hz, like the variability of a person's hand.

    Returns
    -------
    ndarray, (n, 7)
    """
    t = np.asarray(t, dtype=float)
    dt = float(t[1] - t[0])
    sig = max(correlation_time / dt, 1e-9)
    half = int(math.ceil(4 * sig))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sig) ** 2)
    white = rng.standard_normal((len(t) + 2 * half, 7))
    smooth = np.stack([np.convolve(white[:, j], kernel, mode="valid") for j in range(7)], axis=1)
    inside = (t >= t_on) & (t <= t_off)
    smooth /= np.sqrt(np.mean(smooth[inside] ** 2, axis=0))
    rise = np.clip((t - t_on) / ramp, 0.0, 1.0)
    fall = np.clip((t_off - t) / ramp, 0.0, 1.0)
    window = 0.25 * (1 - np.cos(np.pi * rise)) * (1 - np.cos(np.pi * fall))
    return smooth * window[:, None] * np.broadcast_to(np.asarray(amplitude, float), (7,))


# ============================================================================ execution

@dataclass
class JointReference:
    """A joint reference sampled every DT: positions, velocities, accelerations.

    Attributes
    ----------
    t : ndarray, (n,)   s from the start of the recording.
    q, qd, qdd : ndarray, (n, 7)   rad, rad/s, rad/s^2.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    @classmethod
    def from_positions(cls, t, q) -> "JointReference":
        """Velocities and accelerations by second-order finite differences."""
        qd = np.gradient(q, t, axis=0, edge_order=2)
        qdd = np.gradient(qd, t, axis=0, edge_order=2)
        qd[0] = qd[-1] = 0.0            # at rest at both ends (the path is flat there)
        qdd[0] = qdd[-1] = 0.0
        return cls(np.asarray(t, float), np.asarray(q, float), qd, qdd)

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class TrackResult:
    """Outcome of :func:`track_direct`.

    Attributes
    ----------
    record : EpisodeRecord
        States, poses and references, one row per tick.
    outcome : ToyOutcome
        Score of the ball and rim paths.
    clipped : int
        Torque components that hit the effort limits (over all ticks and joints).
    max_torque_ratio : ndarray, (7,)
        Largest |commanded torque| / limit per joint (before clipping).
    """

    record: Any
    outcome: ToyOutcome
    clipped: int
    max_torque_ratio: np.ndarray


def track_direct(ref: JointReference, sim=None, controller=None) -> TrackResult:
    """Execute a joint reference on the simulated arm through the computed-torque
    controller (the ``torque`` node's law, in one Python loop, no ROS).

    The sim is reset to ``ref.q[0]``; at tick k the controller answers the measured state
    with reference row k; one row per tick is recorded (the reset state first).
    """
    sim = sim if sim is not None else BallCupSim()
    ctrl = controller if controller is not None else InverseDynamics(sim.robot)
    limits = ctrl.torque_limits
    ratio, clipped = np.zeros(ctrl.n_joints), [0]

    def watch(tau):                       # before saturation: how close to the limits
        np.maximum(ratio, np.abs(tau) / limits, out=ratio)
        clipped[0] += ctrl.saturate(tau)[1]

    source = TrajectorySource(ref.q[:-1], ref.qd[:-1], ref.qdd[:-1], final=ref.q[-1])
    record = run_episode(sim, ctrl, source, q0=ref.q[0], on_torque=watch)
    clipped = clipped[0]
    outcome = score_paths(record.t, record.ball_pos, record.cup_pos, record.cup_axis, sim.cup_geometry)
    return TrackResult(record=record, outcome=outcome, clipped=clipped, max_torque_ratio=ratio)


def nominal_recording_config(seed: int) -> dict:
    """Sim configuration of the recording: the nominal toy, only the joint sensors' noise on.

    ``perturbation.enabled`` with every episode-to-episode variation set to zero, so the
    string, the ball and the timing stay nominal and only ``joint_position_noise_std`` /
    ``joint_velocity_noise_std`` (config/sim.yaml) act, seeded by ``seed``.
    """
    return {"seed": int(seed), "perturbation": {"enabled": True, "ball_start_std": 0.0,
                                                 "string_length_std": 0.0, "ball_mass_std": 0.0,
                                                 "command_delay_max": 0}}


# ============================================================================ the demonstration

@dataclass
class Demonstration:
    """A generated demonstration: the plan, its joint reference and how it came about.

    Attributes
    ----------
    reference : JointReference
        The person's joint path (IK of the plan plus the smooth variability), with
        :data:`REST_BEFORE` at rest before and :data:`REST_AFTER` after the movement.
    plan : CupPlan
    ik : IKResult
        IK of the plan (without the variability).
    seed : int
    beliefs : dict
        The planner's model of the toy (overrides of config/sim.yaml).
    noise : dict
        ``amplitude`` (rad) and ``correlation_time`` (s) of the variability.
    info : dict
        The optimiser's facts (when it ran) and anything else worth keeping.
    """

    reference: JointReference
    plan: CupPlan
    ik: IKResult
    seed: int
    beliefs: dict
    noise: dict
    info: dict = field(default_factory=dict)

    def describe(self) -> dict:
        """JSON-serialisable summary (plan, seed, beliefs, noise, IK error)."""
        return {"seed": self.seed, "beliefs": self.beliefs, "noise": self.noise,
                "plan": self.plan.to_dict(), "rest_before": REST_BEFORE, "rest_after": REST_AFTER,
                "move_duration": MOVE_DURATION,
                "ik_max_position_error": float(self.ik.position_error.max()),
                "ik_max_orientation_error": float(self.ik.orientation_error.max()),
                "info": {k: v for k, v in self.info.items() if k != "x"}}


NOISE_AMPLITUDE = 0.002        #: rad, RMS of the person's variability per joint
NOISE_CORRELATION_TIME = 0.1   #: s


def demonstration_from_plan(plan: CupPlan, seed: int, beliefs: Mapping[str, Any] | None = None, *,
                            noise_amplitude: float = NOISE_AMPLITUDE,
                            noise_correlation_time: float = NOISE_CORRELATION_TIME,
                            info: dict | None = None) -> Demonstration:
    """Map a plan to joints (IK) and add the person's variability (seeded by ``seed``)."""
    beliefs = {"string": {"length": BELIEVED_STRING_LENGTH}} if beliefs is None else dict(beliefs)
    n = int(round((REST_BEFORE + MOVE_DURATION + REST_AFTER) / DT)) + 1
    t = np.arange(n) * DT
    p, _, _ = plan.sample(t - REST_BEFORE)
    ik = CupIK().solve(p, plan.rotation)
    if not ik.within_limits or ik.position_error.max() > 1e-3:
        raise ValueError(f"the plan is not reachable: IK error {ik.position_error.max():.4f} m, "
                         f"within limits {ik.within_limits}")
    rng = np.random.default_rng([int(seed), 1])            # a stream apart from the optimiser's
    dq = smooth_noise(rng, t, noise_amplitude, noise_correlation_time,
                      REST_BEFORE, REST_BEFORE + plan.end_time)
    ref = JointReference.from_positions(t, ik.q + dq)
    return Demonstration(reference=ref, plan=plan, ik=ik, seed=int(seed), beliefs=beliefs,
                         noise={"amplitude": noise_amplitude, "correlation_time": noise_correlation_time},
                         info=dict(info or {}))


def generate(seed: int, *, believed_string_length: float = BELIEVED_STRING_LENGTH,
             max_evals: int = 2000, restarts: int = 8, threads: int = 2,
             noise_amplitude: float = NOISE_AMPLITUDE,
             noise_correlation_time: float = NOISE_CORRELATION_TIME,
             log: Callable[[str], None] | None = None) -> Demonstration:
    """Plan a catch on the planner's toy (string ``believed_string_length``), map it to the
    arm and add a person's variability - all from ``seed``.

    The optimisation takes minutes (``max_evals`` x ``restarts`` toy runs of ~60 ms).
    """
    beliefs = {"string": {"length": float(believed_string_length)}}
    plan, info = optimise_plan(seed, beliefs, max_evals=max_evals, restarts=restarts,
                               threads=threads, log=log)
    return demonstration_from_plan(plan, seed, beliefs, noise_amplitude=noise_amplitude,
                                   noise_correlation_time=noise_correlation_time,
                                   info={"optimiser": info})


# ============================================================================ figures (docs/imitation.md)

def make_figures(out_dir, bag=None, dmp_file=None) -> dict:
    """The figures of docs/imitation.md from the shipped (or given) bag and DMP.

    Writes ``cv_demonstration.png`` (held-out error against basis count),
    ``demonstration.png`` (joint paths of the demonstration and the imitation; ball and
    rim paths in the x-z plane of the imitation on the nominal sim, with the miss) and
    ``demonstration_sensitivity.png`` (the plan's miss on the toy against the string
    length). Returns the figures' numbers.
    """

    import matplotlib  # lazy: only the figures need matplotlib (slow to import)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = resources.data_path("demonstration.mcap") if bag is None else bag
    dmp = DMP.load(resources.data_path("initial_dmp.yaml") if dmp_file is None else dmp_file)
    demo = read_demonstration(bag)
    sl, _ = trim(demo)
    t, q = demo.t[sl], demo.q[sl]
    facts: dict = {}

    cands = [6, 11, 16, 21, 26, 31, 36, 41, 51, 61, 81, 101]
    best, errors = cross_validate_n_basis(t, q, cands)
    best5, _ = cross_validate_n_basis(t, q, cands, tolerance=0.05)
    facts["cv"] = {"choice": best, "choice_within_5_percent": best5,
                   "held_out_rms": {int(k): float(v) for k, v in errors.items()}}
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.semilogy(list(errors), list(errors.values()), "o-", color="C0")
    ax.axvline(31, color="C1", ls="--", label="31 (the seed's count, shipped)")
    ax.axvline(best, color="C2", ls=":", label=f"{best} (lowest held-out error)")
    ax.set_xlabel("basis functions per joint")
    ax.set_ylabel("held-out RMS error (rad)")
    ax.set_title("Cross-validation on the shipped demonstration (5 folds of blocks)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_dir / "cv_demonstration.png", dpi=110)
    plt.close(fig)

    res = rollout(dmp)
    rec = res.record
    _, rep = fit_bag(bag, n_basis=dmp.n_basis)
    facts["miss_distance"] = res.miss_distance
    facts["success"] = res.success
    facts["t_c"] = res.t_c
    facts["h_max"] = float(rim_heights(rec.ball_pos, rec.cup_pos, rec.cup_axis).max())
    facts["fit_rms"] = rep["fit_error"]["rms_all"]
    facts["fit_rms_worst_joint"] = max(rep["fit_error"]["rms"])
    fig = plt.figure(figsize=(11, 4.6))
    ax1 = fig.add_subplot(1, 2, 1)
    t_r, q_r, _, _ = dmp.rollout()
    for j in range(q.shape[1]):
        ax1.plot(t - t[0], q[:, j], color=f"C{j}", lw=2.5, alpha=0.35)
        ax1.plot(t_r, q_r[:, j], color=f"C{j}", lw=1, label=f"j{j + 1}")
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("joint angle (rad)")
    ax1.set_title(f"demonstration (thick) and DMP, {dmp.n_basis} basis functions\n"
                  f"RMS {facts['fit_rms'] * 1e3:.2f} mrad")
    ax1.legend(ncol=4, fontsize=8)
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(rec.ball_pos[:, 0], rec.ball_pos[:, 2], color="C0", lw=1, label="ball centre")
    ax2.plot(rec.cup_pos[:, 0], rec.cup_pos[:, 2], color="C1", lw=1.5, label="rim centre")
    if res.t_c is not None:
        k = res.score.crossing.index
        c = rec.cup_pos[k]
        p = res.score.crossing.point
        r = 0.04
        ax2.plot([c[0] - r, c[0] + r], [c[2], c[2]], color="k", lw=3, label="rim at the crossing")
        ax2.plot(p[0], p[2], "x", color="C3", ms=10, mew=2,
                 label=f"ball at the crossing: miss {res.miss_distance * 100:.1f} cm")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("z (m)")
    ax2.set_title("the imitated demonstration on the nominal sim")
    ax2.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(out_dir / "demonstration.png", dpi=110)
    plt.close(fig)

    plan_meta = None
    try:
        plan_meta = json.loads(resources.data_path("demonstration_plan.json").read_text())
    except (FileNotFoundError, ValueError):
        pass
    if plan_meta is not None:
        plan = CupPlan.from_dict(plan_meta["plan"])
        lengths = np.round(np.arange(0.37, 0.4351, 0.0025), 4)
        misses, caught = [], []
        for length in lengths:
            o = PlannerToy({"string": {"length": float(length)}}).simulate(plan)
            misses.append(np.nan if o.miss_distance is None else o.miss_distance)
            caught.append(o.success)
        facts["sensitivity"] = {float(k): (float(m), bool(c)) for k, m, c in zip(lengths, misses, caught)}
        fig, ax = plt.subplots(figsize=(6, 3.6))
        misses = np.array(misses) * 100
        caught = np.array(caught)
        ax.plot(lengths, misses, "-", color="0.6")
        ax.plot(lengths[caught], misses[caught], "o", color="C2", label="caught")
        ax.plot(lengths[~caught], misses[~caught], "o", color="C3", label="missed")
        ax.axvline(plan_meta["believed_string_length"], color="C0", ls="--", label="believed (planned for)")
        ax.axvline(plan_meta["nominal_string_length"], color="k", ls=":", label="nominal toy")
        ax.set_xlabel("string length of the toy (m)")
        ax.set_ylabel("miss at the rim crossing (cm)")
        ax.set_title("The demonstration's plan on toys of other string lengths\n(cup moved exactly as planned)")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        fig.savefig(out_dir / "demonstration_sensitivity.png", dpi=110)
        plt.close(fig)
    return facts


if __name__ == "__main__":       # python -m ballcup_ros.imitation.demonstration docs/figures
    print(json.dumps(make_figures(sys.argv[1] if len(sys.argv) > 1 else "docs/figures"),
                     indent=1, default=str))
