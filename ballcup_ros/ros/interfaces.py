"""The graph's interfaces in one place: topic and service names, message types, and the helpers
both ends of a topic share (no rclpy at import time).

Names are the defaults; every one is remappable with ``--ros-args -r old:=new``. The node
graph and the protocol of one episode are drawn in docs/architecture.md.
"""
from __future__ import annotations

import hashlib
import json
import importlib
import importlib.util

import numpy as np

__all__ = ["JOINT_STATES", "BALL_POSE", "CUP_POSE", "DMP_REFERENCE", "EFFORT_COMMANDS",
           "DMP_WEIGHTS", "DMP_EXPECTED_PERCEPTION", "DMP_DONE", "TORQUE_HEALTH", "LEARNER_EPISODE", "SIM_RESET", "DMP_START",
           "DMP_GOTO_START", "DMP_STOP", "NO_STATE_YET", "START_NO_EXPECTED_YET", "START_NO_PERCEPTION", "START_NO_CATCH", "catch_hash", "TF", "TF_STATIC", "ROBOT_DESCRIPTION", "SCENE_MARKERS",
           "TOPIC_TYPES", "RECORDED", "STREAMED", "LATCHED", "message_available", "message_class",
           "weights_hash", "policy_hash", "motion_done"]

# -- topics ----------------------------------------------------------------------------------
JOINT_STATES = "/joint_states"                    # sensor_msgs/JointState, the arm's state
BALL_POSE = "/ball/pose"                          # geometry_msgs/PoseStamped, motion capture
CUP_POSE = "/cup/pose"                            # geometry_msgs/PoseStamped, motion capture
DMP_REFERENCE = "/dmp/reference"                  # trajectory_msgs/JointTrajectory, one point
EFFORT_COMMANDS = "/effort_controller/commands"   # std_msgs/Float64MultiArray, N m per joint
DMP_WEIGHTS = "/dmp/weights"                      # std_msgs/Float64MultiArray, joints x basis, latched
#: a coupled DMP's expected ball state per tick (std_msgs/Float64MultiArray, ticks x features, latched);
#: both layouts in ballcup_ros.ros.logic.policy_message
DMP_EXPECTED_PERCEPTION = "/dmp/expected_perception"
DMP_DONE = "/dmp/done"                            # std_msgs/String (JSON), movement finished
TORQUE_HEALTH = "/torque/health"                  # std_msgs/String (JSON), the arm's health per movement
LEARNER_EPISODE = "/learner/episode"              # std_msgs/String (JSON), one per episode
# the 3D scene for Foxglove and RViz (sim node; every scene.tf_every ticks, stamped as /joint_states)
TF = "/tf"                                        # tf2_msgs/TFMessage, world -> each moving link, cup, cup_rim
TF_STATIC = "/tf_static"                          # tf2_msgs/TFMessage, world -> base_link (mount), latched
ROBOT_DESCRIPTION = "/robot_description"          # std_msgs/String, the URDF text, latched
SCENE_MARKERS = "/scene/markers"                  # visualization_msgs/MarkerArray: cup, rim, ball, string, arm

# -- services (std_srvs/Trigger) -------------------------------------------------------------
SIM_RESET = "/sim/reset"
DMP_START = "/dmp/start"
DMP_GOTO_START = "/dmp/goto_start"
DMP_STOP = "/dmp/stop"
#: /dmp/goto_start's and /dmp/start's refusal while the dmp node has not had a /joint_states yet
#: (it just started, or its subscription has not matched the driver's publisher: discovery can
#: take seconds on a loaded host): worth asking again shortly
NO_STATE_YET = "no /joint_states received yet"
#: /dmp/start's refusal of coupled weights before their /dmp/expected_perception arrived (latched,
#: on a topic of its own: it may come after the weights): worth asking again shortly
START_NO_EXPECTED_YET = "coupled weights need a /dmp/expected_perception"
#: how the dmp node refuses coupled weights when it takes no poses (a configuration, not a fault)
START_NO_PERCEPTION = "coupled weights on a dmp node that takes no poses"
#: how the dmp node refuses a movement its catch cannot run (coupled weights, a robot whose IK
#: cannot keep the cup upright): a configuration, not a fault
START_NO_CATCH = "the catch cannot run this movement"

TOPIC_TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    BALL_POSE: "geometry_msgs/msg/PoseStamped",
    CUP_POSE: "geometry_msgs/msg/PoseStamped",
    DMP_REFERENCE: "trajectory_msgs/msg/JointTrajectory",
    EFFORT_COMMANDS: "std_msgs/msg/Float64MultiArray",
    DMP_WEIGHTS: "std_msgs/msg/Float64MultiArray",
    DMP_EXPECTED_PERCEPTION: "std_msgs/msg/Float64MultiArray",
    DMP_DONE: "std_msgs/msg/String",
    TORQUE_HEALTH: "std_msgs/msg/String",
    LEARNER_EPISODE: "std_msgs/msg/String",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
    SCENE_MARKERS: "visualization_msgs/msg/MarkerArray",
}


def message_available(type_name: str) -> bool:
    """True when the Python package of the message type ``type_name`` is installed (without
    importing it). tf2_msgs is not among the ROS 2 wheels on PyPI: without it /tf and
    /tf_static are neither published nor recorded."""
    return importlib.util.find_spec(type_name.split("/")[0]) is not None


#: what the learner records from the graph (/learner/episode it writes itself)
#: (the scene topics too; /tf and /tf_static only where tf2_msgs is installed)
RECORDED = tuple(t for t in (JOINT_STATES, BALL_POSE, CUP_POSE, DMP_REFERENCE, EFFORT_COMMANDS,
                             DMP_WEIGHTS, DMP_EXPECTED_PERCEPTION, DMP_DONE, TORQUE_HEALTH, TF, TF_STATIC, ROBOT_DESCRIPTION, SCENE_MARKERS)
                 if message_available(TOPIC_TYPES[t]))
#: the recorded topics published once and latched (QoS reliable, transient local, depth 1)
LATCHED = tuple(t for t in (DMP_WEIGHTS, DMP_EXPECTED_PERCEPTION, TF_STATIC, ROBOT_DESCRIPTION) if t in RECORDED)
#: the recorded topics that stream once per control tick
STREAMED = (JOINT_STATES, BALL_POSE, CUP_POSE, DMP_REFERENCE, EFFORT_COMMANDS)


def message_class(type_name: str):
    """The Python message class of a ROS type name, e.g. ``"sensor_msgs/msg/JointState"``
    (``pkg/Type`` is accepted too). Imports the message package on first use."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        pkg, name = parts[0], parts[2]
    elif len(parts) == 2:
        pkg, name = parts
    else:
        raise ValueError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def motion_done(kind: str, motion_id: int, first_stamp_ns: int, last_stamp_ns: int) -> str:
    """The JSON of a /dmp/done record for a motion's stamps, as the dmp node ends its motions
    (the torque node reports /torque/health for it): also the SARSA client's and teach-in's."""
    return json.dumps({"kind": kind, "motion_id": int(motion_id), "first_stamp_ns": int(first_stamp_ns),
                       "last_stamp_ns": int(last_stamp_ns)})


def weights_hash(weights: np.ndarray) -> str:
    """Short content hash (12 hex digits) of a float64 weight array: the ``dmp`` node names the
    weights it runs by it in its ``/dmp/start`` answer, the learner checks it."""
    return hashlib.sha256(np.ascontiguousarray(weights, dtype=np.float64).tobytes()).hexdigest()[:12]


def policy_hash(rows: np.ndarray, expected=None) -> str:
    """The hash a coupled movement is named by: its weights and gains (``rows``, the
    ``/dmp/weights`` data) and its expected perception (n_ticks, 6) together; without an
    expected perception, :func:`weights_hash` of ``rows``."""
    if expected is None:
        return weights_hash(rows)
    both = np.concatenate([np.ascontiguousarray(rows, dtype=np.float64).ravel(),
                           np.ascontiguousarray(expected, dtype=np.float64).ravel()])
    return weights_hash(both)


def catch_hash(settings) -> str:
    """Short content hash (12 hex digits) of catch settings (a CatchSettings): the ``dmp`` node
    names the catch it runs by it in its ``/dmp/start`` answer, the learner checks it."""
    text = json.dumps(settings.as_parameters(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]
