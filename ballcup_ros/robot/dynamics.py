"""Inverse dynamics of the arm with its cup, by Pinocchio, from the same URDF as MuJoCo.

No ROS here; the ``torque`` node wraps :class:`InverseDynamics`.

The model is the URDF's arm plus

* the cup as a payload rigidly attached at ``flange`` (the same mass, centre of mass and
  inertia as the MuJoCo model's cup body, from :class:`ballcup_ros.robot.cup.CupGeometry`);
* the same armature (reflected motor inertia) as the MuJoCo model, from the sim config;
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

from ballcup_ros.common import resources
from ballcup_ros.common.params import Param, in_range, load_defaults, one_of, positive, validate, vector
from ballcup_ros.sim.config import N_JOINTS, load_sim_config
from ballcup_ros.robot.cup import CupGeometry, rpy_to_matrix

__all__ = ["InverseDynamics", "TORQUE_SCHEMA", "load_torque_config", "all_finite"]

TORQUE_SCHEMA = [
    Param("mode", str, "computed or gravity_comp", one_of("computed", "gravity_comp")),
    Param("timing", str, "lockstep or realtime (torque node)", one_of("lockstep", "realtime")),
    Param("kp", "float[]", "N m/rad, 7 position gains", vector(N_JOINTS, positive)),
    Param("kd", "float[]", "N m s/rad, 7 velocity gains", vector(N_JOINTS, positive)),
    Param("watchdog_timeout", float, "s without a reference before holding", positive),
    Param("position_margin", float, "rad: references are stopped this short of the position limits",
          in_range(0.0, 0.5)),
]


def load_torque_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The shipped ``config/torque.yaml`` with ``overrides`` (dotted names), validated."""
    flat = load_defaults("torque")
    flat.update(overrides or {})
    return validate(TORQUE_SCHEMA, flat)


class InverseDynamics:
    """Rigid-body inverse dynamics and a computed-torque controller for the arm.

    Parameters
    ----------
    urdf_path : path-like, optional
        Robot description; default the package's ``urdf/wam7.urdf``.
    sim_config : mapping, optional
        Overrides of ``config/sim.yaml``: cup, ball, armature and joint names must be the
        ones the simulated (or real) robot has.
    kp, kd : array_like, shape (7,), optional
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

    def __init__(self, urdf_path=None, sim_config: Mapping[str, Any] | None = None,
                 kp=None, kd=None):
        cfg = load_sim_config(sim_config)
        gains = load_torque_config()
        self.kp = _vec(gains["kp"] if kp is None else kp, "kp")
        self.kd = _vec(gains["kd"] if kd is None else kd, "kd")
        model = pin.buildModelFromUrdf(str(urdf_path or resources.urdf_path()))
        names = [model.names[i] for i in range(1, model.njoints)]
        if names != list(cfg["joint_names"]):
            raise ValueError(f"URDF joints {names} differ from joint_names {cfg['joint_names']}")
        model.armature = np.asarray(cfg["armature"], dtype=float)

        flange = model.frames[model.getFrameId("flange")]
        mount = pin.SE3(rpy_to_matrix(cfg["cup"]["mount_rpy"]), np.asarray(cfg["cup"]["mount_xyz"]))
        cup_in_joint = flange.placement * mount
        mass, com, inertia = CupGeometry.from_config(cfg["cup"]).inertia()
        model.appendBodyToJoint(flange.parentJoint, pin.Inertia(mass, com, inertia), cup_in_joint)
        self._anchor_frame = model.addFrame(
            pin.Frame("cup_anchor", flange.parentJoint, cup_in_joint, pin.FrameType.OP_FRAME))
        self.model = model
        self.data = model.createData()
        self.joint_names = names
        self.torque_limits = model.effortLimit.copy()
        self.damping = model.damping.copy()
        self.ball_weight = cfg["ball"]["mass"] * float(np.linalg.norm(model.gravity.linear))
        self._load = np.array([0.0, 0.0, self.ball_weight, 0.0, 0.0, 0.0])

    # -- dynamics --------------------------------------------------------------------------

    def rnea(self, q, qd, qdd) -> np.ndarray:
        """Joint torques (7,) N m for accelerations ``qdd`` at state ``(q, qd)`` of the arm
        with its cup: M(q) qdd + C(q, qd) qd + g(q), armature included (no damping, no ball)."""
        return pin.rnea(self.model, self.data, _vec(q, "q"), _vec(qd, "qd"), _vec(qdd, "qdd")).copy()

    def feedforward(self, q, qd, qdd) -> np.ndarray:
        """Feed-forward torques (m, 7) N m of a sampled reference (m, 7) each:
        ``RNEA(q, qd, qdd) + damping qd`` - the computed torque without the feedback terms and
        without the hanging ball's static load (``string_load``, below 0.25 N m here; it
        costs more than the RNEA). Inputs must be finite (m, 7) arrays."""
        q, qd, qdd = (np.ascontiguousarray(x, dtype=float) for x in (q, qd, qdd))
        if q.ndim != 2 or q.shape[1] != N_JOINTS or qd.shape != q.shape or qdd.shape != q.shape:
            raise ValueError(f"q, qd, qdd must have one shape (m, {N_JOINTS}), got "
                             f"{q.shape}, {qd.shape}, {qdd.shape}")
        model, data = self.model, self.data
        out = np.empty_like(q)
        for i in range(len(q)):
            out[i] = pin.rnea(model, data, q[i], qd[i], qdd[i])
        out += qd * self.damping
        return out

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix (7, 7) kg m^2, armature included (symmetric)."""
        pin.crba(self.model, self.data, _vec(q, "q"))
        upper = np.triu(self.data.M)
        return upper + np.triu(upper, 1).T

    def bias(self, q, qd) -> np.ndarray:
        """Coriolis, centrifugal and gravity torques (7,) N m (MuJoCo's ``qfrc_bias``)."""
        return pin.nonLinearEffects(self.model, self.data, _vec(q, "q"), _vec(qd, "qd")).copy()

    def string_load(self, q) -> np.ndarray:
        """Torques (7,) N m that hold the hanging ball's weight at the string anchor."""
        return self._string_load(_vec(q, "q"))

    def _string_load(self, q: np.ndarray) -> np.ndarray:
        # J^T [0, 0, m g, 0, 0, 0]: the vertical row of the anchor's Jacobian, scaled
        jac = pin.computeFrameJacobian(self.model, self.data, q, self._anchor_frame,
                                       pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return jac[2] * self.ball_weight

    def gravity(self, q) -> np.ndarray:
        """Torques (7,) N m that hold the arm, the cup and the hanging ball at rest at ``q``."""
        q = _vec(q, "q")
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
            q, qd, q_ref, qd_ref, qdd_ref = map(_shaped, args, _CT_ARGS)
        tau = pin.rnea(self.model, self.data, q, qd, qdd_ref) + self._string_load(q)
        tau += self.damping * qd + self.kp * (q_ref - q) + self.kd * (qd_ref - qd)
        if not all_finite(tau):             # find the culprit only on the slow path
            for name, value in zip(_CT_ARGS, args):
                _vec(value, name)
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


def _shaped(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have shape ({N_JOINTS},), got {arr.shape}")
    return arr


def _vec(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have shape ({N_JOINTS},), got {arr.shape}")
    if not all_finite(arr):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr
