"""The MuJoCo model of the arm, the cup and the ball on its string, built with MjSpec.

The arm and its cup come from the robot description (:mod:`ballcup_ros.robot.description`:
the URDF Pinocchio loads too, the armature and the cup of ``config/robot.yaml``); the ball,
the string and the contacts from the sim configuration:

* armature (reflected motor inertia) on every arm joint, as in the Pinocchio model;
* one torque motor per joint, limited to the URDF's effort limits;
* the cup, a child body of ``flange``: a bottom disc and a ring of wall boxes, with the
  mass properties of :class:`ballcup_ros.robot.cup.CupGeometry` (explicit inertia, the very
  numbers the Pinocchio payload uses); sites ``cup_anchor`` (outer bottom centre, where
  the string is tied) and ``cup_rim`` (rim centre, z out of the opening);
* the ball, a free body at the top level of the world (MuJoCo requires free joints
  there), tied to the anchor by the spatial tendon ``string``. The tendon is limited to
  the length range [0, L]: taut, the limit constraint holds the ball like an elastic
  pendulum (constraint stiffness and damping from ``string.stiffness`` / ``string.damping``
  per kg of ball, MuJoCo's direct ``solref = (-k/m, -b/m)`` form); slack, it exerts
  nothing, so the ball flies ballistically - the seed's pendulum/ballistic model.
* contacts: only ball-vs-everything. Arm, cup and floor geoms never collide with each
  other. Ball-cup contact stiffness is a time constant and its damping ratio follows
  from the configured coefficient of restitution.
"""
from __future__ import annotations

import re

import mujoco
import numpy as np

from ballcup_ros.robot.cup import restitution_to_dampratio, rpy_to_matrix
from ballcup_ros.robot.description import robot_description

__all__ = ["build_model", "build_spec", "string_solref", "N_WALL_SEGMENTS"]

N_WALL_SEGMENTS = 16
_STRING_SOLIMP = [0.99, 0.99, 0.001, 0.5, 2.0]
_CONTACT_SOLIMP = [0.95, 0.99, 0.001, 0.5, 2.0]
# collision bits: the ball has contype 1; everything it may hit has conaffinity 1.
_BALL_TYPE, _BALL_AFFINITY = 1, 0
_OBSTACLE_TYPE, _OBSTACLE_AFFINITY = 0, 1


def string_solref(stiffness: float, damping: float, ball_mass: float) -> list[float]:
    """MuJoCo direct-form solref of the string limit: (-k/m, -b/m) in 1/s^2 and 1/s."""
    return [-stiffness / ball_mass, -damping / ball_mass]


def _urdf_text(urdf_path) -> str:
    text = open(urdf_path, encoding="utf-8").read()
    # keep fixed links such as the flange (MuJoCo fuses them away by default)
    compiler = ('<mujoco><compiler fusestatic="false" discardvisual="true" '
                'balanceinertia="false" angle="radian"/></mujoco>')
    text, n = re.subn(r"(<robot\b[^>]*>)", r"\1" + compiler, text, count=1)
    if n != 1:
        raise ValueError(f"{urdf_path}: no <robot> element")
    return text


def build_spec(cfg: dict, robot=None) -> mujoco.MjSpec:
    """Build the MjSpec of the whole scene.

    Parameters
    ----------
    cfg : dict
        Validated nested sim configuration (:func:`ballcup_ros.sim.config.load_sim_config`).
    robot : RobotDescription or mapping, optional
        The arm and its cup (:func:`ballcup_ros.robot.description.robot_description`);
        default the shipped one.
    """
    robot = robot_description(robot)
    urdf_path = robot.urdf_path
    spec = mujoco.MjSpec.from_string(_urdf_text(urdf_path))
    spec.option.timestep = cfg["physics_timestep"]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    names = robot.joint_names
    for name, armature in zip(names, robot.armature):
        spec.joint(name).armature = armature

    contact_solref = [cfg["contact"]["timeconst"],
                      restitution_to_dampratio(cfg["contact"]["restitution"])]
    friction = [cfg["contact"]["friction"], 0.005, 0.0001]
    for geom in spec.geoms:  # the arm's collision geometry: obstacles for the ball only
        _as_obstacle(geom, contact_solref, friction)

    floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                    size=[3, 3, 0.1], rgba=[0.8, 0.8, 0.8, 1])
    _as_obstacle(floor, contact_solref, friction)

    _add_cup(spec, robot, contact_solref, friction)
    _add_ball_and_string(spec, cfg, contact_solref, friction)

    for name in names:
        lo, hi = spec.joint(name).actfrcrange
        act = spec.add_actuator(name=f"{name}_motor", target=name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [lo, hi]
    return spec


def _as_obstacle(geom, solref, friction) -> None:
    geom.contype, geom.conaffinity = _OBSTACLE_TYPE, _OBSTACLE_AFFINITY
    geom.solref, geom.solimp, geom.friction = solref, _CONTACT_SOLIMP, friction


def _add_cup(spec, robot, solref, friction) -> None:
    cup = robot.cup
    flange = spec.body("flange")
    if flange is None:
        raise ValueError("the robot description has no 'flange' link")
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rpy_to_matrix(robot.cup_mount_rpy).ravel())
    body = flange.add_body(name="cup", pos=robot.cup_mount_xyz, quat=quat)
    mass, com, inertia = cup.inertia()
    body.explicitinertial = True
    body.mass, body.ipos, body.inertia = mass, com, np.diag(inertia)

    rgba = [0.85, 0.55, 0.2, 1.0]
    bottom = body.add_geom(name="cup_bottom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                           size=[cup.outer_radius, cup.bottom_thickness / 2, 0],
                           pos=[0, 0, cup.bottom_thickness / 2], rgba=rgba)
    _as_obstacle(bottom, solref, friction)
    r_mid = cup.inner_radius + cup.wall_thickness / 2
    half_chord = 1.05 * np.pi * r_mid / N_WALL_SEGMENTS
    for i in range(N_WALL_SEGMENTS):
        a = 2 * np.pi * i / N_WALL_SEGMENTS
        wall = body.add_geom(name=f"cup_wall{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                             size=[cup.wall_thickness / 2, half_chord, cup.height / 2],
                             pos=[r_mid * np.cos(a), r_mid * np.sin(a), cup.height / 2],
                             quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)], rgba=rgba)
        _as_obstacle(wall, solref, friction)
    body.add_site(name="cup_anchor", pos=[0, 0, 0], size=[0.004, 0, 0])
    body.add_site(name="cup_rim", pos=[0, 0, cup.rim_z], size=[0.004, 0, 0])


def _add_ball_and_string(spec, cfg, solref, friction) -> None:
    ball_cfg, string_cfg = cfg["ball"], cfg["string"]
    ball = spec.worldbody.add_body(name="ball", pos=[0, 0, 0.5])
    ball.add_freejoint(name="ball_free")
    geom = ball.add_geom(name="ball", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                         size=[ball_cfg["radius"], 0, 0], mass=ball_cfg["mass"],
                         rgba=[0.2, 0.3, 0.9, 1.0], condim=3)
    geom.contype, geom.conaffinity = _BALL_TYPE, _BALL_AFFINITY
    geom.solref, geom.solimp, geom.friction = solref, _CONTACT_SOLIMP, friction
    ball.add_site(name="ball_centre", pos=[0, 0, 0], size=[0.003, 0, 0])

    tendon = spec.add_tendon(name="string", rgba=[0.1, 0.1, 0.1, 1], width=0.0015)
    tendon.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    tendon.range = [0.0, string_cfg["length"]]
    tendon.solref_limit = string_solref(string_cfg["stiffness"], string_cfg["damping"],
                                        ball_cfg["mass"])
    tendon.solimp_limit = _STRING_SOLIMP
    tendon.wrap_site("cup_anchor")
    tendon.wrap_site("ball_centre")


def build_model(cfg: dict, robot=None) -> mujoco.MjModel:
    """Compile the scene of :func:`build_spec`."""
    return build_spec(cfg, robot).compile()
