"""The DMP's own rim path and how joint offsets move the rim along it (no ROS).

For a movement's reference ``q_k`` (one row per control tick, then its final posture held) this
holds the rim centre ``R_k`` (forward kinematics of the reference, not of the measured arm: the
path the catch corrects is the one the DMP will command) and, per tick, the damped
least-squares map ``P_k`` (n_joints, 3) from a rim offset ``o`` (m) to the joint offset that
moves the rim centre by ``o`` while keeping the cup's orientation:

    P_k = J_k^T (J_k J_k^T + lambda^2 I)^-1 [I_3; 0]     (J_k: the rim frame's 6 x n Jacobian)

A smooth offset ``o(t)`` then gives the joint reference ``q_k + P_k o``, its velocity
``qd_k + P_k do + dP_k o`` and acceleration ``qdd_k + P_k ddo + 2 dP_k do + ddP_k o`` (the
derivatives of ``P`` along the path by central differences).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["RimPath"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RimPath:
    """Rim positions and offset maps along a reference.

    Parameters
    ----------
    kinematics : CupKinematics
    q : ndarray, (m, n_joints)
        The movement's reference positions, rad, one row per tick (the hold is ``q[-1]``).
    dt : float
        s per tick.
    damping : float
        Damped least-squares lambda (m).
    """

    def __init__(self, kinematics, q: np.ndarray, dt: float, damping: float):
        q = np.asarray(q, dtype=float)
        m, n = q.shape
        self.dt, self.n_move = float(dt), m
        model, data, frame = kinematics.model, kinematics.data, kinematics.frame
        self.rim = np.empty((m, 3))
        jac = np.empty((m, 6, n))
        for k in range(m):
            pin.computeJointJacobians(model, data, q[k])      # forward kinematics included
            self.rim[k] = pin.updateFramePlacement(model, data, frame).translation
            jac[k] = pin.getFrameJacobian(model, data, frame, _LWA)
        jjt = jac @ np.transpose(jac, (0, 2, 1))
        jjt[:, np.arange(6), np.arange(6)] += float(damping) ** 2
        select = np.zeros((6, 3))
        select[:3, :3] = np.eye(3)
        # (m, n, 3): J^T (J J^T + l^2 I)^-1 on the position rows, the orientation held (0)
        self.maps = np.transpose(jac, (0, 2, 1)) @ np.linalg.solve(jjt, np.broadcast_to(select, (m, 6, 3)))
        self.d_maps = np.gradient(self.maps, self.dt, axis=0) if m > 2 else np.zeros_like(self.maps)
        self.dd_maps = np.gradient(self.d_maps, self.dt, axis=0) if m > 2 else np.zeros_like(self.maps)
        # the hold after the movement: the last posture, at rest
        self.d_maps[-1] = 0.0
        self.dd_maps[-1] = 0.0
        self.kinematics = kinematics
        self.q_end = q[-1].copy()

    def index(self, k: np.ndarray | int):
        """Row of tick ``k`` (ticks past the movement are the hold, its last row)."""
        return np.minimum(k, self.n_move - 1)

    def rim_at(self, k):
        """Rim centre(s) of the reference at tick(s) ``k``, (3,) or (n, 3) m."""
        return self.rim[self.index(k)]

    def moved_rim(self, q_row: np.ndarray) -> np.ndarray:
        """Rim centre (3,) m of the joint posture ``q_row`` (forward kinematics)."""
        return self.kinematics.pose(q_row)[0]
