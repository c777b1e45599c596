"""What a client that closes the loop itself over topics needs on a lockstep graph: the sensors
of one stamp joined, and a reference answered with that stamp.

DDS does not order messages across topics, so ``/joint_states``, ``/ball/pose`` and
``/cup/pose`` of one control tick arrive in any order: :class:`SameStampSensors` keeps them by
stamp until all three are there. :class:`ReferencePublisher` publishes the one-point
``/dmp/reference`` the ``torque`` node joins with the state of the same stamp. The SARSA episode
client and the step-based environment's client use both.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ballcup_ros.ros.interfaces import BALL_POSE, CUP_POSE, DMP_REFERENCE, JOINT_STATES
from ballcup_ros.ros.nodes._ros import qos, stamp_to_ns
from ballcup_ros.task.reward import quaternion_z_axis

__all__ = ["SameStampSensors", "ReferencePublisher", "SENSOR_TOPICS", "cup_axis"]

#: the topics joined, reliable (every sample of a lockstep tick is needed)
SENSOR_TOPICS = (JOINT_STATES, BALL_POSE, CUP_POSE)
_KEYS = ("js", "ball", "cup")


def cup_axis(cup_pose) -> np.ndarray:
    """The cup axis (3,) out of the opening from a geometry_msgs Pose's quaternion."""
    o = cup_pose.orientation
    return quaternion_z_axis(np.array([[o.x, o.y, o.z, o.w]]))[0]


class SameStampSensors:
    """Joint states, ball and cup poses of equal stamps, subscribed on ``node`` (QoS state).

    Parameters
    ----------
    node :
        The rclpy node to subscribe on.
    on_complete : callable, optional
        ``on_complete(stamp_ns)`` when the third message of a stamp arrives.
    keep : int
        Stamps kept; when twice as many are pending, the oldest beyond ``keep`` are dropped
        (samples of ticks nobody asked for, e.g. before a reset).

    Entries are dicts ``{"js": JointState, "ball": PoseStamped, "cup": PoseStamped}``.
    """

    def __init__(self, node, on_complete: Optional[Callable[[int], None]] = None, keep: int = 50):
        self.on_complete, self.keep = on_complete, int(keep)
        self.pending: dict[int, dict] = {}
        for key, topic, kind in zip(_KEYS, SENSOR_TOPICS, (JointState, PoseStamped, PoseStamped)):
            node.create_subscription(kind, topic, self._keeper(key), qos("state"))

    def _keeper(self, key: str):
        def keep(msg):
            ns = stamp_to_ns(msg.header.stamp)
            entry = self.pending.setdefault(ns, {})
            entry[key] = msg
            if len(self.pending) > 2 * self.keep:
                for old in sorted(self.pending)[:-self.keep]:
                    del self.pending[old]
            if len(entry) == 3 and self.on_complete is not None:
                self.on_complete(ns)
        return keep

    def complete(self, stamp_ns: int) -> bool:
        """All three messages of ``stamp_ns`` are here."""
        return len(self.pending.get(stamp_ns, ())) == 3

    def pop(self, stamp_ns: int) -> dict:
        return self.pending.pop(stamp_ns)

    def drop_before(self, stamp_ns: int) -> None:
        """Forget the samples older than ``stamp_ns`` (an episode starts there)."""
        for old in [s for s in self.pending if s < stamp_ns]:
            del self.pending[old]


class ReferencePublisher:
    """One-point ``/dmp/reference`` messages (QoS stream) for the joints ``joint_names``."""

    def __init__(self, node, joint_names):
        self.pub = node.create_publisher(JointTrajectory, DMP_REFERENCE, qos("stream"))
        self._msg = JointTrajectory(joint_names=list(joint_names))
        self._pt = JointTrajectoryPoint()
        self._msg.points = [self._pt]

    def publish(self, stamp_ns: int, start_ns: int, q, qd, qdd) -> None:
        """The reference ``(q, qd, qdd)`` (each (n_joints,), rad, rad/s, rad/s^2) answering the
        state of ``stamp_ns``; ``time_from_start`` counts from ``start_ns``."""
        pt = self._pt
        pt.positions, pt.velocities, pt.accelerations = (np.asarray(q, dtype=float).tolist(),
                                                         np.asarray(qd, dtype=float).tolist(),
                                                         np.asarray(qdd, dtype=float).tolist())
        pt.time_from_start.sec, pt.time_from_start.nanosec = divmod(stamp_ns - start_ns, 1_000_000_000)
        self._msg.header.stamp.sec, self._msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self.pub.publish(self._msg)
