"""SarsaRosRobot - the SARSA episode over ROS 2 topics: the transport twin of
``ballcup_ros.learning.swingup.run_direct``.

The swing-up policy is closed-loop: every control tick it reads the state. So here the
episode client itself answers each ``/joint_states`` (together with the ``/ball/pose`` and
``/cup/pose`` of the same stamp) with one ``/dmp/reference`` of that stamp - the lockstep
protocol the ``dmp`` node follows for DMPs - and the same ``torque`` node turns it into
torques. It is not a node: it adds its subscriptions and publisher to a node it is given and
drives the executor with ``spin_once`` (like ``RosRobot``, whose reset, waiting and recording
it reuses).

Uses
  /joint_states (sensor_msgs/JointState), /ball/pose, /cup/pose (geometry_msgs/PoseStamped)
      subscribed, QoS state (control inputs), and recorded through RosRobot (QoS stream)
  /dmp/reference (trajectory_msgs/JointTrajectory, one point: positions, velocities,
      accelerations; stamp = the answered state's) published, QoS stream
  /dmp/done (std_msgs/String, JSON) published at the end of each episode's references, as the
      dmp node ends a motion ({"kind": "sarsa", "motion_id", "first_stamp_ns", "last_stamp_ns"}):
      the torque node's /torque/health of it goes into the record's ``info["health"]``
  /sim/reset (or /dmp/goto_start on a robot without it)
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np
from std_msgs.msg import String

from ballcup_ros.learning.swingup import SwingUpCatch
from ballcup_ros.robot.joint_map import JointStateMapper
from ballcup_ros.ros.clients.dmp_episode_client import RobotError, RobotTimeout, RosRobot
from ballcup_ros.ros.clients.lockstep_io import SENSOR_TOPICS, ReferencePublisher, SameStampSensors, cup_axis
from ballcup_ros.ros.interfaces import DMP_DONE, motion_done
from ballcup_ros.ros.nodes._ros import qos
from ballcup_ros.task.runner import Observation
from ballcup_ros.task.timeline import StreamFault

__all__ = ["SarsaRosRobot"]

#: motion ids of SARSA episodes on /dmp/done: far above any dmp node's own count
MOTION_ID_BASE = 1 << 40


class SarsaRosRobot:
    """Run SARSA episodes over topics.

    Parameters
    ----------
    node, executor :
        The rclpy node to attach to and the executor that contains it.
    joint_names : list of str
    dt : float
        Control period (s).
    confirm_reset : callable, optional
        Asked on a robot without /sim/reset after /dmp/goto_start (see RosRobot).
    """

    def __init__(self, node, executor, joint_names, dt: float = 0.002,
                 confirm_reset: Optional[Callable[[], None]] = None):

        # lockstep only (it answers every state itself): every sample, reliably
        self.robot = RosRobot(node, executor, joint_names, n_basis=1, dt=dt, confirm_reset=confirm_reset,
                              qos_choice={t: "reliable" for t in SENSOR_TOPICS})
        self.node, self.executor = node, executor
        self.joint_names = list(joint_names)
        self._mapper = JointStateMapper(self.joint_names)
        self.episode: Optional[SwingUpCatch] = None
        self.start_ns: Optional[int] = None
        self.done_ns: Optional[int] = None
        self.answered = 0
        self.last_answered_ns: Optional[int] = None
        self._motions = 0
        self.done_pub = node.create_publisher(String, DMP_DONE, qos("state"))
        self.references = ReferencePublisher(node, self.joint_names)
        self.sensors = SameStampSensors(node, on_complete=self._answer, keep=50)

    @property
    def should_stop(self):
        return self.robot.should_stop

    @should_stop.setter
    def should_stop(self, fn):
        self.robot.should_stop = fn

    @property
    def latest_js_ns(self):
        return self.robot.latest_js_ns

    # -- the closed loop -------------------------------------------------------------------------
    def _observation(self, entry) -> Observation:
        js, ball, cup = entry["js"], entry["ball"].pose, entry["cup"].pose
        q, qd = self._mapper(js.name, js.position, js.velocity)
        return Observation(q=q, qd=qd, ball_pos=np.array([ball.position.x, ball.position.y, ball.position.z]),
                           cup_pos=np.array([cup.position.x, cup.position.y, cup.position.z]), cup_axis=cup_axis(cup))

    def _answer(self, ns: int) -> None:
        ep = self.episode
        if ep is None or not ep.active or self.start_ns is None or ns < self.start_ns or self.done_ns is not None:
            return
        ref = ep.tick(self._observation(self.sensors.pop(ns)))
        if ref is None:
            self.done_ns = ns
            return
        self.references.publish(ns, self.start_ns, *ref)
        self.answered += 1
        self.last_answered_ns = ns

    def _announce_done(self, start_ns: int) -> Optional[dict]:
        """Publish the end of this episode's references on /dmp/done; the torque node's
        /torque/health of them (None without a torque node reporting it)."""
        if self.last_answered_ns is None:
            return None
        self._motions += 1
        motion_id = MOTION_ID_BASE + self._motions
        self.done_pub.publish(String(data=motion_done("sarsa", motion_id, start_ns, self.last_answered_ns)))
        return self.robot.movement_health(motion_id)

    # -- the robot -----------------------------------------------------------------------------------
    def wait_for_robot(self, timeout: float = 10.0) -> None:
        """Wait for the first /joint_states (a lockstep sim is reset to publish one)."""
        robot = self.robot
        try:
            robot.spin_until(lambda: robot.latest_js_ns is not None, min(timeout, 0.5), "/joint_states")
        except RobotTimeout:
            if robot._wait_service(robot.reset_client, timeout):
                robot.reset(timeout)
        robot.spin_until(lambda: robot.latest_js_ns is not None, timeout, "/joint_states")

    def run(self, episode: SwingUpCatch, learn: bool | None = None, explore: bool | None = None,
            timeout: float = 120.0):
        """One episode: reset, then answer every state until ``episode`` is over; returns the
        EpisodeRecord (from the recorded topics, like RosRobot's). ``learn``/``explore``
        default to the episode's :meth:`~SwingUpCatch.configure`."""
        robot = self.robot
        self.episode, self.start_ns, self.done_ns, self.last_answered_ns = None, None, None, None
        reset_info = robot.reset()
        start = reset_info.get("episode_start_ns", robot.latest_js_ns)
        robot.spin_until(lambda: self.sensors.complete(start), 10.0,
                         "the first state of the episode (joint states, ball and cup poses)")
        self.sensors.drop_before(start)
        js = self.sensors.pending[start]["js"]
        q0, _ = self._mapper(js.name, js.position, js.velocity)
        episode.begin(q0, learn=learn, explore=explore)
        self.episode, self.start_ns = episode, start
        self._answer(start)
        robot.spin_until(lambda: self.done_ns is not None, timeout, "the end of the SARSA episode")
        last = self.done_ns
        robot.spin_until(lambda: robot.newest_js_ns >= last, 5.0, "the final state of the episode")
        for _ in range(5):                  # the recording subscriptions take the last poses
            self.executor.spin_once(timeout_sec=0.002)
        self.episode = None
        health = self._announce_done(start)
        robot._decode_raw()
        try:
            record = robot._record(start, last, dict(reset=reset_info))
        except StreamFault as exc:
            raise RobotError(f"episode data unusable: {exc}") from None
        record.info["sarsa"] = episode.summary()
        record.info["health"] = health
        if record.t.size != (last - start) // robot.dt_ns + 1:
            raise RobotError(f"episode record has {record.t.size} samples for "
                             f"{(last - start) // robot.dt_ns + 1} stamps")
        return record
