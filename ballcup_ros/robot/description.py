"""The robot every part of the graph shares: the URDF's joints and limits, plus what the URDF
cannot say - reflected motor inertia (armature) and the tool, the cup with the ball hanging
from it (``config/robot.yaml``).

The joint table is read from the URDF with the standard library, so nodes and checks that need
names and limits but no dynamics stay cheap. :func:`robot_description` returns the whole
description that MuJoCo (:mod:`ballcup_ros.sim.model`), Pinocchio
(:class:`ballcup_ros.robot.dynamics.InverseDynamics`) and every node build from.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ballcup_ros.common import resources
from ballcup_ros.common.params import (
    Param, ParameterError, flatten, in_range, load_defaults, load_parameter_file, non_negative, positive,
    unflatten, validate, vector)
from ballcup_ros.robot.cup import CupGeometry

__all__ = ["JointLimits", "joint_limits", "RobotDescription", "robot_description",
           "load_robot_config", "robot_from_file", "ROBOT_SCHEMA", "ROBOT_CONFIG", "MOVED_TO_ROBOT"]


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


ROBOT_SCHEMA = [
    Param("urdf", str, "robot description file ('' = the shipped urdf/wam7.urdf)"),
    Param("armature", "float[]", "kg m^2, reflected motor inertia per joint in URDF order"),
    Param("cup.mass", float, "kg", positive),
    Param("cup.inner_radius", float, "m", in_range(0.025, 0.2)),
    Param("cup.depth", float, "m", in_range(0.03, 0.3)),
    Param("cup.wall_thickness", float, "m", in_range(0.001, 0.05)),
    Param("cup.bottom_thickness", float, "m", in_range(0.002, 0.05)),
    Param("cup.mount_xyz", "float[]", "m, cup bottom in the flange frame", vector(3)),
    Param("cup.mount_rpy", "float[]", "rad, cup orientation in the flange frame", vector(3)),
    Param("ball_mass", float, "kg, the ball hanging from the cup (the controller's model)",
          in_range(0.0, 1.0)),
]

#: names other configurations used to carry, now parameters of the robot description
MOVED_TO_ROBOT = {name: f"'{name}' of config/robot.yaml" for name in
                  ("armature", "cup.mass", "cup.inner_radius", "cup.depth", "cup.wall_thickness",
                   "cup.bottom_thickness", "cup.mount_xyz", "cup.mount_rpy")}
MOVED_TO_ROBOT["joint_names"] = "the URDF's joints (config/robot.yaml: urdf)"


def load_robot_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The shipped ``config/robot.yaml`` with ``overrides`` (nested or dotted), validated.

    Returns
    -------
    dict
        Nested, e.g. ``cfg["cup"]["mass"]``; ``cfg["urdf"]`` is the resolved path (str).

    Raises
    ------
    ParameterError
        Naming the first invalid parameter (also an armature whose length is not the URDF's
        joint count, or a URDF that cannot be read).
    """
    flat = load_defaults("robot")
    if overrides:
        flat.update(flatten(dict(overrides)))
    flat = validate(ROBOT_SCHEMA, flat)
    path = Path(flat["urdf"]) if flat["urdf"] else resources.urdf_path()
    try:
        limits = joint_limits(str(path))
    except (OSError, ET.ParseError, ValueError) as exc:
        raise ParameterError("urdf", flat["urdf"], f"a readable URDF with joint limits ({exc})") from None
    n = len(limits.names)
    problem = vector(n, non_negative)(flat["armature"])
    if problem:
        raise ParameterError("armature", flat["armature"], f"{n} values (one per URDF joint): {problem}")
    flat["urdf"] = str(path)
    return unflatten(flat)


@dataclass(frozen=True)
class RobotDescription:
    """The arm and its tool, as MuJoCo, Pinocchio and the nodes all build them.

    Attributes
    ----------
    urdf_path : str
    limits : JointLimits
        Joint names and limits from the URDF.
    armature : ndarray, shape (n_joints,)
        kg m^2, reflected motor inertia (no URDF field; set alike in MuJoCo and Pinocchio).
    cup : CupGeometry
        The tool's shape and mass.
    cup_mount_xyz, cup_mount_rpy : ndarray, shape (3,)
        m and rad: the cup's outer bottom centre in the ``flange`` frame.
    ball_mass : float
        kg, the ball hanging from the cup as the controller's model holds it.
    """

    urdf_path: str
    limits: JointLimits
    armature: np.ndarray
    cup: CupGeometry
    cup_mount_xyz: np.ndarray
    cup_mount_rpy: np.ndarray
    ball_mass: float

    @property
    def joint_names(self) -> list[str]:
        return list(self.limits.names)

    @property
    def n_joints(self) -> int:
        return len(self.limits.names)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "RobotDescription":
        """From the nested output of :func:`load_robot_config`."""
        cup = cfg["cup"]
        return cls(urdf_path=cfg["urdf"], limits=joint_limits(cfg["urdf"]),
                   armature=np.asarray(cfg["armature"], dtype=float), cup=CupGeometry.from_config(cup),
                   cup_mount_xyz=np.asarray(cup["mount_xyz"], dtype=float),
                   cup_mount_rpy=np.asarray(cup["mount_rpy"], dtype=float),
                   ball_mass=float(cfg["ball_mass"]))


@lru_cache(maxsize=1)
def _shipped() -> RobotDescription:
    return RobotDescription.from_config(load_robot_config())


def robot_description(robot: "RobotDescription | Mapping[str, Any] | None" = None) -> RobotDescription:
    """The robot description: ``robot`` itself, the shipped one (None, cached), or the shipped
    one with ``robot`` as overrides of ``config/robot.yaml`` (a mapping)."""
    if isinstance(robot, RobotDescription):
        return robot
    if robot is None:
        return _shipped()
    return RobotDescription.from_config(load_robot_config(robot))


#: the parameter by which every node (and the sim's configuration) names its robot: the one
#: declaration that sim, torque, dmp and the learner share
ROBOT_CONFIG = Param("robot_config", str,
                     "robot description file in config/robot.yaml's layout ('' = the shipped arm)")


@lru_cache(maxsize=8)
def robot_from_file(path: str = "") -> RobotDescription:
    """The robot description of a ``robot:`` parameter file (config/robot.yaml's layout; values
    it leaves out keep the shipped ones); ``""`` = the shipped one. A relative ``urdf`` in the
    file is taken relative to the file. Raises ParameterError naming ``robot_config`` or the
    bad value."""
    if not path:
        return robot_description()
    try:
        values = load_parameter_file(path, "robot")
    except ParameterError as exc:
        raise ParameterError("robot_config", path, f"a robot parameter file ({exc.allowed})") from None
    urdf = values.get("urdf")
    if urdf and not Path(urdf).is_absolute():
        values["urdf"] = str(Path(path).resolve().parent / urdf)
    return RobotDescription.from_config(load_robot_config(values))
