"""``dmp`` - the trajectory node: streams a DMP's reference one control tick at a time.

Subscribes
  /joint_states   sensor_msgs/JointState        each tick of an active motion is answered (QoS state)
  /dmp/weights    std_msgs/Float64MultiArray    layout dims ``joints`` x ``basis`` row-major, sizes
                                                (n_joints, n_basis of the loaded DMP), or ``joints`` x
                                                ``weights_gains`` for a perceptually coupled DMP
                                                (ballcup_ros.ros.logic.policy_message); anything else
                                                is rejected with a log (QoS latched: reliable,
                                                transient local)
  /dmp/expected_perception  std_msgs/Float64MultiArray  a coupled DMP's expected features per tick,
                                                dims ``ticks`` x ``features`` (QoS latched)
  /ball/pose, /cup/pose  geometry_msgs/PoseStamped  the ball and the rim centre a coupled movement
                                                reacts to (``qos.poses``)
Publishes
  /dmp/reference  trajectory_msgs/JointTrajectory  one point (positions, velocities, accelerations,
                                                time_from_start), stamp = the answered
                                                /joint_states' stamp (QoS stream)
  /dmp/done       std_msgs/String               JSON when a motion and its settle time are over:
                                                {"kind": "movement"|"goto_start", "motion_id",
                                                "weights_seq", "weights_hash", "ticks",
                                                "first_stamp_ns", "last_stamp_ns"}, a coupled
                                                movement's with "coupling": {"active",
                                                "clipped_ticks"} (QoS state)
Services
  /dmp/start      std_srvs/Trigger              start the movement with the latest weights; message
                                                = JSON {"motion_id", "weights_seq", "weights_hash",
                                                "start", "goal", "duration", "n_basis", "dmp_file",
                                                "first_stamp_ns" (the state it answered first),
                                                "coupled"}; a coupled movement's weights_hash
                                                covers weights, gains and expected perception
                                                (interfaces.policy_hash).
                                                A movement that would break a limit (position limits
                                                less position_margin, velocity_margin of the velocity
                                                limits, feed-forward
                                                torque limits; the whole rollout is checked first)
                                                is not run: success false, message = JSON
                                                {"rejected": true, "reason", "violations": [...],
                                                "weights_seq", "weights_hash"}
  /dmp/goto_start std_srvs/Trigger              minimum-jerk move from the current posture to the
                                                movement's start, within goto_velocity_fraction of
                                                the URDF velocity limits
  /dmp/stop       std_srvs/Trigger              abort the active motion (its /dmp/done then has
                                                "aborted": reason); success false when none is active
Parameters (config/dmp.yaml)
  dmp_file, robot_config (robot description file, '' = the shipped arm), settle_time, goto_velocity_fraction, goto_min_duration,
  position_margin (rad kept free of the URDF position limits), velocity_margin (fraction of
  the URDF velocity limits a movement's reference may reach: room for tracking errors below
  the torque node's safety stop), state_timeout (s without /joint_states during a motion ->
  the motion is aborted, never resumed), max_stamp_step (s: a stamp step that long aborts the
  motion), qos.joint_states (reliable | best_effort: a driver publishing best effort),
  qos.poses (likewise for /ball/pose and /cup/pose, or auto), coupling.perception (false: no pose
  subscriptions, plain DMPs only), coupling.sync, coupling.wait, coupling.max_age, cup_source;
  catch.* (config/catch.yaml: the model-based catch, ballcup_ros.task.catch)

The catch (``catch.mode:=model``, the default): a movement of plain weights runs the direct path's
CatchingDMPSource on the poses paired with each state: the DMP's swing-up, then, once the string
is slack and the ball's flight known, a smooth rim offset that brings the cup under the ball,
planned within the limits (docs/catch.md). Its facts (hand-off, plans, scaling, clips) are in
the movement's /dmp/done record under "catch"; /dmp/start names the catch's settings by a hash
("catch"), which the learner checks. With stale poses during the flight the correction decays
to the DMP's path and the movement goes on. ``catch.dry_run:=true`` computes and records the
correction but streams the DMP's reference unchanged.

Protocol: while a movement, a goto_start or the settle time after either is active, each
/joint_states is answered by exactly one /dmp/reference with the same stamp; at start the
latest /joint_states is answered at once (the lockstep sim is waiting for it); a node that has
had no /joint_states yet refuses /dmp/start and /dmp/goto_start ("no /joint_states received
yet": its subscription may not have matched the driver yet; ask again). Outside
motions nothing is published, so a lockstep sim pauses. After the movement the reference
holds the final posture for settle_time, then /dmp/done is published. The reference of a
state is the trajectory's sample at that state's stamp (first stamp + k dt), so lost states
in realtime skip samples instead of stretching the movement. A motion whose states stop for
state_timeout (wall clock) or whose stamps run backwards (the robot restarted) is aborted:
/dmp/done carries "aborted": reason.

Coupled movements (gains not all 0) and the catch: each state is answered from the ball and cup
poses that go with it (``coupling.sync``: ``same_stamp``, the lockstep sim's, the state waits up
to ``coupling.wait`` s for them; ``latest``, a real arm's motion capture, the newest samples at or
before the state's stamp, at most ``coupling.max_age`` s older; ``auto``, the default, picks
same_stamp when the poses carry the stamp of the state a movement starts on), the cup from
/cup/pose or the forward kinematics of the state (``cup_source``). For a coupled movement: the direct path's
CoupledDMPSource computes the reference, guarded by the limits (positions less position_margin,
velocities within velocity_margin of the limits). Poses missing longer, or too old, abort the motion. /dmp/start of a coupled
policy without an expected perception of the movement's length is refused.

Faults: bad /joint_states and /dmp/weights are rejected with a throttled error naming the
topic and the fault, and counted; nothing non-finite is published.

usage: ros2 run ballcup_ros dmp [--ros-args -p dmp_file:=FILE]
"""
from __future__ import annotations

import json
import math
import time
from collections import deque

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ballcup_ros.common import resources
from ballcup_ros.common.params import Param, ParameterError, in_range, load_defaults, non_negative, one_of, positive
from ballcup_ros.io.monitor import SilenceDetector
from ballcup_ros.motion.coupling import CouplingGains
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.motion.min_jerk import min_jerk, min_jerk_duration
from ballcup_ros.robot.description import ROBOT_CONFIG, robot_from_file
from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.robot.joint_map import JointStateMapper
from ballcup_ros.robot.safety import SafetyLimits, TrajectoryRejected, check_trajectory
from ballcup_ros.ros.interfaces import (
    BALL_POSE, CUP_POSE, DMP_DONE, DMP_EXPECTED_PERCEPTION, DMP_GOTO_START, DMP_REFERENCE, DMP_START,
    DMP_STOP, DMP_WEIGHTS, NO_STATE_YET, JOINT_STATES, START_NO_CATCH, START_NO_EXPECTED_YET, START_NO_PERCEPTION,
    catch_hash, policy_hash, weights_hash)
from ballcup_ros.ros.logic.motion_player import MotionPlayer
from ballcup_ros.ros.logic.perception_join import SYNC_MODES, PerceptionJoin
from ballcup_ros.ros.logic.policy_message import parse_expected, parse_policy
from ballcup_ros.robot.kinematics import CupKinematics
from ballcup_ros.task.catch.settings import CATCH_SCHEMA, catch_defaults, catch_settings
from ballcup_ros.task.catch.source import CatchingDMPSource
from ballcup_ros.task.coupled import N_FEATURES, CoupledDMPSource, CoupledPolicy, policy_rows
from ballcup_ros.task.runner import Observation
from ballcup_ros.ros.nodes._ros import (
    Throttle, declare_and_validate, float64_field, qos, resolve_sensor_qos, run, stamp_to_ns)
from rclpy.qos import ReliabilityPolicy

SCHEMA = [
    Param("dmp_file", str, "path of a DMP file, or '' for the shipped initial DMP"),
    ROBOT_CONFIG,
    Param("settle_time", float, "s", non_negative),
    Param("goto_velocity_fraction", float, "fraction of the velocity limits", in_range(0.01, 1.0)),
    Param("goto_min_duration", float, "s", in_range(0.1, 60.0)),
    Param("position_margin", float, "rad kept free of the URDF position limits", in_range(0.0, 0.5)),
    Param("velocity_margin", float, "fraction of the URDF velocity limits a movement's reference may reach",
          in_range(0.1, 1.0)),
    Param("state_timeout", float, "s without /joint_states (wall clock) before an active motion is aborted",
          positive),
    Param("max_stamp_step", float, "s: a /joint_states stamp this far after the previous one aborts the "
          "active motion (the reference, sampled by stamp, would skip ahead at once)", in_range(0.004, 10.0)),
    Param("qos.joint_states", str, "subscription reliability of /joint_states: reliable or best_effort",
          one_of("reliable", "best_effort")),
    Param("qos.poses", str, "subscription reliability of /ball/pose and /cup/pose: reliable, best_effort or "
          "auto (the publishers' found at start-up; best_effort, which takes either, when none is)",
          one_of("reliable", "best_effort", "auto")),
    Param("coupling.perception", bool, "take /ball/pose and /cup/pose (coupled movements need them; false: "
          "plain DMPs only, a coupled /dmp/start is refused, and no pose costs the control loop a take)"),
    Param("coupling.sync", str, "how a catch or a coupled movement pairs poses with a state: same_stamp "
          "(lockstep sim), latest (motion capture at its own rate) or auto (same_stamp when the poses "
          "carry the stamp of the state the movement starts on, else latest)", one_of(*SYNC_MODES, "auto")),
    Param("coupling.wait", float, "s (wall clock) a state of a coupled movement waits for its poses "
          "(same_stamp) before the motion is aborted", in_range(0.01, 10.0)),
    Param("coupling.max_age", float, "s: in latest, poses stamped this long before the state abort "
          "the motion", in_range(0.001, 1.0)),
    Param("cup_source", str, "where a catch or a coupled movement takes the cup from: mocap (/cup/pose) or "
          "kinematics (forward kinematics of the joint state it answers)", one_of("mocap", "kinematics")),
]

#: the catch's parameters (config/catch.yaml) are the dmp node's too
NODE_SCHEMA = SCHEMA + CATCH_SCHEMA


def load_dmp_file(path: str, n_joints: int = 7) -> tuple[DMP, str]:
    """Load the DMP of the ``dmp_file`` parameter ('' = shipped) for a robot of ``n_joints``;
    ParameterError if unusable."""
    try:
        resolved = str(resources.data_path("initial_dmp.yaml")) if path == "" else path
        dmp = DMP.load(resolved)
    except (OSError, ValueError) as exc:
        raise ParameterError("dmp_file", path, f"a readable DMP file ({exc})") from None
    if dmp.n_joints != n_joints:
        raise ParameterError("dmp_file", path, f"a DMP of {n_joints} joints, one per joint of the robot "
                                               f"(it has {dmp.n_joints})")
    return dmp, resolved


class DmpNode(Node):
    """The ``dmp`` node: topics, services and parameters as in the module docstring; the motion
    logic is :class:`ballcup_ros.ros.logic.motion_player.MotionPlayer`."""

    def __init__(self, **node_kwargs):
        super().__init__("dmp", **node_kwargs)
        p = declare_and_validate(self, NODE_SCHEMA, "dmp", defaults={**load_defaults("dmp"), **catch_defaults()})
        robot = robot_from_file(p["robot_config"])
        self.joint_names = robot.joint_names
        limits = robot.limits
        self.dmp, self.dmp_file = load_dmp_file(p["dmp_file"], robot.n_joints)
        self.player = MotionPlayer(self.dmp.dt, int(round(p["settle_time"] / self.dmp.dt)))
        self.v_goto = limits.velocity * p["goto_velocity_fraction"]
        self.goto_min = p["goto_min_duration"]
        self.mapper = JointStateMapper(self.joint_names)
        self.limits = SafetyLimits.from_urdf(robot.urdf_path, margin=p["position_margin"],
                                             velocity_fraction=p["velocity_margin"])
        self.jump_ns = int(p["max_stamp_step"] * 1e9)
        t, q, qd, _ = self.dmp.rollout()
        unsafe = check_trajectory(t, q, qd, self.limits)
        if unsafe:
            raise ParameterError("dmp_file", p["dmp_file"], "a DMP within the joint limits ("
                                 + "; ".join(str(v) for v in unsafe) + ")")
        # the feed-forward torque check of a movement needs the model, not the feedback gains
        self.dynamics = InverseDynamics(robot, kp=np.ones(robot.n_joints), kd=np.ones(robot.n_joints))
        self.silence = SilenceDetector(p["state_timeout"])
        self.weights = self.dmp.weights.copy()
        self.gains = None                   # (n_joints, 6, n_gain_basis) of a coupled policy
        #: which pose streams the loaded policy reads (decoded per sample): coupled weights both
        #: (the cup unless it comes from the kinematics), the catch the ball
        self._decoded = {"ball": False, "cup": False}
        self._recent_poses = []             # (bytes of the last samples, PoseBuffer) per stream
        self.expected = None                # (n_ticks, 6): its expected perception
        self.weights_seq, self.weights_digest = 0, weights_hash(self.weights)
        self.sync = p["coupling.sync"]
        self.perception = PerceptionJoin("same_stamp" if self.sync == "auto" else self.sync, p["coupling.max_age"],
                                         with_cup=p["cup_source"] == "mocap")
        self.coupling_wait = p["coupling.wait"]
        self._pending = None                # (stamp ns, wall time) of a state waiting for its poses
        self._pose_stamps = None            # (ball, cup) stamps of the perception last answered
        self.latest = None          # (stamp_ns, header stamp msg, q)
        self.stats = dict(references=0, rejected_weights=0, rejected_states=0, motions=0,
                          rejected_movements=0, aborted_motions=0, rejected_poses=0, stale_pose_ticks=0)
        self._warn = Throttle(1.0)
        self._warn_weights = Throttle(1.0)
        self._warn_start = Throttle(1.0)

        self.ref_pub = self.create_publisher(JointTrajectory, DMP_REFERENCE, qos("stream"))
        self.done_pub = self.create_publisher(String, DMP_DONE, qos("state"))
        self.create_subscription(Float64MultiArray, DMP_WEIGHTS, self._on_weights, qos("latched"))
        self.create_subscription(Float64MultiArray, DMP_EXPECTED_PERCEPTION, self._on_expected, qos("latched"))
        pose_qos = qos("state") if self._pose_reliability(p["qos.poses"]) == "reliable" else qos("sensor")
        self.takes_poses = p["coupling.perception"]
        self.catch = catch_settings({k: v for k, v in p.items() if k.startswith("catch.")})
        if self.catch.active and not self.takes_poses:
            raise ParameterError("catch.mode", self.catch.mode, "none with coupling.perception:=false (the "
                                 "catch follows the ball on /ball/pose)")
        if self.catch.active and len(self.catch.max_acceleration) != robot.n_joints:
            raise ParameterError("catch.max_acceleration", list(self.catch.max_acceleration),
                                 f"{robot.n_joints} values, one per joint of the robot")
        self.cup_from_kinematics = p["cup_source"] == "kinematics"
        self.kinematics = CupKinematics(self.dynamics) if (self.catch.active or self.cup_from_kinematics) else None
        self._decoded = self._streams_needed()
        if self.takes_poses:
            # raw: a plain DMP's motions never look at the poses, so they cost only the take
            # (~3 us, not ~27 us for a typed one); decoded while coupled weights are loaded
            self.create_subscription(PoseStamped, BALL_POSE, self._pose_keeper("ball", self.perception.ball),
                                     pose_qos, raw=True)
            self.create_subscription(PoseStamped, CUP_POSE, self._pose_keeper("cup", self.perception.cup),
                                     pose_qos, raw=True)
        self.create_subscription(JointState, JOINT_STATES, self._on_state,
                                 qos("state") if p["qos.joint_states"] == "reliable" else qos("sensor"))
        self.create_service(Trigger, DMP_START, self._on_start)
        self.create_service(Trigger, DMP_GOTO_START, self._on_goto)
        self.create_service(Trigger, DMP_STOP, self._on_stop)
        self.create_timer(0.05, self._check_silence)
        self._msg = JointTrajectory(joint_names=self.joint_names)
        self._pt = JointTrajectoryPoint()
        self._msg.points = [self._pt]
        n = len(self.joint_names)
        # filled in place at every tick (views of the message's own arrays)
        self._pt_q, self._pt_qd, self._pt_qdd = (float64_field(self._pt, f, n)
                                                 for f in ("positions", "velocities", "accelerations"))
        self.get_logger().info(
            f"DMP ready: {self.dmp.n_joints} joints x {self.dmp.n_basis} basis, "
            f"{self.dmp.duration:.2f} s, from {self.dmp_file}")

    def _pose_reliability(self, choice: str) -> str:
        """``qos.poses`` resolved: ``auto`` takes the publishers' (0.5 s to find them), best effort
        when there are none yet (a best-effort subscription matches publishers of either kind)."""
        if choice != "auto":
            return choice
        found = resolve_sensor_qos(self, {BALL_POSE: "auto"}, wait=0.5)[BALL_POSE]
        if "no publisher" in found[1]:
            return "best_effort"
        return "reliable" if found[0].reliability == ReliabilityPolicy.RELIABLE else "best_effort"

    def _movement_sync(self) -> None:
        """The poses of the movement starting now: the cup's only where its policy reads them;
        ``coupling.sync`` with ``auto``: same_stamp when a ball pose carries the stamp of the
        state it starts on (the lockstep sim), else latest."""
        self.perception.with_cup = self._decoded["cup"]
        if self.sync == "auto":
            stamp = self.latest[0] if self.latest is not None else None
            self.perception.sync = ("same_stamp" if stamp is not None and self.perception.ball.at(stamp) is not None
                                    else "latest")

    @property
    def motion(self):
        """The active motion (:class:`~ballcup_ros.ros.logic.motion_player.Motion`) or None."""
        return self.player.motion

    # -- inputs ---------------------------------------------------------------------------
    def _on_weights(self, msg):
        try:
            w, gains = parse_policy(msg, self.dmp.n_joints, self.dmp.n_basis, N_FEATURES)
        except ValueError as exc:
            self._reject_weights("/dmp/weights", exc)
            return
        self.weights, self.gains = w, gains
        needed = self._streams_needed()
        for stream, recent, buffer in self._recent_poses:
            if needed[stream] and not self._decoded[stream]:
                for data in recent:                          # e.g. the reset state's poses
                    self._keep_pose(buffer, data)
                recent.clear()
        self._decoded = needed
        self.weights_seq += 1
        self.weights_digest = weights_hash(policy_rows(w, gains))

    def _on_expected(self, msg):
        try:
            self.expected = parse_expected(msg, N_FEATURES)
        except ValueError as exc:
            self._reject_weights("/dmp/expected_perception", exc)

    def _reject_weights(self, topic: str, exc: Exception) -> None:
        self.stats["rejected_weights"] += 1
        if self._warn_weights(str(exc)):
            self.get_logger().error(f"{topic} rejected: {exc} ({self.stats['rejected_weights']} rejected so far)")

    @property
    def coupled_weights(self) -> bool:
        """The loaded weights have coupling gains that are not all 0."""
        return self.gains is not None and bool(np.any(self.gains))

    def _streams_needed(self) -> dict:
        """``{stream: decoded?}`` for the loaded weights (coupled or plain) and the catch."""
        if self.coupled_weights:
            return {"ball": True, "cup": not self.cup_from_kinematics}
        return {"ball": self.catch.active, "cup": False}

    def _pose_keeper(self, stream: str, buffer):
        recent = deque(maxlen=16)           # the last samples' bytes, for a policy turning to read them
        self._recent_poses.append((stream, recent, buffer))

        def keep(data: bytes):
            if not self._decoded[stream]:
                recent.append(data)
                return
            self._keep_pose(buffer, data)
            if self._pending is not None:
                self._answer_coupled()
        return keep

    def _keep_pose(self, buffer, data: bytes) -> None:
        try:
            msg = deserialize_message(data, PoseStamped)
        except Exception:  # noqa: BLE001 - undecodable bytes: a bad sample
            msg = None
        pose = None
        if msg is not None:
            p, o = msg.pose.position, msg.pose.orientation
            pose = (p.x, p.y, p.z, o.w, o.x, o.y, o.z)
        if pose is None or not math.isfinite(sum(pose)):
            self.stats["rejected_poses"] += 1
            return
        buffer.add(stamp_to_ns(msg.header.stamp), pose)

    def _on_state(self, msg):
        try:
            q, _ = self.mapper(msg.name, msg.position, msg.velocity)
        except ValueError as exc:
            self.stats["rejected_states"] += 1
            if self._warn(str(exc)):
                self.get_logger().error(f"/joint_states rejected: {exc} "
                                        f"({self.stats['rejected_states']} rejected so far)")
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        self.silence.note()
        previous = None if self.latest is None else self.latest[0]
        if self.player.ran_backwards(stamp_ns, previous):
            self._abort(f"/joint_states stamps ran backwards ({previous} -> {stamp_ns} ns): "
                        "the robot restarted or its clock jumped")
        elif self.player.jumped(stamp_ns, previous, self.jump_ns):
            # the reference is sampled by stamp: a jump would skip to a later posture at once
            self._abort(f"/joint_states stamps jumped forward by {(stamp_ns - previous) * 1e-9:.3f} s "
                        f"(max_stamp_step {self.jump_ns * 1e-9} s): a clock jump or lost states")
        self.latest = (stamp_ns, msg.header.stamp, q.copy())
        if self.player.wants_observation:
            # the wait for poses counts from the first state left unanswered
            self._pending = (stamp_ns, time.monotonic() if self._pending is None else self._pending[1])
            self._answer_coupled()
        elif self.player.active:
            self._answer()

    def _answer_coupled(self):
        """Answer the pending state of a coupled movement once its poses are here."""
        stamp_ns = self._pending[0]
        poses = self.perception.lookup(stamp_ns)
        if self.perception.sync == "latest":
            fault = self.perception.too_old(stamp_ns, poses)
            if fault is not None and not isinstance(self.player.motion.source, CatchingDMPSource):
                self._abort(f"coupled movement without usable poses: {fault}")
                return
            if fault is not None:
                # the catch sees its samples' age itself: the correction decays to the DMP's path,
                # the movement goes on (the learner judges the episode's data by its own rules)
                self.stats["stale_pose_ticks"] += 1
                self._pending = None
                if poses is None:
                    self._answer(None)
                    return
        if poses is None:
            return
        self._pending = None
        ball, cup, quaternion, stamps = poses
        if stamps == self._pose_stamps:
            # motion capture slower than the joint states: no new perception for this tick
            # (the source holds its last one; a repeated sample would read as a still ball)
            self._answer(None)
            return
        self._pose_stamps = stamps
        self._answer(self._observation(ball, cup, quaternion, stamps))

    def _observation(self, ball, cup, quaternion, stamps) -> Observation:
        """The state being answered with its poses and their capture times (s since the
        movement's first state), the cup from the kinematics of the state where so set."""
        q = self.latest[2]
        motion = self.player.motion
        first = motion.first if motion is not None and motion.first is not None else self.latest[0]
        ball_time = (stamps[0] - first) * 1e-9
        if isinstance(motion.source, CatchingDMPSource):
            return Observation(q, None, ball, None, ball_time=ball_time)   # it takes the cup from q
        if cup is None:
            cup_pos, rot = self.kinematics.pose(q)
            return Observation(q, None, ball, cup_pos, rot[:, 2].copy(), ball_time=ball_time,
                               cup_time=(self.latest[0] - first) * 1e-9)
        return Observation(q, None, ball, cup, cup_quaternion=quaternion, ball_time=ball_time,
                           cup_time=(stamps[1] - first) * 1e-9)

    def _check_silence(self):
        if self._pending is not None and time.monotonic() - self._pending[1] > self.coupling_wait:
            self._abort(f"no /ball/pose and /cup/pose stamped {self._pending[0]} ns within "
                        f"coupling.wait {self.coupling_wait} s (the coupled movement needs them every tick)")
        if self.player.active and self.silence.silent():
            self._abort(f"no /joint_states for {self.silence.silence():.2f} s "
                        f"(state_timeout {self.silence.timeout} s)")

    def _abort(self, reason: str):
        self._pending = None
        kind = self.player.motion.kind
        record = self.player.abort(reason)
        self.stats["aborted_motions"] += 1
        self.get_logger().error(f"{kind} {self.player.motion_id} aborted: {reason}")
        self.done_pub.publish(String(data=json.dumps(record)))

    # -- motions --------------------------------------------------------------------------
    def _begin(self, kind, traj, source=None, digest=None):
        self.stats["motions"] += 1
        self.player.begin(kind, traj, self.weights_seq, self.weights_digest if digest is None else digest, source)
        self.silence.arm()
        if self.latest is None:
            return
        if source is not None:
            self._pending, self._pose_stamps = (self.latest[0], time.monotonic()), None
            self._answer_coupled()
        else:
            self._answer()

    def _answer(self, observation=None):
        stamp_ns, stamp, _ = self.latest
        sample = self.player.answer(stamp_ns, observation)
        if sample is None:
            return                          # a repeated or reordered state: answered already
        pt = self._pt
        self._pt_q[:], self._pt_qd[:], self._pt_qdd[:] = sample.q, sample.qd, sample.qdd
        elapsed = sample.elapsed
        pt.time_from_start.sec = int(elapsed)
        pt.time_from_start.nanosec = int(round((elapsed - int(elapsed)) * 1e9))
        self._msg.header.stamp = stamp
        self.ref_pub.publish(self._msg)
        self.stats["references"] += 1
        if self.player.done is not None:
            self.done_pub.publish(String(data=json.dumps(self.player.done)))

    def _busy(self, response):
        response.success, response.message = False, f"busy: a {self.player.motion.kind} is active"
        return response

    def _on_start(self, _request, response):
        if self.player.active:
            return self._busy(response)
        if self.latest is None:
            # a movement started without a state would answer nothing until one came, and a
            # lockstep sim waits for that answer: the state_timeout would abort it
            response.success, response.message = False, NO_STATE_YET
            return response
        self.dmp.weights = self.weights
        # a coupled movement is named by its weights, gains and expected perception together
        digest = (policy_hash(policy_rows(self.weights, self.gains), self.expected) if self.coupled_weights
                  else self.weights_digest)
        traj = self.dmp.rollout()
        violations = check_trajectory(traj[0], traj[1], traj[2], self.limits, qdd=traj[3],
                                      dynamics=self.dynamics)
        # a coupled policy's refusals come first; a catch (its rim path: tens of ms) is built
        # only for a movement within the limits
        source, refusal = self._coupled_source() if (self.coupled_weights or not violations) else (None, None)
        if refusal is not None:
            self.stats["rejected_movements"] += 1
            if self._warn_start(refusal):
                self.get_logger().error(f"/dmp/start refused: {refusal}")
            response.success, response.message = False, refusal
            return response
        if violations:
            self.stats["rejected_movements"] += 1
            reply = TrajectoryRejected(violations).as_dict()
            reply.update(weights_seq=self.weights_seq, weights_hash=digest)
            self.get_logger().error(f"/dmp/start refused: {reply['reason']}")
            response.success, response.message = False, json.dumps(reply)
            return response
        info = {"motion_id": self.player.motion_id + 1, "weights_seq": self.weights_seq,
                "weights_hash": digest, "start": self.dmp.start.tolist(),
                "goal": self.dmp.goal.tolist(), "duration": self.dmp.duration,
                "n_basis": self.dmp.n_basis, "dt": self.dmp.dt,
                "settle_time": self.player.settle_ticks * self.dmp.dt, "dmp_file": self.dmp_file,
                "first_stamp_ns": None if self.latest is None else self.latest[0],
                "coupled": isinstance(source, CoupledDMPSource), "catch": catch_hash(self.catch)}
        self._begin("movement", traj, source, digest)
        response.success, response.message = True, json.dumps(info)
        return response

    def _coupled_source(self):
        """(CoupledDMPSource begun, None) for coupled weights, (CatchingDMPSource begun, None) for
        plain ones with the catch on, (None, None) for plain ones without it (or gains all 0: the
        same reference), (None, why) when the expected perception is missing or coupled weights
        meet a catch."""
        if not self.coupled_weights:
            if not self.catch.active:
                return None, None
            self._movement_sync()
            _, q, qd, qdd = self.dmp.rollout()
            try:
                source = CatchingDMPSource(q, qd, qdd, self.player.settle_ticks, self.catch, self.kinematics,
                                           self.limits, self.dmp.dt)
            except ValueError as exc:          # a robot whose IK cannot hold the cup upright
                return None, f"{START_NO_CATCH}: {exc}"
            source.begin(self.latest[2])
            return source, None
        if self.catch.active:
            return None, (f"{START_NO_CATCH}: coupled weights (learned coupling gains) and the catch together; "
                          "run the dmp node with catch.mode:=none to run a coupled DMP")
        if not self.takes_poses:
            return None, f"{START_NO_PERCEPTION} (coupling.perception:=false): it runs plain DMPs only"
        n_move = self.dmp.n_steps + 1
        if self.expected is None or len(self.expected) != n_move:
            have = "none" if self.expected is None else f"{len(self.expected)} ticks"
            return None, f"{START_NO_EXPECTED_YET} of the movement's {n_move} ticks (have {have})"
        self._movement_sync()
        gains = CouplingGains(*self.gains.shape, gains=self.gains)
        source = CoupledDMPSource(CoupledPolicy(self.dmp.copy(), gains, self.expected),
                                  self.player.settle_ticks, limits=self.limits)
        source.begin(self.latest[2] if self.latest is not None else None)
        return source, None

    def _on_goto(self, _request, response):
        if self.player.active:
            return self._busy(response)
        if self.latest is None:
            response.success, response.message = False, NO_STATE_YET
            return response
        q_now, target = self.latest[2], self.dmp.start
        outside = [f"{n} {x:.3f} rad not in [{a:.3f}, {b:.3f}]" for n, x, a, b in
                   zip(self.joint_names, target, self.limits.lower, self.limits.upper) if not a <= x <= b]
        if outside:
            response.success = False
            response.message = "start posture beyond the position limits: " + "; ".join(outside)
            return response
        duration = min_jerk_duration(q_now, target, self.v_goto, self.goto_min)
        self._begin("goto_start", min_jerk(q_now, target, duration, self.dmp.dt))
        response.success = True
        response.message = json.dumps({"motion_id": self.player.motion_id, "duration": duration,
                                       "target": target.tolist()})
        return response

    def _on_stop(self, _request, response):
        if not self.player.active:
            response.success, response.message = False, "no active motion"
            return response
        self._abort("stopped by /dmp/stop")
        response.success, response.message = True, json.dumps({"motion_id": self.player.motion_id})
        return response


def make_node(**node_kwargs) -> DmpNode:
    """Create the dmp node (rclpy must be initialised)."""
    return DmpNode(**node_kwargs)


def main(argv=None) -> int:
    return run("dmp", __doc__, [make_node], argv)
