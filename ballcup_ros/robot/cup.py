"""The toy's geometry and mass properties, shared by the MuJoCo and the Pinocchio models.

Pure numpy: nothing here simulates, it only describes the cup so that both physics
libraries carry exactly the same payload.

Cup frame: origin at the centre of the cup's outer bottom face (where the string is
tied), z along the cup's axis out of the opening. The inner bottom surface is at
``z = bottom_thickness``, the rim centre at ``z = bottom_thickness + depth``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CupGeometry", "rpy_to_matrix", "restitution_to_dampratio"]


def rpy_to_matrix(rpy) -> np.ndarray:
    """Rotation matrix (3, 3) of URDF roll-pitch-yaw angles (rad): R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def restitution_to_dampratio(e: float) -> float:
    """Damping ratio of a linear spring-damper contact with coefficient of restitution ``e``.

    For a damped oscillator the rebound speed ratio is exp(-pi*zeta/sqrt(1-zeta^2)),
    so zeta = -ln(e) / sqrt(pi^2 + ln(e)^2). ``e = 0`` gives critical damping (1.0).
    """
    if not 0.0 <= e < 1.0:
        raise ValueError(f"restitution must be in [0, 1), got {e!r}")
    if e == 0.0:
        return 1.0
    le = np.log(e)
    return float(-le / np.sqrt(np.pi ** 2 + le ** 2))


@dataclass(frozen=True)
class CupGeometry:
    """A cylindrical cup: a bottom disc and a thin wall, of uniform density.

    Parameters
    ----------
    mass : float
        Total mass (kg).
    inner_radius, depth, wall_thickness, bottom_thickness : float
        Dimensions (m); ``depth`` is from the inner bottom surface to the rim.
    """

    mass: float
    inner_radius: float
    depth: float
    wall_thickness: float
    bottom_thickness: float

    @classmethod
    def from_config(cls, cup_cfg: dict) -> "CupGeometry":
        """Build from the ``cup`` section of the robot configuration (config/robot.yaml)."""
        return cls(cup_cfg["mass"], cup_cfg["inner_radius"], cup_cfg["depth"],
                   cup_cfg["wall_thickness"], cup_cfg["bottom_thickness"])

    @property
    def outer_radius(self) -> float:
        return self.inner_radius + self.wall_thickness

    @property
    def height(self) -> float:
        """Outer height (m): bottom plus inner depth."""
        return self.bottom_thickness + self.depth

    @property
    def rim_z(self) -> float:
        """z of the rim centre in the cup frame (m)."""
        return self.height

    @property
    def bottom_z(self) -> float:
        """z of the inner bottom surface in the cup frame (m)."""
        return self.bottom_thickness

    def inertia(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Mass properties in the cup frame.

        Returns
        -------
        mass : float
            kg.
        com : ndarray, shape (3,)
            Centre of mass (m), on the axis.
        inertia : ndarray, shape (3, 3)
            Rotational inertia about the centre of mass (kg m^2), diagonal.
        """
        ro, ri, tb, h = self.outer_radius, self.inner_radius, self.bottom_thickness, self.height
        v_bottom = np.pi * ro ** 2 * tb
        v_wall = np.pi * (ro ** 2 - ri ** 2) * (h - tb)
        rho = self.mass / (v_bottom + v_wall)
        m_b, m_w = rho * v_bottom, rho * v_wall
        z_b, z_w = tb / 2, tb + (h - tb) / 2
        com_z = (m_b * z_b + m_w * z_w) / self.mass
        # each part about its own centre (solid / hollow cylinders), then parallel axes
        ixx_b = m_b * (3 * ro ** 2 + tb ** 2) / 12
        izz_b = m_b * ro ** 2 / 2
        hw = h - tb
        ixx_w = m_w * (3 * (ro ** 2 + ri ** 2) + hw ** 2) / 12
        izz_w = m_w * (ro ** 2 + ri ** 2) / 2
        ixx = ixx_b + m_b * (z_b - com_z) ** 2 + ixx_w + m_w * (z_w - com_z) ** 2
        return self.mass, np.array([0.0, 0.0, com_z]), np.diag([ixx, ixx, izz_b + izz_w])
