"""``relay`` - a fault-injection tool: forwards one topic to another, dropping or delaying messages.

Put it between two nodes by remapping one of them, e.g. lose 20 % of the joint states::

    ros2 run ballcup_ros sim --ros-args -p mode:=realtime -r /joint_states:=/raw/joint_states
    ros2 run ballcup_ros relay --ros-args -p input_topic:=/raw/joint_states \\
        -p output_topic:=/joint_states -p message_type:=sensor_msgs/msg/JointState -p drop:=0.2

or deliver the torque commands 10 ms late (``-r /effort_controller/commands:=/raw/commands`` on
``torque``, ``-p delay:=0.01``). Messages are forwarded as serialized bytes, unchanged, in order.

Subscribes
  <input_topic>    <message_type>   (QoS stream: reliable, keep last 1000)
Publishes
  <output_topic>   <message_type>   (QoS stream)
Services
  ~/status         std_srvs/Trigger  message = JSON {received, forwarded, dropped, queued}
Parameters (config/relay.yaml)
  input_topic, output_topic   topic names
  message_type                sensor_msgs/msg/JointState, std_msgs/msg/Float64MultiArray,
                              trajectory_msgs/msg/JointTrajectory or geometry_msgs/msg/PoseStamped
  drop                        fraction of messages dropped, in [0, 1] (seeded)
  delay                       s each forwarded message is held back (wall clock, >= 0; 1 ms timer)
  seed                        seed of the drop decisions

usage: ros2 run ballcup_ros relay --ros-args -p input_topic:=... -p output_topic:=... [-p drop:=0.2] [-p delay:=0.01]
"""
from __future__ import annotations

import json
import time
from collections import deque

import numpy as np
from rclpy.node import Node
from std_srvs.srv import Trigger

from ballcup_ros.common.params import Param, ParameterError, in_range, non_negative, one_of
from ballcup_ros.ros.interfaces import TOPIC_TYPES, message_class
from ballcup_ros.ros.nodes._ros import declare_and_validate, qos, run

#: the message types a relay can carry: those of the graph's topics
TYPES = sorted(set(TOPIC_TYPES.values()) - {"std_msgs/msg/String"})


def _topic_name(value: str):
    ok = value.startswith("/") and len(value) > 1 and all(c.isalnum() or c in "_/" for c in value)
    return None if ok else "an absolute topic name such as /raw/joint_states"


SCHEMA = [
    Param("input_topic", str, "topic to read", _topic_name),
    Param("output_topic", str, "topic to write", _topic_name),
    Param("message_type", str, "type of both topics", one_of(*TYPES)),
    Param("drop", float, "fraction dropped", in_range(0.0, 1.0)),
    Param("delay", float, "s each message is held back", in_range(0.0, 10.0)),
    Param("seed", int, "seed of the drop decisions", non_negative),
]


class Relay(Node):
    """The ``relay`` node: topics, services and parameters as in the module docstring."""

    def __init__(self, **node_kwargs):
        super().__init__("relay", **node_kwargs)
        p = declare_and_validate(self, SCHEMA, "relay")
        if p["input_topic"] == p["output_topic"]:
            raise ParameterError("output_topic", p["output_topic"], "a topic other than input_topic")
        typ = message_class(p["message_type"])
        self.drop, self.delay = p["drop"], p["delay"]
        self.rng = np.random.default_rng(p["seed"])
        self.stats = dict(received=0, forwarded=0, dropped=0)
        self._queue: deque = deque()
        self.pub = self.create_publisher(typ, p["output_topic"], qos("stream"))
        self.create_subscription(typ, p["input_topic"], self._on_message, qos("stream"), raw=True)
        self.create_service(Trigger, "~/status", self._on_status)
        if self.delay > 0:
            self.create_timer(0.001, self._release)
        self.get_logger().info(f"relay ready: {p['input_topic']} -> {p['output_topic']} "
                               f"({p['message_type']}), drop {self.drop:.0%}, delay {self.delay * 1e3:.1f} ms")

    def _on_message(self, data: bytes):
        self.stats["received"] += 1
        if self.drop > 0 and self.rng.random() < self.drop:
            self.stats["dropped"] += 1
            return
        if self.delay > 0:
            self._queue.append((time.monotonic() + self.delay, data))
            return
        self._forward(data)

    def _forward(self, data: bytes):
        self.pub.publish(data)
        self.stats["forwarded"] += 1

    def _release(self):
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            self._forward(self._queue.popleft()[1])

    def _on_status(self, _request, response):
        response.success = True
        response.message = json.dumps(dict(self.stats, queued=len(self._queue)))
        return response


def make_node(**node_kwargs) -> Relay:
    """Create the relay node (rclpy must be initialised)."""
    return Relay(**node_kwargs)


def main(argv=None) -> int:
    return run("relay", __doc__, [make_node], argv)
