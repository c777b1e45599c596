"""Cartesian cup accelerations -> joint accelerations, by differential inverse kinematics on
the Pinocchio model (no ROS).

The SARSA swing-up (``ballcup_ros.sarsa_episode``) commands the cup's acceleration along one
Cartesian direction; the catch commands it in the horizontal plane. This module turns such a
command into a joint reference ``(q, qd, qdd)`` for the same computed-torque controller that
runs DMPs (``InverseDynamics.computed_torque`` directly, the ``torque`` node over ROS).

Task: the pose of the rim-centre frame ``cup_rim`` (6 DoF, world-aligned). With the frame
Jacobian J (6, 7) and the drift ``dJ qd`` (Pinocchio's classical frame acceleration at zero
joint acceleration), the joint accelerations are

    qdd = J# (xdd_des - dJ qd) + (I - J# J) qdd_posture,
    J#  = J^T (J J^T + lambda^2 I)^-1                    (damped least squares)
    qdd_posture = kp_posture (q_posture - q) - kd_posture qd

``xdd_des`` is the commanded linear acceleration on the free axes plus a PD law that holds
the other position axes and the orientation of a target pose. The redundant seventh joint
follows the posture task in the null space. The model is ``InverseDynamics``' (the one URDF
with the cup payload), with one extra frame at the rim centre.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from ballcup_ros.robot.dynamics import InverseDynamics

__all__ = ["CupKinematics", "CupReference"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class CupKinematics:
    """Kinematics of the cup's rim-centre frame and the differential IK on top of it.

    Parameters
    ----------
    dynamics : InverseDynamics, optional
        Whose Pinocchio model (and robot description) to use; a copy of the model gets the
        rim frame. Default: built for ``robot``.
    robot : RobotDescription or mapping, optional
        The arm and its cup (default the shipped one).
    damping : float
        Damped-least-squares lambda (dimensionless on the task's SI units), >= 0.
    """

    def __init__(self, dynamics=None, robot=None, damping: float = 1e-3):
        if not damping >= 0:
            raise ValueError(f"damping must be >= 0, got {damping!r}")
        dyn = dynamics if dynamics is not None else InverseDynamics(robot)
        self.n_joints = dyn.n_joints
        model = pin.Model(dyn.model)                 # a copy: leave the controller's model alone
        anchor = model.frames[model.getFrameId("cup_anchor")]
        rim_z = dyn.robot.cup.rim_z
        rim = anchor.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, rim_z]))
        self.frame = model.addFrame(pin.Frame("cup_rim", anchor.parentJoint, rim, pin.FrameType.OP_FRAME))
        self.anchor_frame = model.getFrameId("cup_anchor")
        self.model, self.data = model, model.createData()
        self.damping = float(damping)
        self._zero = np.zeros(self.n_joints)
        self.robot = dyn.robot
        self.rim_height = rim_z             # m from the string anchor to the rim centre

    # -- kinematics ------------------------------------------------------------------------
    def pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Rim centre (3,) m and orientation (3, 3) of the cup frame (z out of the opening)."""
        pin.framesForwardKinematics(self.model, self.data, _vec(q, "q", self.n_joints))
        oMf = self.data.oMf[self.frame]
        return oMf.translation.copy(), oMf.rotation.copy()

    def rim_path(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Rim centres (n, 3) m and cup axes (n, 3) (unit, out of the opening) along joint
        positions ``q`` (n, n_joints) rad: the cup of a recorded episode where no motion
        capture tracks it."""
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ValueError(f"q: expected shape (n, {self.n_joints}), got {q.shape}")
        pos, axis = np.empty((len(q), 3)), np.empty((len(q), 3))
        for k, row in enumerate(q):
            p, rot = self.pose(row)
            pos[k], axis[k] = p, rot[:, 2]
        return pos, axis

    def anchor(self, q) -> np.ndarray:
        """String anchor (cup's outer bottom centre) (3,) m, world."""
        pin.framesForwardKinematics(self.model, self.data, _vec(q, "q", self.n_joints))
        return self.data.oMf[self.anchor_frame].translation.copy()

    def velocity(self, q, qd) -> np.ndarray:
        """Rim-frame spatial velocity (6,): linear m/s then angular rad/s, world-aligned."""
        q, qd = _vec(q, "q", self.n_joints), _vec(qd, "qd", self.n_joints)
        pin.forwardKinematics(self.model, self.data, q, qd)
        return pin.getFrameVelocity(self.model, self.data, self.frame, _LWA).vector.copy()

    def jacobian_and_drift(self, q, qd) -> tuple[np.ndarray, np.ndarray]:
        """Frame Jacobian J (6, 7) and drift dJ qd (6,) (m/s^2, rad/s^2), world-aligned."""
        q, qd = _vec(q, "q", self.n_joints), _vec(qd, "qd", self.n_joints)
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q, qd, np.zeros(self.n_joints))
        pin.updateFramePlacements(m, d)
        drift = pin.getFrameClassicalAcceleration(m, d, self.frame, _LWA).vector.copy()
        jac = pin.computeFrameJacobian(m, d, q, self.frame, _LWA)
        return jac, drift

    # -- differential IK -------------------------------------------------------------------
    def joint_acceleration(self, q, qd, task_acc, qdd_posture=None) -> np.ndarray:
        """Joint accelerations (7,) rad/s^2 that realise the rim frame's spatial acceleration
        ``task_acc`` (6,) (linear m/s^2, angular rad/s^2, world-aligned) in the least-squares
        sense, with ``qdd_posture`` (7,) projected into the task's null space."""
        task_acc = np.asarray(task_acc, dtype=float)
        if task_acc.shape != (6,) or not np.all(np.isfinite(task_acc)):
            raise ValueError(f"task_acc must be 6 finite numbers, got {task_acc.tolist()}")
        jac, drift = self.jacobian_and_drift(q, qd)
        post = None if qdd_posture is None else _vec(qdd_posture, "qdd_posture", self.n_joints)
        return self._solve(jac, drift, task_acc, post)

    def _solve(self, jac, drift, task_acc, post) -> np.ndarray:
        # qdd = J#(xdd - dJ qd) + (I - J# J) p  =  p + J^T (J J^T + l^2 I)^-1 (xdd - dJ qd - J p)
        jjt = jac @ jac.T
        jjt[np.diag_indices(6)] += self.damping ** 2
        if post is None:
            return jac.T @ np.linalg.solve(jjt, task_acc - drift)
        return post + jac.T @ np.linalg.solve(jjt, task_acc - drift - jac @ post)

    def _state(self, q, qd):
        """Pose, spatial velocity, Jacobian and drift of the rim frame from one kinematics pass."""
        m, d, f = self.model, self.data, self.frame
        pin.forwardKinematics(m, d, q, qd, self._zero)
        oMf = pin.updateFramePlacement(m, d, f)
        vel = pin.getFrameVelocity(m, d, f, _LWA).vector
        drift = pin.getFrameClassicalAcceleration(m, d, f, _LWA).vector
        pin.computeJointJacobians(m, d, q)
        jac = pin.getFrameJacobian(m, d, f, _LWA)
        return oMf.translation.copy(), oMf.rotation.copy(), vel, jac, drift


class CupReference:
    """A joint reference that moves the cup by commanded Cartesian accelerations.

    The reference state ``(q, qd)`` is integrated from the differential IK's joint
    accelerations (semi-implicit Euler over the control period ``dt``), so the sequence of
    references is a smooth, feasible joint trajectory that the computed-torque controller
    tracks; its joint velocities stay within the URDF's velocity limits. Axes that are not commanded are held at the target pose by a PD law on the
    *reference's* own pose (stiffness ``kp_task``, damping ``kd_task``), which also removes
    the integration drift.

    Parameters
    ----------
    kinematics : CupKinematics
    q0 : array_like, (7,)
        Start posture (rad); also the posture of the null-space task.
    dt : float
        Control period (s).
    kp_task, kd_task : float
        1/s^2, 1/s: PD gains holding the uncommanded axes and the orientation.
    kp_posture, kd_posture : float
        1/s^2, 1/s: null-space posture gains.
    """

    def __init__(self, kinematics: CupKinematics, q0, dt: float, *, kp_task: float = 400.0,
                 kd_task: float = 40.0, kp_posture: float = 25.0, kd_posture: float = 10.0):
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        self.kin = kinematics
        self.dt = float(dt)
        self.kp_task, self.kd_task = float(kp_task), float(kd_task)
        self.kp_posture, self.kd_posture = float(kp_posture), float(kd_posture)
        self.q_posture = _vec(q0, "q0", kinematics.n_joints).copy()
        self.qd_max = kinematics.robot.limits.velocity.copy()   # rad/s, the URDF's velocity limits
        self.reset(q0)

    def reset(self, q0=None) -> None:
        """Reference at ``q0`` (default the start posture) at rest; target pose = its pose."""
        self.q = (self.q_posture if q0 is None else _vec(q0, "q0", self.kin.n_joints)).copy()
        self.qd = np.zeros(self.kin.n_joints)
        self.qdd = np.zeros(self.kin.n_joints)
        self.target_pos, self.target_rot = self.kin.pose(self.q)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference's rim centre (3,) m and cup orientation (3, 3)."""
        return self.kin.pose(self.q)

    def step(self, lin_acc, free) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the reference by one control period.

        Parameters
        ----------
        lin_acc : array_like, (3,), or callable
            Commanded rim-centre acceleration (m/s^2, world); used on the ``free`` axes. A
            callable is called as ``lin_acc(pos, vel)`` with the reference's rim position (3,)
            m and velocity (3,) m/s at this tick and returns the acceleration.
        free : array_like of bool, (3,)
            World axes x, y, z that follow ``lin_acc``; the others are held at the target.

        Returns
        -------
        q, qd, qdd : ndarray, (7,)
            The reference for this tick: position (rad), velocity (rad/s) at the start of
            the period and the acceleration (rad/s^2) applied during it.
        """
        pos, rot, vel, jac, drift = self.kin._state(self.q, self.qd)
        if callable(lin_acc):
            lin_acc = lin_acc(pos, vel[:3].copy())
        lin_acc = np.asarray(lin_acc, dtype=float)
        free = np.asarray(free, dtype=bool)
        if lin_acc.shape != (3,) or free.shape != (3,):
            raise ValueError(f"lin_acc and free must have shape (3,), got {lin_acc.shape}, {free.shape}")
        if not np.all(np.isfinite(lin_acc)):
            raise ValueError(f"lin_acc must be finite, got {lin_acc.tolist()}")
        hold = self.kp_task * (self.target_pos - pos) - self.kd_task * vel[:3]
        acc = np.where(free, lin_acc, hold)
        rot_err = pin.log3(self.target_rot @ rot.T)          # world-frame rotation error
        ang = self.kp_task * rot_err - self.kd_task * vel[3:]
        posture = self.kp_posture * (self.q_posture - self.q) - self.kd_posture * self.qd
        qdd = self.kin._solve(jac, drift, np.concatenate([acc, ang]), posture)
        qd_next = self.qd + qdd * self.dt
        if np.any(np.abs(qd_next) > self.qd_max):        # never ask for more than the joints can do
            qd_next = np.clip(qd_next, -self.qd_max, self.qd_max)
            qdd = (qd_next - self.qd) / self.dt
        out = (self.q, self.qd, qdd)
        self.qdd = qdd
        self.qd = qd_next
        self.q = self.q + self.qd * self.dt
        return out


def _vec(x, name: str, n: int) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr
