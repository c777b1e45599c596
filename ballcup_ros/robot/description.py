"""The robot description's joint table (names, limits), read from the URDF with the standard
library - for nodes and checks that need limits but no dynamics."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ballcup_ros.common import resources

__all__ = ["JointLimits", "joint_limits"]


@dataclass(frozen=True)
class JointLimits:
    """Limits of the arm's moving joints, in URDF order.

    Attributes
    ----------
    names : tuple of str
    lower, upper : ndarray, shape (n,)
        Position limits (rad).
    velocity : ndarray, shape (n,)
        Velocity limits (rad/s).
    effort : ndarray, shape (n,)
        Torque limits (N m).
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@lru_cache(maxsize=8)
def joint_limits(urdf_path=None) -> JointLimits:
    """Parse the revolute/prismatic joints of a URDF (default: the package's)."""
    path = str(urdf_path or resources.urdf_path())
    root = ET.parse(path).getroot()
    names, lo, hi, vel, eff = [], [], [], [], []
    for joint in root.iter("joint"):
        if joint.get("type") not in ("revolute", "prismatic"):
            continue
        limit = joint.find("limit")
        if limit is None:
            raise ValueError(f"{path}: joint {joint.get('name')!r} has no <limit>")
        names.append(joint.get("name"))
        lo.append(float(limit.get("lower", "-inf")))
        hi.append(float(limit.get("upper", "inf")))
        vel.append(float(limit.get("velocity", "inf")))
        eff.append(float(limit.get("effort", "inf")))
    return JointLimits(tuple(names), np.array(lo), np.array(hi), np.array(vel), np.array(eff))
