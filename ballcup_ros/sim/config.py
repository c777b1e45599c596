"""Schema and loader of the simulated toy and physics (``config/sim.yaml``).

Read by :class:`ballcup_ros.sim.simulator.BallCupSim` and the ``sim`` node only: the ball, the
string, contacts, time steps and perturbations of the simulated world, and the timing of the
sim node's hardware mode (``hardware.*``: stamp jitter, motion capture rate, latency, loss) and
the rate of its 3D scene topics (``scene.tf_every``: /tf and /scene/markers).
The arm and its cup are the robot description's (``config/robot.yaml``,
:mod:`ballcup_ros.robot.description`).
"""
from __future__ import annotations

import re

from typing import Any, Mapping

from ballcup_ros.common.params import (
    Param, ParameterError, flatten, in_range, load_defaults, non_negative, one_of, unflatten, validate)
from ballcup_ros.robot.description import MOVED_TO_ROBOT, ROBOT_CONFIG, robot_description, robot_from_file

__all__ = ["SIM_SCHEMA", "load_sim_config", "HARDER_PERTURBATION"]

#: A harder perturbation set than config/sim.yaml's (docs/robustness.md): uniform draws, string
#: length +-5 %, ball mass +-20 %, ball start offset up to 2 cm per horizontal axis, command delay
#: 0-2 ticks, ball and rim positions with 1 mm noise, 0-10 ms late, 5 % of the samples lost.
#: ``BallCupSim(HARDER_PERTURBATION, rng=...)``.
HARDER_PERTURBATION = {"perturbation": {
    "enabled": True, "distribution": "uniform",
    "string_length_std": 0.05 * 0.40 / 3 ** 0.5, "ball_mass_std": 0.20 / 3 ** 0.5,
    "ball_start_std": 0.02 / 3 ** 0.5, "command_delay_max": 2,
    "pose_noise_std": 0.001, "pose_delay_max": 5, "pose_loss": 0.05}}

def frame_prefix_check(x) -> str | None:
    """'' or path segments of letters, digits and underscores, each ending in '/' ('robot_0/')."""
    ok = x == "" or (isinstance(x, str) and re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*/)+", x) is not None)
    return None if ok else "'' or a tf frame prefix such as 'robot_0/' (letters, digits, _, ending in /)"


SIM_SCHEMA = [
    Param("mode", str, "lockstep, realtime or hardware (sim node)",
          one_of("lockstep", "realtime", "hardware")),
    ROBOT_CONFIG,
    Param("seed", int, "seed of the perturbation generator (and of hardware mode's jitter and "
          "loss draws, a generator of their own)", non_negative),
    Param("control_period", float, "s per command", in_range(1e-4, 0.1)),
    Param("physics_timestep", float, "s per physics step", in_range(1e-5, 0.1)),
    Param("start_posture", "float[]", "rad, one angle per joint of the robot description"),
    Param("ball.radius", float, "m", in_range(0.005, 0.1)),
    Param("ball.mass", float, "kg", in_range(0.001, 1.0)),
    Param("string.length", float, "m", in_range(0.1, 1.0)),
    Param("string.stiffness", float, "N/m", in_range(10.0, 1e6)),
    Param("string.damping", float, "N s/m", non_negative),
    Param("contact.restitution", float, "coefficient of restitution", in_range(0.0, 1.0, hi_open=True)),
    Param("contact.friction", float, "sliding friction coefficient", non_negative),
    Param("contact.timeconst", float, "s", in_range(1e-4, 0.1)),
    Param("perturbation.enabled", bool, "true to vary episodes"),
    Param("perturbation.ball_start_std", float, "m", non_negative),
    Param("perturbation.string_length_std", float, "m", in_range(0.0, 0.05)),
    Param("perturbation.ball_mass_std", float, "relative", in_range(0.0, 0.5)),
    Param("perturbation.joint_position_noise_std", float, "rad", non_negative),
    Param("perturbation.joint_velocity_noise_std", float, "rad/s", non_negative),
    Param("perturbation.command_delay_max", int, "control periods", in_range(0, 50)),
    Param("perturbation.distribution", str, "normal: ball start, string length and ball mass drawn "
          "from normal distributions of the given stds; uniform: from uniform ones of the same stds "
          "(+-sqrt(3) std)", one_of("normal", "uniform")),
    Param("perturbation.pose_noise_std", float, "m, white noise on the measured ball and rim positions",
          in_range(0.0, 0.05)),
    Param("perturbation.pose_delay_max", int, "control periods; each episode draws how old the "
          "measured ball and rim positions are, in 0..max", in_range(0, 50)),
    Param("perturbation.pose_loss", float, "fraction of ticks whose ball and rim sample is lost (the "
          "previous one is measured again)", in_range(0.0, 0.5)),
    Param("hardware.stamp_jitter", float,
          "s, std of the Gaussian jitter on the /joint_states and motion capture stamps (mode hardware)",
          in_range(0.0, 0.002)),
    Param("hardware.mocap_rate", float, "Hz, motion capture samples of /ball/pose and /cup/pose "
          "(mode hardware)", in_range(1.0, 1000.0)),
    Param("hardware.mocap_latency", float, "s from a motion capture sample to its publication "
          "(mode hardware)", in_range(0.0, 0.1)),
    Param("hardware.mocap_loss", float, "fraction of motion capture samples lost, per body "
          "(mode hardware)", in_range(0.0, 0.5)),
    Param("hardware.state_loss", float, "fraction of /joint_states lost (mode hardware)",
          in_range(0.0, 0.5)),
    Param("scene.tf_every", int, "control ticks between two /tf and /scene/markers messages of the "
          "sim node (10 = 50 Hz at 500 Hz); 0 = neither", in_range(0, 100000)),
    Param("scene.frame_prefix", str, "prefix of every frame id the sim node publishes ('' or e.g. "
          "'robot_0/': several robots on one /tf)", frame_prefix_check),
]


def load_sim_config(overrides: Mapping[str, Any] | None = None, robot=None) -> dict[str, Any]:
    """The shipped ``config/sim.yaml`` with ``overrides`` applied, validated.

    Parameters
    ----------
    overrides : mapping, optional
        Nested (``{"string": {"length": 0.35}}``) or dotted (``{"string.length": 0.35}``)
        values replacing the defaults.
    robot : RobotDescription or mapping, optional
        The arm the start posture must fit (default: the ``robot_config`` file's, '' = the
        shipped one).

    Returns
    -------
    dict
        Nested configuration, e.g. ``cfg["string"]["length"]``.

    Raises
    ------
    ParameterError
        Naming the first invalid parameter, its value and what is allowed; a name that moved
        to the robot description (``armature``, ``cup.*``, ``joint_names``) names its new place.
    """
    flat = load_defaults("sim")
    if overrides:
        flat.update(flatten(dict(overrides)))
    flat = validate(SIM_SCHEMA, flat, moved=MOVED_TO_ROBOT)
    ratio = flat["control_period"] / flat["physics_timestep"]
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ParameterError("physics_timestep", flat["physics_timestep"],
                             f"a whole fraction of control_period = {flat['control_period']}")
    lim = (robot_description(robot) if robot is not None else robot_from_file(flat["robot_config"])).limits
    if len(flat["start_posture"]) != len(lim.names):
        raise ParameterError("start_posture", flat["start_posture"],
                             f"{len(lim.names)} angles, one per URDF joint {list(lim.names)}")
    outside = [i for i, x in enumerate(flat["start_posture"]) if not lim.lower[i] <= x <= lim.upper[i]]
    if outside:
        raise ParameterError("start_posture", flat["start_posture"],
                             f"{len(lim.names)} angles within the URDF position limits ("
                             + ", ".join(f"{lim.names[i]} in [{lim.lower[i]}, {lim.upper[i]}]" for i in outside) + ")")
    return unflatten(flat)
