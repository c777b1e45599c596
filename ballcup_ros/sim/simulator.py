"""BallCupSim: the simulated arm, cup and ball as one object with named questions.

No ROS here. The ``sim`` node wraps this class; tests, benchmarks and the direct
episode runner use it as it is.

Example
-------
>>> from ballcup_ros.sim.simulator import BallCupSim
>>> sim = BallCupSim()
>>> sim.reset()
>>> for _ in range(1500):                  # one 3 s episode at 500 Hz
...     sim.step(hold_torques)            # (7,) joint torques, N m
>>> sim.ball_in_cup()
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any, Mapping

import mujoco
import numpy as np

from ballcup_ros.robot.description import robot_description, robot_from_file
from ballcup_ros.sim.config import load_sim_config
from ballcup_ros.sim.model import build_model, string_solref

__all__ = ["BallCupSim", "SimulationDiverged"]


class SimulationDiverged(RuntimeError):
    """MuJoCo reported a bad acceleration (the state blew up) during a step."""
class BallCupSim:
    """The arm of the robot description with the cup at its flange and the ball on a 0.40 m string.

    Parameters
    ----------
    config : mapping, optional
        Overrides of ``config/sim.yaml`` (nested or dotted names). Validated;
        a bad value raises :class:`ballcup_ros.common.params.ParameterError`.
    rng : numpy.random.Generator, optional
        Source of the perturbations (used only when ``perturbation.enabled``).
        Default: ``numpy.random.default_rng(config seed)``.
    robot : RobotDescription or mapping, optional
        The arm and its cup (default the configuration's ``robot_config`` file, '' = the
        shipped ``config/robot.yaml``); a mapping overrides the shipped one.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The MuJoCo objects (read them, do not restructure them). Change the state only
        through :meth:`reset` and :meth:`set_ball`: :meth:`step` reuses the position and
        velocity stages (``mj_step1``) computed at the end of the previous step.
    config : dict
        The validated nested configuration.
    dt : float
        Control period (s); one :meth:`step` advances the physics by ``dt``.
    joint_names : list of str
        The arm's joints, in the order of every 7-vector here.
    """

    def __init__(self, config: Mapping[str, Any] | None = None,
                 rng: np.random.Generator | None = None, robot=None):
        self.config = cfg = load_sim_config(config, robot)
        self.robot = robot_description(robot) if robot is not None else robot_from_file(cfg["robot_config"])
        self.n_joints = n = self.robot.n_joints
        self.model = build_model(cfg, self.robot)
        self.data = mujoco.MjData(self.model)
        self.dt = cfg["control_period"]
        self.n_substeps = int(round(self.dt / cfg["physics_timestep"]))
        self.joint_names = self.robot.joint_names
        self.cup_geometry = self.robot.cup
        self._pert = cfg["perturbation"]
        self.rng = rng if rng is not None else np.random.default_rng(cfg["seed"])

        m = self.model
        qadr = [m.jnt_qposadr[m.joint(n).id] for n in self.joint_names]
        if qadr != list(range(n)):
            raise ValueError(f"arm joints must be the model's first {n} coordinates")
        self._torque_limit = m.actuator_ctrlrange[:, 1].copy()
        self._ball_body = m.body("ball").id
        ball_jnt = m.joint("ball_free")
        self._ball_qadr, self._ball_vadr = m.jnt_qposadr[ball_jnt.id], m.jnt_dofadr[ball_jnt.id]
        self._anchor_site = m.site("cup_anchor").id
        self._rim_site = m.site("cup_rim").id
        self._cup_body = m.body("cup").id
        self._string = m.tendon("string").id
        self._noisy = self._pert["enabled"] and (self._pert["joint_position_noise_std"] > 0
                                                 or self._pert["joint_velocity_noise_std"] > 0)
        self._q_noise = np.zeros(n)
        self._qd_noise = np.zeros(n)
        self._nominal = dict(length=cfg["string"]["length"], mass=cfg["ball"]["mass"],
                             inertia=m.body_inertia[self._ball_body].copy())
        self._delay: deque = deque()
        self._delay_steps = 0
        # measured ball and rim positions (6,): late, lost and noisy where perturbations say so
        self._pose_effects = self._pert["enabled"] and (
            self._pert["pose_noise_std"] > 0 or self._pert["pose_delay_max"] > 0 or self._pert["pose_loss"] > 0)
        self._poses: deque = deque()          # (step, ball and rim (6,)) captured, oldest first
        self._pose_delay = 0
        self._measured_pose: np.ndarray | None = None
        self._measured_step = 0
        self.steps = 0                  # control steps since reset
        self._step1_done = False        # mj_step1 has run on the current state
        self.episode_params: dict[str, float] = {}
        self.reset()

    # -- episode -------------------------------------------------------------------------

    def reset(self, q0=None) -> None:
        """Arm at ``q0`` (default: the configured start posture) at rest, ball hanging at
        rest below the anchor, time back to 0. With perturbations enabled, draws this
        episode's string length, ball mass, command delay and ball start offset."""
        q0 = self.config["start_posture"] if q0 is None else q0
        q0 = self._check_vector(q0, "q0")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._apply_episode_perturbations()
        d.qpos[:self.n_joints] = q0
        mujoco.mj_kinematics(m, d)
        anchor = d.site_xpos[self._anchor_site].copy()
        offset = np.zeros(2)
        if self._pert["enabled"] and self._pert["ball_start_std"] > 0:
            offset = self._draw(self._pert["ball_start_std"], size=2)
        length = m.tendon_range[self._string, 1]
        down = np.array([offset[0], offset[1], -length])
        down *= length / np.linalg.norm(down)
        self.set_ball(anchor + down, np.zeros(3))
        self._delay.clear()
        self.steps = 0
        if self._noisy:
            self._draw_sensor_noise()
        if self._pose_effects:
            self._poses.clear()
            self._measured_pose = None
            self._measure_pose()

    def _apply_episode_perturbations(self) -> None:
        m, p, nom = self.model, self._pert, self._nominal
        length, mass, delay = nom["length"], nom["mass"], 0
        if p["enabled"]:
            length = nom["length"] + self._draw(p["string_length_std"])
            mass = nom["mass"] * max(0.2, 1.0 + self._draw(p["ball_mass_std"]))
            delay = int(self.rng.integers(0, p["command_delay_max"] + 1))
        m.tendon_range[self._string] = [0.0, length]
        m.body_mass[self._ball_body] = mass
        m.body_inertia[self._ball_body] = nom["inertia"] * mass / nom["mass"]
        m.tendon_solref_lim[self._string] = string_solref(
            self.config["string"]["stiffness"], self.config["string"]["damping"], mass)
        self._delay_steps = delay
        self.episode_params = {"string_length": float(length), "ball_mass": float(mass),
                               "command_delay_steps": delay}
        if p["enabled"] and p["pose_delay_max"] > 0:
            self._pose_delay = int(self.rng.integers(0, p["pose_delay_max"] + 1))
            self.episode_params["pose_delay_steps"] = self._pose_delay
        if p["enabled"]:
            mujoco.mj_setConst(m, self.data)

    def step(self, tau) -> None:
        """Advance one control period with the 7 joint torques ``tau`` (N m).

        Torques beyond the URDF's effort limits are clipped by the motors. With
        perturbations enabled the command acts ``command_delay_steps`` periods late.

        Raises
        ------
        ValueError
            ``tau`` is not 7 finite numbers; the state is left unchanged.
        SimulationDiverged
            MuJoCo reported a bad acceleration during the step.
        """
        tau = self._check_vector(tau, "tau")
        d = self.data
        if self._delay_steps:
            self._delay.append(tau)
            tau = self._delay.popleft() if len(self._delay) > self._delay_steps else self._delay[0]
        d.ctrl[:] = tau
        t_before = d.time
        # mj_step = mj_step1 (position and velocity stages) + mj_step2 (actuation,
        # acceleration, integration). Ending each control step with the next mj_step1 leaves
        # the kinematics of the new state in place (no extra mj_kinematics to read the cup
        # pose) at no extra cost: the next step starts with mj_step2. Same numbers as mj_step.
        m = self.model
        if not self._step1_done:
            mujoco.mj_step1(m, d)
        mujoco.mj_step2(m, d)
        for _ in range(self.n_substeps - 1):
            mujoco.mj_step1(m, d)
            mujoco.mj_step2(m, d)
        mujoco.mj_step1(m, d)
        self._step1_done = True
        self.steps += 1
        self._kinematics_stale = False
        # on a bad acceleration MuJoCo resets the data itself, so time runs backwards
        if d.time <= t_before:
            raise SimulationDiverged(f"MuJoCo bad acceleration (diverged) after t = {t_before:.4f} s")
        if self._noisy:
            self._draw_sensor_noise()
        if self._pose_effects:
            self._measure_pose()

    def write_observation(self, out, i: int) -> None:
        """Write the measured state into row ``i`` of preallocated arrays, without copies.

        ``out`` maps ``"q"``, ``"qd"``, ``"effort"`` (n, 7) and ``"ball_pos"``, ``"cup_pos"``,
        ``"cup_axis"`` (n, 3) to float arrays: the same values as the properties
        :attr:`q`, :attr:`qd`, :attr:`effort`, :attr:`ball_pos`, :attr:`cup_pos` and
        :attr:`cup_axis` (the episode recorders' hot path).
        """
        d = self.data
        self._update_kinematics()
        if self._noisy:
            out["q"][i] = self.q
            out["qd"][i] = self.qd
        else:
            out["q"][i] = d.qpos[:self.n_joints]
            out["qd"][i] = d.qvel[:self.n_joints]
        out["effort"][i] = d.actuator_force
        if self._pose_effects:
            out["ball_pos"][i] = self._measured_pose[:3]
            out["cup_pos"][i] = self._measured_pose[3:]
        else:
            qa = self._ball_qadr
            out["ball_pos"][i] = d.qpos[qa:qa + 3]
            out["cup_pos"][i] = d.site_xpos[self._rim_site]
        out["cup_axis"][i] = d.site_xmat[self._rim_site, 2::3]

    def set_ball(self, pos, vel) -> None:
        """Place the ball centre at ``pos`` (3,) m with velocity ``vel`` (3,) m/s, world frame."""
        pos, vel = self._check_vector(pos, "pos", 3), self._check_vector(vel, "vel", 3)
        d, qa, va = self.data, self._ball_qadr, self._ball_vadr
        d.qpos[qa:qa + 3] = pos
        d.qpos[qa + 3:qa + 7] = [1.0, 0.0, 0.0, 0.0]
        d.qvel[va:va + 3] = vel
        self._step1_done = False
        d.qvel[va + 3:va + 6] = 0.0
        self._kinematics_stale = True

    # -- state ---------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Time since the last reset (s)."""
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """Measured joint positions (7,) rad (with sensing noise when perturbations are on)."""
        q = self.data.qpos[:self.n_joints]
        return q + self._q_noise if self._noisy else q.copy()

    @property
    def qd(self) -> np.ndarray:
        """Measured joint velocities (7,) rad/s."""
        qd = self.data.qvel[:self.n_joints]
        return qd + self._qd_noise if self._noisy else qd.copy()

    @property
    def effort(self) -> np.ndarray:
        """Joint torques (7,) N m applied during the last step (after clipping)."""
        return self.data.actuator_force.copy()

    @property
    def torque_limits(self) -> np.ndarray:
        """Per-joint torque limits (7,) N m."""
        return self._torque_limit.copy()

    @property
    def ball_pos(self) -> np.ndarray:
        """Ball centre (3,) m, world frame."""
        qa = self._ball_qadr
        return self.data.qpos[qa:qa + 3].copy()

    @property
    def ball_vel(self) -> np.ndarray:
        """Ball velocity (3,) m/s, world frame."""
        va = self._ball_vadr
        return self.data.qvel[va:va + 3].copy()

    @property
    def measured_ball_pos(self) -> np.ndarray:
        """Ball centre (3,) m, world, as motion capture measures it: :attr:`ball_pos`, or with
        the pose perturbations on (``pose_noise_std``, ``pose_delay_max``, ``pose_loss``) a
        late, lost or noisy sample of it."""
        return self.ball_pos if not self._pose_effects else self._measured_pose[:3].copy()

    @property
    def measured_pose_step(self) -> int:
        """The control step (since the reset) at which :attr:`measured_ball_pos` and
        :attr:`measured_cup_pos` were captured: :attr:`steps`, or earlier for a late sample or
        one held over a lost one (as motion capture stamps a sample with its capture time)."""
        return self.steps if not self._pose_effects else self._measured_step

    @property
    def measured_cup_pos(self) -> np.ndarray:
        """Rim centre (3,) m, world, as motion capture measures it (see :attr:`measured_ball_pos`)."""
        return self.cup_pos if not self._pose_effects else self._measured_pose[3:].copy()

    @property
    def anchor_pos(self) -> np.ndarray:
        """Where the string is tied (outer bottom centre of the cup), (3,) m, world."""
        return self._site_pos(self._anchor_site)

    @property
    def cup_pos(self) -> np.ndarray:
        """Rim centre of the cup (3,) m, world frame."""
        return self._site_pos(self._rim_site)

    @property
    def cup_axis(self) -> np.ndarray:
        """Unit vector (3,) out of the cup's opening, world frame."""
        self._update_kinematics()
        return self.data.site_xmat[self._rim_site, 2::3].copy()   # z column of the row-major 3x3

    @property
    def cup_orientation(self) -> np.ndarray:
        """Rotation matrix (3, 3) of the cup frame (z out of the opening), world frame."""
        self._update_kinematics()
        return self.data.site_xmat[self._rim_site].reshape(3, 3).copy()

    @property
    def cup_quaternion(self) -> np.ndarray:
        """Orientation (4,) of the cup frame as a unit quaternion (w, x, y, z), world frame."""
        self._update_kinematics()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self._rim_site])
        return quat

    @property
    def string_length(self) -> float:
        """The string's length (m) in this episode."""
        return float(self.model.tendon_range[self._string, 1])

    def ball_in_cup(self) -> bool:
        """True when the ball centre is inside the cup: within the inner radius of the axis
        and between the inner bottom and the rim plane."""
        self._update_kinematics()
        d, cup = self.data, self.cup_geometry
        rot = d.site_xmat[self._rim_site].reshape(3, 3)
        rel = rot.T @ (self.ball_pos - d.site_xpos[self._anchor_site])
        radial = np.hypot(rel[0], rel[1])
        return bool(radial < cup.inner_radius and cup.bottom_z <= rel[2] <= cup.rim_z)

    # -- internals -------------------------------------------------------------------------

    def _site_pos(self, site: int) -> np.ndarray:
        self._update_kinematics()
        return self.data.site_xpos[site].copy()

    def _update_kinematics(self) -> None:
        # after mj_step the derived quantities describe the state before the step
        if self._kinematics_stale:
            mujoco.mj_kinematics(self.model, self.data)
            self._kinematics_stale = False

    def _draw(self, std: float, size=None):
        """A zero-mean draw of standard deviation ``std``: normal, or uniform in +-sqrt(3) std."""
        if self._pert["distribution"] == "uniform":
            half = math.sqrt(3.0) * std
            return self.rng.uniform(-half, half, size=size)
        return self.rng.normal(0.0, std, size=size)

    def _measure_pose(self) -> None:
        """This tick's measured ball and rim positions: the true ones ``pose_delay`` ticks ago
        (the oldest kept at an episode's start), the previous measurement when this tick's
        sample is lost, plus white noise."""
        p = self._pert
        self._update_kinematics()
        qa = self._ball_qadr
        self._poses.append((self.steps, np.concatenate([self.data.qpos[qa:qa + 3],
                                                        self.data.site_xpos[self._rim_site]])))
        while len(self._poses) > self._pose_delay + 1:
            self._poses.popleft()
        if p["pose_loss"] > 0 and self._measured_pose is not None and self.rng.random() < p["pose_loss"]:
            return
        step, sample = self._poses[0]
        sample = sample.copy()
        if p["pose_noise_std"] > 0:
            sample += self.rng.normal(0.0, p["pose_noise_std"], 6)
        self._measured_pose, self._measured_step = sample, step

    def _draw_sensor_noise(self) -> None:
        p = self._pert
        self._q_noise = self.rng.normal(0.0, p["joint_position_noise_std"], self.n_joints)
        self._qd_noise = self.rng.normal(0.0, p["joint_velocity_noise_std"], self.n_joints)

    def _check_vector(self, x, name: str, n: int | None = None) -> np.ndarray:
        n = self.n_joints if n is None else n
        arr = np.array(x, dtype=float)          # a copy: the caller may reuse its buffer
        if arr.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
        # any nan or inf makes the sum non-finite; Python's sum of the floats is ~5x faster
        # than ndarray.sum() for a handful of numbers
        if not math.isfinite(sum(arr.tolist())):
            raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        return arr
