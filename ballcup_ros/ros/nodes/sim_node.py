"""``sim`` - the MuJoCo hardware stand-in: what a real arm driver plus motion capture offer.

Publishes
  /joint_states               sensor_msgs/JointState      name, position, velocity, effort (QoS stream)
  /ball/pose                  geometry_msgs/PoseStamped   ball centre, frame ``world`` (QoS stream;
                                                          hardware: QoS sensor, best effort)
  /cup/pose                   geometry_msgs/PoseStamped   rim centre, z out of the opening (QoS
                                                          stream; hardware: QoS sensor, best effort)
  /clock                      rosgraph_msgs/Clock         simulated time (QoS state)
  /tf                         tf2_msgs/TFMessage          world -> every moving URDF link, ``cup`` (the
                                                          cup body: string anchor, z out of the opening)
                                                          and ``cup_rim`` (rim centre): MuJoCo's body
                                                          poses; a flat tree (parent ``world`` for
                                                          all); every ``scene.tf_every`` ticks (QoS
                                                          stream)
  /tf_static                  tf2_msgs/TFMessage          world -> the links fixed to it (``base_link``,
                                                          the mount), once (QoS latched)
  /robot_description          std_msgs/String             the URDF text, once (QoS latched), as
                                                          robot_state_publisher offers it
  /scene/markers              visualization_msgs/MarkerArray  frame ``world``, namespace ``ballcup``: cup
                                                          (id 0, cylinder), ball (1, sphere of
                                                          ``ball.radius``), string (2, anchor to ball
                                                          centre), arm (3, polyline through the link
                                                          origins); with /tf (QoS stream)
Subscribes
  /effort_controller/commands std_msgs/Float64MultiArray  one torque per joint, N m (QoS state)
Services
  /sim/reset                  std_srvs/Trigger            arm to the start posture at rest, ball hanging
                                                          at rest; message = JSON {"episode_start_ns"}
  /sim/status                 std_srvs/Trigger            message = JSON counters (steps, commands,
                                                          rejected, resets, late_ticks, ticks); in
                                                          realtime and hardware also "period_us":
                                                          median, p99 and max wall-clock tick period
                                                          over the last 5000 ticks (10 s), and
                                                          "late_share": the share of those periods
                                                          over 1.5 control periods; in
                                                          hardware also "hardware": counts of states
                                                          (lost), mocap captures, samples (lost,
                                                          released)
Parameters (config/sim.yaml; ``--ros-args -p name:=value`` or ``--params-file``)
  mode                        lockstep: one control period per command received (deterministic);
                              realtime: a 500 Hz wall-clock timer, zero-order hold of the last command;
                              hardware: realtime, timed like a real driver and motion capture (below)
  seed, control_period, physics_timestep, start_posture, ball.*, string.*, contact.*,
  perturbation.*, hardware.*   - see config/sim.yaml; the arm and its cup are config/robot.yaml's
  scene.tf_every              control ticks between two /tf and /scene/markers (default 10 = 50 Hz;
                              0 = neither); each stamped as that tick's /joint_states
  scene.frame_prefix          prefixed to every frame id it publishes ('' = ``world``, ...; e.g.
                              ``robot_0/`` for robot 0 of several sharing /tf)

Time: every message of one step carries the same stamp (/tf and /scene/markers too: in hardware
mode the stamp of that tick's /joint_states, published or lost), but for a ball or cup sample
captured earlier (the ``perturbation.pose_delay_max`` / ``pose_loss`` of sim.yaml: late, or held
over a lost one), which keeps the stamp of its capture as motion capture stamps it (a dmp node
pairing poses by equal stamps then waits: use ``coupling.sync:=latest`` with those). Stamps and /clock never run
backwards: the clock goes on across resets (the episode's start time is in the reset reply).
Hardware mode (``mode:=hardware``, the realtime timer and hold, both timers on the steady clock)
times its messages as a real arm driver and motion capture would, with ``hardware.*``:
/joint_states at each 500 Hz tick stamped with the node's clock (ROS time: the wall clock, or
/clock under use_sim_time) plus Gaussian jitter (``stamp_jitter``, s), strictly increasing, a
fraction ``state_loss`` not published; /ball/pose and /cup/pose from a timer of their own at
``mocap_rate`` Hz, each the pose at that timer's tick stamped with the node's clock then (plus
jitter, its own stream), published ``mocap_latency`` s later (at the first tick of either timer
after that), each body's sample lost with probability ``mocap_loss``; samples taken before a
reset may still arrive after it, older than the episode's start. The reset reply's
``episode_start_ns`` is the stamp of the state published at the reset (never lost), on the
node's clock; /clock stays the simulated time of the physics, a clock of its own. Jitter and
loss come from generators of their own seeded by ``seed``
(:class:`ballcup_ros.ros.logic.hardware_timing.HardwareTiming`), the physics' draws are as in
the other modes.
Protocol (lockstep): a /joint_states after each reset and after each step; the sim steps
exactly once per command received and otherwise waits. A command that is not one finite
number per joint is rejected (throttled error, counted) and the last valid one is used instead; until
the first valid command after a reset the arm stays braked (no step).
3D scene: /tf and /scene/markers are published after the step's /joint_states (which stays the
step's last message of the control topics), at a reset and then every ``scene.tf_every`` published
states, only while someone subscribes (looked at every 25 of them and at resets); they only read
the state, so lockstep results are unchanged. tf2_msgs is not among the ROS 2 wheels on PyPI:
without it /tf and /tf_static are off (said at start-up) and the markers still draw the arm.

usage: ros2 run ballcup_ros sim [--ros-args ...]   |   python -m ballcup_ros sim [--ros-args ...]
"""
from __future__ import annotations

import json
import time
from collections import deque

import mujoco
import numpy as np
from geometry_msgs.msg import Point, PoseStamped, TransformStamped
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from ballcup_ros.ros.interfaces import (BALL_POSE, CUP_POSE, EFFORT_COMMANDS, JOINT_STATES, ROBOT_DESCRIPTION,
                                        SCENE_MARKERS, SIM_RESET, TF, TF_STATIC)
from ballcup_ros.ros.logic.hardware_timing import HardwareTiming
from ballcup_ros.ros.logic.sim_bookkeeping import CommandHold, SimClock
from ballcup_ros.ros.nodes._ros import Throttle, declare_and_validate, float64_field, ns_to_stamp, qos, run
from ballcup_ros.sim.config import SIM_SCHEMA, load_sim_config
from ballcup_ros.sim.scene import WORLD, Scene
from ballcup_ros.sim.simulator import BallCupSim, SimulationDiverged

try:
    from tf2_msgs.msg import TFMessage
except ImportError:         # not among the ROS 2 wheels on PyPI (a system ROS 2 install has it)
    TFMessage = None

#: the markers of /scene/markers, by id
CUP_MARKER, BALL_MARKER, STRING_MARKER, ARM_MARKER = range(4)
_LOOK_EVERY = 25            # scene publications between two looks for subscribers


def _quat_xyzw(rot: np.ndarray) -> tuple[float, float, float, float]:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).ravel())
    return float(q[1]), float(q[2]), float(q[3]), float(q[0])


class SimNode(Node):
    """The ``sim`` node: topics, services and parameters as in the module docstring."""

    def __init__(self, **node_kwargs):
        super().__init__("sim", **node_kwargs)
        params = declare_and_validate(self, SIM_SCHEMA, "sim",
                                      extra_checks=lambda flat: load_sim_config(flat))
        self.sim = BallCupSim(params, rng=np.random.default_rng(params["seed"]))
        self.mode = params["mode"]
        self.clock = SimClock(self.sim.dt)      # the stamps: never backwards across resets
        self.hold = CommandHold(self.sim.n_joints)   # braked until a valid command, then the last one
        self.stats = dict(steps=0, commands=0, rejected=0, resets=0, late_ticks=0,
                          diverged=0, ticks=0)
        self._periods: deque[int] = deque(maxlen=5000)  # realtime tick periods, ns
        self._last_tick_ns = None
        self._warn = Throttle(1.0)

        # hardware mode: driver and motion capture timing (None in lockstep and realtime)
        self.hw = HardwareTiming(
            stamp_jitter=params["hardware.stamp_jitter"], mocap_latency=params["hardware.mocap_latency"],
            mocap_loss=params["hardware.mocap_loss"], state_loss=params["hardware.state_loss"],
            seed=params["seed"]) if self.mode == "hardware" else None
        mocap_qos = qos("sensor") if self.hw is not None else qos("stream")

        self.js_pub = self.create_publisher(JointState, JOINT_STATES, qos("stream"))
        self.ball_pub = self.create_publisher(PoseStamped, BALL_POSE, mocap_qos)
        self.cup_pub = self.create_publisher(PoseStamped, CUP_POSE, mocap_qos)
        self.clock_pub = self.create_publisher(Clock, "/clock", qos("state"))
        self.create_subscription(Float64MultiArray, EFFORT_COMMANDS,
                                 self._on_command, qos("state"))
        self.create_service(Trigger, SIM_RESET, self._on_reset)
        self.create_service(Trigger, "/sim/status", self._on_status)

        self._js = JointState(name=list(self.sim.joint_names))
        n = len(self._js.name)
        # filled in place at every tick (views of the message's own arrays)
        self._js_q, self._js_qd, self._js_effort = (float64_field(self._js, f, n)
                                                    for f in ("position", "velocity", "effort"))
        self._ball = PoseStamped()
        self.frames = params["scene.frame_prefix"]      # '' or 'robot_0/' (several robots on one /tf)
        world = self.frames + WORLD
        self._ball.header.frame_id = world
        self._ball.pose.orientation.w = 1.0
        self._cup = PoseStamped()
        self._cup.header.frame_id = world
        self._clock_msg = Clock()
        self._clock_wanted = True
        self._setup_scene(params["scene.tf_every"])
        if self.mode == "realtime":
            self.create_timer(self.sim.dt, self._on_tick)
        extra = ""
        if self.hw is not None:
            # the steady clock: under use_sim_time the node's clock follows the /clock this very
            # node publishes from its ticks, and a timer on it would never fire
            steady = RosClock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(self.sim.dt, self._on_tick, clock=steady)
            self.create_timer(1.0 / params["hardware.mocap_rate"], self._on_mocap, clock=steady)
            extra = (f", mocap {params['hardware.mocap_rate']:g} Hz "
                     f"+{params['hardware.mocap_latency'] * 1e3:g} ms, "
                     f"loss {params['hardware.mocap_loss']:g}, "
                     f"jitter {params['hardware.stamp_jitter'] * 1e6:g} us")
        self.get_logger().info(
            f"MuJoCo stand-in ready: mode={self.mode}, {1 / self.sim.dt:.0f} Hz, "
            f"string {self.sim.string_length:.3f} m{extra}")
        self._publish_state()

    # -- time ----------------------------------------------------------------------
    @property
    def now_ns(self) -> int:
        return self.clock.now_ns(self.sim.steps)

    def _ros_now_ns(self) -> int:
        """The node's clock (ROS time), ns: what hardware mode stamps with."""
        return self.get_clock().now().nanoseconds

    # -- commands ------------------------------------------------------------------
    def _on_command(self, msg):
        self.stats["commands"] += 1
        tau, fault = self.hold.receive(msg.data)
        if fault is not None:
            self.stats["rejected"] += 1
            if self._warn(fault):
                self.get_logger().error(
                    f"/effort_controller/commands rejected: {fault} "
                    f"({self.stats['rejected']} rejected so far); keeping the last valid command")
        if tau is not None and self.mode == "lockstep":
            self._step(tau)

    def _on_tick(self):
        now = time.monotonic_ns()
        if self._last_tick_ns is not None:
            self._periods.append(now - self._last_tick_ns)
        self._last_tick_ns = now
        self.stats["ticks"] += 1
        if self.hw is not None:
            self._release_mocap(self._ros_now_ns())
        tau, late = self.hold.tick()
        if tau is None:
            self.clock.idle()                           # braked: time goes on
            self._publish_state()
            return
        self.stats["late_ticks"] += late
        self._step(tau)

    def _step(self, tau):
        try:
            self.sim.step(tau)
        except SimulationDiverged as exc:
            self.stats["diverged"] += 1
            self.get_logger().error(f"{exc}; resetting the simulated robot")
            self._reset()
            return
        self.stats["steps"] += 1
        self._publish_state()

    # -- services ------------------------------------------------------------------
    def _reset(self) -> int:
        start = self.clock.reset(self.sim.steps)
        self.sim.reset()
        self.hold.reset()
        self.stats["resets"] += 1
        stamp = self._publish_state(at_reset=True)
        return start if self.hw is None else stamp     # hardware: the node's clock

    def _on_reset(self, _request, response):
        start = self._reset()
        response.success = True
        response.message = json.dumps({"episode_start_ns": start,
                                       "episode_params": self.sim.episode_params})
        return response

    def _on_status(self, _request, response):
        status = dict(self.stats)
        if self.hw is not None:
            status["hardware"] = dict(self.hw.counts)
        if self._periods:
            periods = np.array(self._periods) * 1e-3
            status["period_us"] = {"median": float(np.median(periods)),
                                   "p99": float(np.percentile(periods, 99)),
                                   "max": float(periods.max()), "n": len(periods)}
            status["late_share"] = float(np.mean(periods > 1.5 * self.sim.dt * 1e6))
        response.success = True
        response.message = json.dumps(status)
        return response

    # -- publishing ----------------------------------------------------------------
    def _clock_listeners(self, steps: int) -> bool:
        # /clock only costs when nobody listens; look again every 250 steps and at resets
        if steps % 250 == 0:
            self._clock_wanted = self.clock_pub.get_subscription_count() > 0
        return self._clock_wanted

    def _publish_state(self, at_reset: bool = False) -> int:
        """Publish the state after a step, an idle tick or a reset; returns the stamp of its
        /joint_states (ns)."""
        if self.hw is not None:
            return self._publish_hardware_state(at_reset)
        stamp_ns = self.now_ns
        sim, js = self.sim, self._js
        stamp = ns_to_stamp(stamp_ns, out=js.header.stamp)
        self._js_q[:], self._js_qd[:], self._js_effort[:] = sim.q, sim.qd, sim.effort
        ball, cup = self._ball, self._cup
        captured = sim.measured_pose_step
        # motion capture stamps a sample when it is taken: a late or held-over one keeps its stamp
        ball.header.stamp = cup.header.stamp = (stamp if captured == sim.steps
                                                else ns_to_stamp(self.clock.now_ns(captured)))
        b = sim.measured_ball_pos
        ball.pose.position.x, ball.pose.position.y, ball.pose.position.z = b[0], b[1], b[2]
        c = sim.measured_cup_pos
        cup.pose.position.x, cup.pose.position.y, cup.pose.position.z = c[0], c[1], c[2]
        o = cup.pose.orientation
        o.x, o.y, o.z, o.w = _quat_xyzw(sim.cup_orientation)
        if self._clock_listeners(sim.steps):
            self._clock_msg.clock = stamp
            self.clock_pub.publish(self._clock_msg)
        self.ball_pub.publish(ball)
        self.cup_pub.publish(cup)
        self.js_pub.publish(js)                         # last: it triggers the next tick
        if self.scene_every:
            self._publish_scene(stamp, at_reset)        # after it: reads the state only
        return stamp_ns

    # -- publishing, hardware mode ---------------------------------------------------------
    def _publish_hardware_state(self, at_reset: bool) -> int:
        sim = self.sim
        stamp_ns, publish = self.hw.joint_state(self._ros_now_ns(), keep=at_reset)
        if self._clock_listeners(sim.steps):            # /clock: the physics' simulated time
            self._clock_msg.clock = ns_to_stamp(self.now_ns)
            self.clock_pub.publish(self._clock_msg)
        stamp = ns_to_stamp(stamp_ns)
        if publish:
            js = self._js
            js.header.stamp = stamp
            self._js_q[:], self._js_qd[:], self._js_effort[:] = sim.q, sim.qd, sim.effort
            self.js_pub.publish(js)
        if self.scene_every:
            self._publish_scene(stamp, at_reset)
        return stamp_ns

    # -- the 3D scene: /tf, /tf_static, /robot_description, /scene/markers ----------------------
    def _setup_scene(self, every: int):
        """Publishers and the messages filled in place at each scene tick (precreated)."""
        self.scene = scene = Scene(self.sim)
        self.scene_every = every
        self._scene_countdown = 0                       # publish at the first state
        self._scene_looks = 0
        self._tf_wanted = self._markers_wanted = True
        self.description_pub = self.create_publisher(String, ROBOT_DESCRIPTION, qos("latched"))
        with open(self.sim.robot.urdf_path, encoding="utf-8") as f:
            self.description_pub.publish(String(data=f.read()))
        self.tf_pub = self.tf_static_pub = self._tf_msg = None
        if TFMessage is None:
            self.get_logger().info("tf2_msgs is not installed: /tf and /tf_static are off; "
                                   "/scene/markers draws the arm")
        else:
            self.tf_static_pub = self.create_publisher(TFMessage, TF_STATIC, qos("latched"))
            pos, quat = scene.static_poses()
            stamp = ns_to_stamp(self.now_ns)
            self.tf_static_pub.publish(TFMessage(transforms=[
                _transform(name, stamp, p, q, self.frames)
                for name, p, q in zip(scene.static_frames, pos.tolist(), quat.tolist())]))
            if every:
                self.tf_pub = self.create_publisher(TFMessage, TF, qos("stream"))
                self._tf_msg = TFMessage(transforms=[_transform(n, stamp, prefix=self.frames) for n in scene.frames])
        self.markers_pub = None
        if every:
            self.markers_pub = self.create_publisher(MarkerArray, SCENE_MARKERS, qos("stream"))
            self._markers = MarkerArray(markers=self._make_markers())

    def _make_markers(self) -> list:
        scene, cup = self.scene, (0.85, 0.55, 0.2)
        d_cup, d_ball = 2 * scene.cup_radius, 2 * scene.ball_radius
        specs = [(CUP_MARKER, Marker.CYLINDER, (d_cup, d_cup, scene.cup_height), (*cup, 0.6), 0),
                 (BALL_MARKER, Marker.SPHERE, (d_ball, d_ball, d_ball), (0.2, 0.3, 0.9, 1.0), 0),
                 (STRING_MARKER, Marker.LINE_LIST, (0.002, 0.0, 0.0), (0.1, 0.1, 0.1, 1.0), 2),
                 (ARM_MARKER, Marker.LINE_STRIP, (0.03, 0.0, 0.0), (0.6, 0.6, 0.65, 1.0),
                  len(scene.markers()["arm"]))]
        out = []
        for mid, kind, scale, rgba, n_points in specs:
            m = Marker(ns="ballcup", id=mid, type=kind, action=Marker.ADD)
            m.header.frame_id = self.frames + WORLD
            m.pose.orientation.w = 1.0
            m.scale.x, m.scale.y, m.scale.z = scale
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            m.points = [Point() for _ in range(n_points)]
            out.append(m)
        return out

    def _scene_listeners(self, at_reset: bool) -> None:
        self._scene_looks -= 1
        if at_reset or self._scene_looks <= 0:
            self._scene_looks = _LOOK_EVERY
            self._tf_wanted = self.tf_pub is not None and self.tf_pub.get_subscription_count() > 0
            self._markers_wanted = self.markers_pub.get_subscription_count() > 0

    def _publish_scene(self, stamp, at_reset: bool) -> None:
        """/tf and /scene/markers at a reset and every ``scene.tf_every`` states, with ``stamp``."""
        self._scene_countdown -= 1
        if self._scene_countdown > 0 and not at_reset:
            return
        self._scene_countdown = self.scene_every
        self._scene_listeners(at_reset)
        if self._tf_wanted:
            pos, quat = self.scene.frame_poses()
            for t, p, q in zip(self._tf_msg.transforms, pos.tolist(), quat.tolist()):
                t.header.stamp = stamp
                v, r = t.transform.translation, t.transform.rotation
                v.x, v.y, v.z = p
                r.x, r.y, r.z, r.w = q
            self.tf_pub.publish(self._tf_msg)
        if self._markers_wanted:
            g = self.scene.markers()
            cup, ball, string, arm = self._markers.markers
            for m in self._markers.markers:
                m.header.stamp = stamp
            _set_pose(cup.pose, g["cup_pos"].tolist(), g["cup_quat"].tolist())
            b = g["ball"].tolist()
            p = ball.pose.position
            p.x, p.y, p.z = b
            a, e = string.points
            a.x, a.y, a.z = g["anchor"].tolist()
            e.x, e.y, e.z = b
            for p, xyz in zip(arm.points, g["arm"].tolist()):
                p.x, p.y, p.z = xyz
            self.markers_pub.publish(self._markers)

    def _on_mocap(self):
        """A motion capture sample of the ball and the cup, queued until it is due."""
        now = self._ros_now_ns()
        sim = self.sim
        self.hw.capture(now, {"ball": (sim.ball_pos, None),
                              "cup": (sim.cup_pos, _quat_xyzw(sim.cup_orientation))})
        self._release_mocap(now)

    def _release_mocap(self, now_ns: int):
        for body, stamp_ns, (pos, quat) in self.hw.due(now_ns):
            msg, pub = (self._ball, self.ball_pub) if body == "ball" else (self._cup, self.cup_pub)
            msg.header.stamp = ns_to_stamp(stamp_ns)
            p = msg.pose.position
            p.x, p.y, p.z = float(pos[0]), float(pos[1]), float(pos[2])
            if quat is not None:
                o = msg.pose.orientation
                o.x, o.y, o.z, o.w = quat
            pub.publish(msg)


def _transform(child: str, stamp, pos=(0.0, 0.0, 0.0), quat=(0.0, 0.0, 0.0, 1.0), prefix: str = "") -> TransformStamped:
    t = TransformStamped(child_frame_id=prefix + child)
    t.header.frame_id, t.header.stamp = prefix + WORLD, stamp
    v, r = t.transform.translation, t.transform.rotation
    v.x, v.y, v.z = pos
    r.x, r.y, r.z, r.w = quat
    return t


def _set_pose(pose, pos, quat_xyzw) -> None:
    p, o = pose.position, pose.orientation
    p.x, p.y, p.z = pos
    o.x, o.y, o.z, o.w = quat_xyzw


def make_node(**node_kwargs) -> SimNode:
    """Create the sim node (rclpy must be initialised)."""
    return SimNode(**node_kwargs)


def main(argv=None) -> int:
    return run("sim", __doc__, [make_node], argv)
