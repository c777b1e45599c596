"""Inverse dynamics of the arm with its cup, by Pinocchio, from the same URDF as MuJoCo.

No ROS here; the ``torque`` node wraps :class:`InverseDynamics`.

The model is the URDF's arm plus

* the cup as a payload rigidly attached at ``flange`` (the same mass, centre of mass and
  inertia as the MuJoCo model's cup body, from :class:`ballcup_ros.robot.cup.CupGeometry`);
* the same armature (reflected motor inertia) as the MuJoCo model, from the robot description;
* the joint damping of the URDF (MuJoCo applies it as a passive force, so the
  computed torque adds ``damping * qd`` to cancel it).

The ball is not a rigid part of the arm. :meth:`InverseDynamics.gravity` and the
feed-forward of :meth:`InverseDynamics.computed_torque` add its weight as a static load
at the string anchor (``J_anchor^T [0, 0, m_ball g]``) - exact while the ball hangs at
rest, an approximation while it swings, which the feedback absorbs.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from ballcup_ros.common.params import (
    Param, ParameterError, in_range, load_defaults, one_of, positive, validate)
from ballcup_ros.robot.cup import rpy_to_matrix
from ballcup_ros.robot.description import ROBOT_CONFIG, robot_description

__all__ = ["InverseDynamics", "TORQUE_SCHEMA", "load_torque_config", "all_finite"]



TORQUE_SCHEMA = [
    Param("mode", str, "computed or gravity_comp", one_of("computed", "gravity_comp")),
    Param("timing", str, "lockstep or realtime (torque node)", one_of("lockstep", "realtime")),
    ROBOT_CONFIG,
    Param("kp", "float[]", "N m/rad, position gain per joint (one per URDF joint)", positive),
    Param("kd", "float[]", "N m s/rad, velocity gain per joint (one per URDF joint)", positive),
    Param("watchdog_timeout", float, "s without a reference before holding", positive),
    Param("position_margin", float, "rad: references are stopped this short of the position limits",
          in_range(0.0, 0.5)),
    Param("qos.joint_states", str, "subscription reliability of /joint_states (torque node): reliable or "
          "best_effort", one_of("reliable", "best_effort")),
]


def load_torque_config(overrides: Mapping[str, Any] | None = None, n_joints: int | None = None) -> dict[str, Any]:
    """The shipped ``config/torque.yaml`` with ``overrides`` (dotted names), validated; with
    ``n_joints``, the gains must have one value per joint."""
    flat = load_defaults("torque")
    flat.update(overrides or {})
    out = validate(TORQUE_SCHEMA, flat)
    for name in ("kp", "kd"):
        if n_joints is not None and len(out[name]) != n_joints:
            raise ParameterError(name, out[name], f"{n_joints} gains, one per joint of the robot")
    return out


class InverseDynamics:
    """Rigid-body inverse dynamics and a computed-torque controller for the arm.

    Parameters
    ----------
    robot : RobotDescription or mapping, optional
        The arm, its armature and its cup with the hanging ball
        (:func:`ballcup_ros.robot.description.robot_description`); default the shipped one,
        a mapping overrides ``config/robot.yaml``.
    kp, kd : array_like, shape (n_joints,), optional
        PD gains (N m/rad, N m s/rad); default ``config/torque.yaml``.

    Attributes
    ----------
    model, data : pinocchio.Model, pinocchio.Data
        The Pinocchio model and its scratch data.
    torque_limits : ndarray, shape (7,)
        Effort limits of the URDF (N m).
    damping : ndarray, shape (7,)
        Joint viscous damping of the URDF (N m s/rad).
    """

    def __init__(self, robot=None, kp=None, kd=None):
        self.robot = robot = robot_description(robot)
        self.n_joints = robot.n_joints
        gains = load_torque_config()
        self.kp = _vec(gains["kp"] if kp is None else kp, "kp", self.n_joints)
        self.kd = _vec(gains["kd"] if kd is None else kd, "kd", self.n_joints)
        model = pin.buildModelFromUrdf(robot.urdf_path)
        names = [model.names[i] for i in range(1, model.njoints)]
        if names != robot.joint_names:
            raise ValueError(f"Pinocchio's joints {names} differ from the URDF's {robot.joint_names}")
        model.armature = np.asarray(robot.armature, dtype=float)

        flange = model.frames[model.getFrameId("flange")]
        mount = pin.SE3(rpy_to_matrix(robot.cup_mount_rpy), np.asarray(robot.cup_mount_xyz))
        cup_in_joint = flange.placement * mount
        mass, com, inertia = robot.cup.inertia()
        model.appendBodyToJoint(flange.parentJoint, pin.Inertia(mass, com, inertia), cup_in_joint)
        self._anchor_frame = model.addFrame(
            pin.Frame("cup_anchor", flange.parentJoint, cup_in_joint, pin.FrameType.OP_FRAME))
        self.model = model
        self.data = model.createData()
        self.joint_names = names
        self.torque_limits = model.effortLimit.copy()
        self.damping = model.damping.copy()
        self.ball_weight = robot.ball_mass * float(np.linalg.norm(model.gravity.linear))
        self._load = np.array([0.0, 0.0, self.ball_weight, 0.0, 0.0, 0.0])

    # -- dynamics --------------------------------------------------------------------------

    def rnea(self, q, qd, qdd) -> np.ndarray:
        """Joint torques (7,) N m for accelerations ``qdd`` at state ``(q, qd)`` of the arm
        with its cup: M(q) qdd + C(q, qd) qd + g(q), armature included (no damping, no ball)."""
        n = self.n_joints
        return pin.rnea(self.model, self.data, _vec(q, "q", n), _vec(qd, "qd", n), _vec(qdd, "qdd", n)).copy()

    def feedforward(self, q, qd, qdd) -> np.ndarray:
        """Feed-forward torques (m, 7) N m of a sampled reference (m, 7) each:
        ``RNEA(q, qd, qdd) + damping qd`` - the computed torque without the feedback terms and
        without the hanging ball's static load (``string_load``, below 0.25 N m here; it
        costs more than the RNEA). Inputs must be finite (m, 7) arrays."""
        q, qd, qdd = (np.ascontiguousarray(x, dtype=float) for x in (q, qd, qdd))
        if q.ndim != 2 or q.shape[1] != self.n_joints or qd.shape != q.shape or qdd.shape != q.shape:
            raise ValueError(f"q, qd, qdd must have one shape (m, {self.n_joints}), got "
                             f"{q.shape}, {qd.shape}, {qdd.shape}")
        model, data = self.model, self.data
        out = np.empty_like(q)
        for i in range(len(q)):
            out[i] = pin.rnea(model, data, q[i], qd[i], qdd[i])
        out += qd * self.damping
        return out

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix (7, 7) kg m^2, armature included (symmetric)."""
        pin.crba(self.model, self.data, _vec(q, "q", self.n_joints))
        upper = np.triu(self.data.M)
        return upper + np.triu(upper, 1).T

    def bias(self, q, qd) -> np.ndarray:
        """Coriolis, centrifugal and gravity torques (7,) N m (MuJoCo's ``qfrc_bias``)."""
        n = self.n_joints
        return pin.nonLinearEffects(self.model, self.data, _vec(q, "q", n), _vec(qd, "qd", n)).copy()

    def string_load(self, q) -> np.ndarray:
        """Torques (7,) N m that hold the hanging ball's weight at the string anchor."""
        return self._string_load(_vec(q, "q", self.n_joints))

    def _string_load(self, q: np.ndarray) -> np.ndarray:
        # J^T [0, 0, m g, 0, 0, 0]: the vertical row of the anchor's Jacobian, scaled
        jac = pin.computeFrameJacobian(self.model, self.data, q, self._anchor_frame,
                                       pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return jac[2] * self.ball_weight

    def gravity(self, q) -> np.ndarray:
        """Torques (7,) N m that hold the arm, the cup and the hanging ball at rest at ``q``."""
        q = _vec(q, "q", self.n_joints)
        return pin.computeGeneralizedGravity(self.model, self.data, q) + self._string_load(q)

    # -- control ---------------------------------------------------------------------------

    def computed_torque(self, q, qd, q_ref, qd_ref, qdd_ref, *, saturate: bool = True,
                        check: bool = True) -> np.ndarray:
        """Computed-torque control law, shape (7,) N m.

        ``tau = RNEA(q, qd, qdd_ref) + damping*qd + string_load(q)
        + Kp (q_ref - q) + Kd (qd_ref - qd)``, clipped at the torque limits when
        ``saturate``.

        ``check=False`` skips the shape checks of the inputs, which must then be float
        arrays of shape (7,) (the direct episode loop's own buffers); a non-finite result
        is still caught.

        Raises
        ------
        ValueError
            An input is not 7 finite numbers.
        """
        args = (q, qd, q_ref, qd_ref, qdd_ref)
        if check:
            q, qd, q_ref, qd_ref, qdd_ref = (_shaped(a, name, self.n_joints) for a, name in zip(args, _CT_ARGS))
        tau = pin.rnea(self.model, self.data, q, qd, qdd_ref) + self._string_load(q)
        tau += self.damping * qd + self.kp * (q_ref - q) + self.kd * (qd_ref - qd)
        if not all_finite(tau):             # find the culprit only on the slow path
            for name, value in zip(_CT_ARGS, args):
                _vec(value, name, self.n_joints)
            raise ValueError(f"computed torque is not finite: {tau.tolist()}")
        return self.saturate(tau)[0] if saturate else tau

    def saturate(self, tau) -> tuple[np.ndarray, int]:
        """Clip torques at the limits; returns the clipped (7,) array and how many were clipped."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape == self.torque_limits.shape and all(
                -lim <= t <= lim for t, lim in zip(tau.tolist(), self.torque_limits.tolist())):
            return tau.copy(), 0            # the usual case, without numpy's per-call overhead
        clipped = np.minimum(np.maximum(tau, -self.torque_limits), self.torque_limits)
        return clipped, int(np.count_nonzero(clipped != tau))


_CT_ARGS = ("q", "qd", "q_ref", "qd_ref", "qdd_ref")


def all_finite(arr: np.ndarray) -> bool:
    """True when no element of the float array ``arr`` is nan or inf.

    Any nan or inf makes the sum non-finite; Python's sum of the floats is ~5x faster than
    ``ndarray.sum()`` for a handful of numbers (the control loop checks a few each tick)."""
    return math.isfinite(sum(arr.tolist()))


def _shaped(x, name: str, n: int) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _vec(x, name: str, n: int) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not all_finite(arr):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr
