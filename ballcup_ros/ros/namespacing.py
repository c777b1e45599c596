"""Several robots on one ROS domain: robot ``i`` of a batch lives under ``/robot_<i>``. Its nodes
keep the project's absolute names and are pushed into the namespace by remapping rules
(``--ros-args -r /joint_states:=/robot_0/joint_states ...``), as a launch file would push a
driver; /tf and /tf_static stay shared, the robot's frames prefixed ``robot_<i>/`` (the sim's
``frame_prefix``). No rclpy here."""
from __future__ import annotations

from ballcup_ros.ros.interfaces import (
    BALL_POSE, CUP_POSE, DMP_DONE, DMP_EXPECTED_PERCEPTION, DMP_GOTO_START, DMP_REFERENCE, DMP_START, DMP_STOP,
    DMP_WEIGHTS, EFFORT_COMMANDS, JOINT_STATES, ROBOT_DESCRIPTION, SCENE_MARKERS, SIM_RESET, TORQUE_HEALTH)

__all__ = ["ROBOT_NAMES", "robot_namespace", "frame_prefix", "remap_arguments", "namespaced"]

#: every topic and service of one robot's graph (sim, torque, dmp and the episode client)
ROBOT_NAMES = (JOINT_STATES, BALL_POSE, CUP_POSE, DMP_REFERENCE, EFFORT_COMMANDS, DMP_WEIGHTS,
               DMP_EXPECTED_PERCEPTION, DMP_DONE, ROBOT_DESCRIPTION, SCENE_MARKERS, "/clock",
               SIM_RESET, "/sim/status", DMP_START, DMP_GOTO_START, DMP_STOP, "/torque/status", TORQUE_HEALTH)


def robot_namespace(index: int) -> str:
    """``"/robot_<index>"``; ValueError for a negative or non-integer index."""
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ValueError(f"a robot index is an integer >= 0, got {index!r}")
    return f"/robot_{index}"


def frame_prefix(namespace: str) -> str:
    """The tf frame prefix of a robot namespace: ``"/robot_0"`` -> ``"robot_0/"``; ``""`` -> ``""``."""
    ns = namespace.strip("/")
    return f"{ns}/" if ns else ""


def namespaced(namespace: str, name: str) -> str:
    """``name`` (absolute) pushed into ``namespace``: ``("/robot_0", "/joint_states")`` ->
    ``"/robot_0/joint_states"``; the root namespace leaves it as it is."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return ns + name


def remap_arguments(namespace: str) -> list[str]:
    """Node arguments (``cli_args``) that put a node and every name of :data:`ROBOT_NAMES` into
    ``namespace``; [] for the root namespace."""
    if not namespace.strip("/"):
        return []
    args = ["--ros-args", "-r", f"__ns:=/{namespace.strip('/')}"]
    for name in ROBOT_NAMES:
        args += ["-r", f"{name}:={namespaced(namespace, name)}"]
    return args
