#!/usr/bin/env python3
"""An independent stand-in for a real arm driver and a motion-capture system.

What a real ballcup set-up offers the project's nodes, written without looking at how the
project does it: a ros2_control-like driver (``joint_state_broadcaster`` publishing
``/joint_states``, a ``JointGroupEffortController`` listening on
``/effort_controller/commands``) and a mocap driver (like ``vrpn_mocap``) publishing
``geometry_msgs/PoseStamped`` of the ball and the cup.

Why it shares nothing with the project: it exists so that tests can show the project's nodes
work with hardware they did not write. Code or configuration shared with the project would
also share its mistakes (the same joint order, the same clock, the same QoS, the same dynamics
parameters) and hide them. So this file imports no ``ballcup_ros`` module and nothing from
``test/``, reads no project YAML, and knows the arm only from the URDF given on the command
line (through Pinocchio). It has its own friction and motor inertia, its own clock (wall time at start-up plus
an offset, advanced by the arm's time, jittered), its own joint order in ``/joint_states`` and its own guess of where the cup sits.

Physics: ``pin.aba`` forward dynamics, semi-implicit Euler in <= 1 ms substeps covering the
real wall time between control ticks (at most ``--max-tick-span``, 4 ms, a tick: a real arm's
driver is real-time, this host is not, and a stall of this process must not let the arm run
open-loop on a stale command; the driver's clock then pauses with the arm), viscous friction (implicit in the
velocity update, so light wrist links stay stable), torques clipped
to the URDF effort limits. Brakes hold the arm until the first effort command arrives (and
again, for good, if the state ever becomes non-finite). No position limits, no /sim/reset.
Mocap samples are the poses of the current state, captured on their own timer, published after
a latency and stamped with the capture time on this driver's clock.

Run: ``python test/independent_arm.py --urdf ballcup_ros/urdf/wam7.urdf`` (SIGINT/SIGTERM end it).
"""
from __future__ import annotations

import argparse
import array
import collections
import json
import math
import os
import random
import signal
import sys
import time

import numpy as np
import pinocchio as pin
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

PARKED = [0.0, 0.4, 0.0, 1.2, 0.0, 0.0, 0.0]   # rad: where this driver's arm rests at power-up (7 joints)
#: kg m^2: this arm's reflected motor inertia per joint (7 joints), its own figures (a
#: datasheet's, not identified: up to a quarter off what a controller's model may assume). A
#: geared or cable-driven arm has one; an arm without it would have light wrist and upper-arm
#: links under stiff joint servos, a plant no torque controller at 250 Hz is tuned for
MOTOR_INERTIA = [0.12, 0.09, 0.045, 0.06, 0.0025, 0.0018, 0.0006]
SUBSTEP = 1e-3                     # s, physics substep
BALL_DROP = 0.37                   # m: this mocap's made-up ball, straight below the cup's bottom
RX90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])   # cup z = tool -y


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a = p.add_argument
    a("--urdf", required=True, help="URDF of the arm (the only description this driver reads)")
    a("--rate", type=float, default=500.0, help="control loop / /joint_states rate [Hz]")
    a("--friction", type=float, default=0.5, help="viscous joint friction [N m s/rad], every joint")
    a("--mass-scale", type=float, default=1.0, help="factor on every link's mass and inertia")
    a("--motor-inertia", default=None, help="reflected motor inertia q1,q2,... [kg m^2], URDF order "
      "(default: this driver's own values for a 7-joint arm, zeros otherwise)")
    a("--start", default=None, help="start posture q1,q2,... [rad], URDF order "
      "(default: a parked posture for a 7-joint arm, zeros otherwise)")
    a("--tool-frame", default="flange", help="URDF frame the cup is mounted on")
    a("--joint-order", choices=("urdf", "reversed", "shuffled"), default="reversed",
      help="order of the names in /joint_states (shuffled: fixed seed)")
    a("--extra-joint", action="append", default=[], metavar="NAME",
      help="extra joint in /joint_states at position 0 (repeatable)")
    a("--drop-joint", action="append", default=[], metavar="NAME",
      help="leave this arm joint out of /joint_states (repeatable)")
    a("--clock-offset", type=float, default=1000.0, help="offset of this driver's clock from time.time() [s]")
    a("--jitter", type=float, default=0.0002, help="Gaussian stamp jitter, std [s]")
    a("--mocap-rate", type=float, default=120.0, help="motion-capture rate [Hz]")
    a("--mocap-qos", choices=("best_effort", "reliable"), default="best_effort",
      help="reliability of the mocap publishers (depth 10)")
    a("--mocap-clock-offset", type=float, default=0.0, metavar="S",
      help="extra offset of the mocap's clock [s]: motion capture on another host whose clock is not synchronised")
    a("--mocap-latency", type=float, default=0.004,
      help="delay from capture to publication [s] (due samples go out at the next control or mocap tick)")
    a("--mocap-loss", type=float, default=0.0, help="fraction of mocap samples dropped at random")
    a("--ball-topic", default="/ball/pose", help="ball PoseStamped topic")
    a("--cup-topic", default="/cup/pose", help="cup PoseStamped topic")
    a("--no-cup", action="store_true", help="publish no cup pose (only the ball is tracked)")
    a("--fault-mocap-stop-after", type=float, default=None, metavar="S",
      help="mocap stops publishing S s after the first effort command")
    a("--fault-stamps-backwards-at", type=float, default=None, metavar="S",
      help="once, S s after the first command, joint-state stamps jump 0.5 s back")
    a("--fault-clock-jump-at", type=float, default=None, metavar="S",
      help="once, S s after the first command, the stamps of all streams jump 5 s forward")
    a("--faults-on-signal", default="", metavar="LIST",
      help="comma-separated faults, the next one on each SIGUSR1: mocap_pause (no mocap for "
      "--mocap-pause s), stamps_backwards (joint-state stamps 0.5 s back), clock_jump (all stamps 5 s on)")
    a("--mocap-pause", type=float, default=1.0, metavar="S", help="length of a mocap_pause fault [s]")
    a("--max-tick-span", type=float, default=0.004, metavar="S",
      help="most time one control tick advances the arm and the driver's clock [s]: this host is not "
      "real-time, and a stall of the stand-in itself would otherwise let the arm run open-loop on a "
      "stale command, which a real arm's real-time driver never does; the stall is counted and logged")
    a("--stats-file", default=None, help="JSON counters, written every second and on exit")
    a("--seed", type=int, default=0, help="seed of jitter, loss and the shuffled order")
    a("--niceness", type=int, default=None,
      help="the driver's scheduling niceness (a real arm's driver runs at a real-time priority, ahead of "
           "the host's other work; raising it needs the right to, else a warning)")
    args = p.parse_args(argv)
    if args.rate <= 0 or args.mocap_rate <= 0:
        p.error("--rate and --mocap-rate must be > 0")
    if not 0.0 <= args.mocap_loss < 1.0:
        p.error("--mocap-loss must be in [0, 1)")
    if args.friction < 0 or args.mass_scale <= 0 or args.jitter < 0 or args.mocap_latency < 0:
        p.error("--friction, --jitter, --mocap-latency must be >= 0 and --mass-scale > 0")
    return args


class Stamps:
    """One stream's stamps: the driver's clock + offset + jitter, strictly increasing."""

    def __init__(self, offset_s, jitter_s, rng):
        self.shift, self.jitter, self.rng, self.last = int(offset_s * 1e9), jitter_s * 1e9, rng, None

    def __call__(self, t_ns):
        v = t_ns + self.shift + (int(self.rng.gauss(0.0, self.jitter)) if self.jitter else 0)
        if self.last is not None and v <= self.last:
            v = self.last + 1
        self.last = v
        return v

    def jump(self, seconds):
        self.shift += int(seconds * 1e9)
        self.last = None                   # the one jump is let through, monotonic after it


def fail(message):
    """A configuration error: message and exit status 2, like argparse's."""
    print(f"independent_arm: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def set_stamp(header, ns):
    header.stamp.sec, header.stamp.nanosec = divmod(ns, 1_000_000_000)


class ArmDriver(Node):
    def __init__(self, args):
        super().__init__("arm_driver")
        self.args = args
        self.rng = random.Random(args.seed)
        m = self.model = pin.buildModelFromUrdf(args.urdf)
        if m.nq != m.nv or any(j.nq != 1 for j in m.joints[1:]):
            fail(f"{args.urdf}: only revolute joints are supported")
        for i in range(1, m.njoints):
            inertia = m.inertias[i]
            m.inertias[i] = pin.Inertia(inertia.mass * args.mass_scale, inertia.lever.copy(),
                                        inertia.inertia * args.mass_scale)
        self.names = list(m.names[1:])
        n = len(self.names)
        motor = (MOTOR_INERTIA if n == 7 else [0.0] * n) if args.motor_inertia is None \
            else [float(v) for v in args.motor_inertia.split(",")]
        if len(motor) != n or not all(math.isfinite(v) and v >= 0 for v in motor):
            fail(f"--motor-inertia needs {n} finite values >= 0, got {args.motor_inertia!r}")
        m.armature[:] = motor              # aba and computeMinverse take it into the mass matrix
        self.data, self.kin = m.createData(), m.createData()
        if not m.existFrame(args.tool_frame):
            fail(f"{args.urdf}: no frame {args.tool_frame!r}")
        self.tool = m.getFrameId(args.tool_frame)
        self.limit = np.array(m.effortLimit, dtype=float)
        start = (PARKED if n == 7 else [0.0] * n) if args.start is None \
            else [float(v) for v in args.start.split(",")]
        if len(start) != n or not np.all(np.isfinite(start)):
            fail(f"--start needs {n} finite values, got {args.start!r}")
        self.q, self.qd = np.array(start, dtype=float), np.zeros(n)
        self.tau_cmd = np.zeros(n)         # latest accepted command, clipped (zero-order hold)
        self.braked, self.faulted = True, False

        # /joint_states layout: which arm joints, in which order, plus extra joints at 0
        for name in args.drop_joint:
            if name not in self.names:
                fail(f"--drop-joint {name!r}: not a joint of the arm {self.names}")
        order = list(range(n))
        if args.joint_order == "reversed":
            order.reverse()
        elif args.joint_order == "shuffled":
            shuffler = random.Random(args.seed)
            while n > 1 and order == sorted(order):
                shuffler.shuffle(order)
        self.sel = np.array([i for i in order if self.names[i] not in args.drop_joint], dtype=int)
        published = [self.names[i] for i in self.sel] + list(args.extra_joint)
        if len(set(published)) != len(published):
            fail(f"duplicate joint names in /joint_states: {published}")
        self.pos_buf, self.vel_buf, self.eff_buf = (np.zeros(len(published)) for _ in range(3))
        self.js = JointState(name=published)

        # clocks and counters
        self.js_stamps = Stamps(args.clock_offset, args.jitter, self.rng)
        self.mocap_stamps = Stamps(args.clock_offset + args.mocap_clock_offset, args.jitter, self.rng)
        self.stats = dict(ticks=0, missed_deadlines=0, commands=0, rejected_commands=0,
                          mocap_samples=0, max_tick_period_ms=0.0, published_states=0,
                          mocap_dropped=0, stale_command_ticks=0, max_command_age_ms=0.0)
        self.last_cmd_ns = None            # monotonic ns of the newest accepted command
        self.next_warning = {}             # warn_every: key -> monotonic s of the next allowed
        self.period_ns = int(1e9 / args.rate)
        self.last_tick = time.monotonic_ns()
        self.clock_ns = time.time_ns()     # the driver's own clock, advanced by the arm's time
        self.first_cmd = None              # monotonic ns of the first accepted command
        self.done_faults = set()
        self.mocap_on = True
        self.fault_plan = [f for f in args.faults_on_signal.split(",") if f]
        unknown = set(self.fault_plan) - {"mocap_pause", "stamps_backwards", "clock_jump"}
        if unknown:
            fail(f"--faults-on-signal: unknown faults {sorted(unknown)}")
        self.signalled = []                # SIGUSR1s not yet acted on
        self.mocap_resume = None           # monotonic ns when a paused mocap resumes
        signal.signal(signal.SIGUSR1, lambda signum, frame: self.signalled.append(signum))
        self.queue = collections.deque()   # (due monotonic ns, stamp ns, ball pose, cup pose)

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        reliable = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                              reliability=ReliabilityPolicy.RELIABLE)
        mocap_qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                               reliability=ReliabilityPolicy.BEST_EFFORT if args.mocap_qos == "best_effort"
                               else ReliabilityPolicy.RELIABLE)
        self.js_pub = self.create_publisher(JointState, "/joint_states", reliable)
        self.ball_pub = self.create_publisher(PoseStamped, args.ball_topic, mocap_qos)
        self.cup_pub = None if args.no_cup else self.create_publisher(PoseStamped, args.cup_topic, mocap_qos)
        self.ball_msg, self.cup_msg = PoseStamped(), PoseStamped()
        self.ball_msg.header.frame_id = self.cup_msg.header.frame_id = "world"
        self.ball_msg.pose.orientation.w = 1.0
        self.create_subscription(Float64MultiArray, "/effort_controller/commands", self.on_command, reliable)
        self.create_timer(1.0 / args.rate, self.tick, clock=steady)
        self.create_timer(1.0 / args.mocap_rate, self.capture, clock=steady)
        self.create_timer(1.0, self.write_stats, clock=steady)
        self.get_logger().info(
            f"arm_driver ready: arm joints {self.names} (URDF order), /joint_states names {published}; "
            f"control {args.rate:g} Hz on wall clock, /joint_states reliable depth 10, commands on "
            f"/effort_controller/commands reliable depth 10; mocap {args.mocap_rate:g} Hz {args.mocap_qos} "
            f"depth 10 on {args.ball_topic}{'' if args.no_cup else ' and ' + args.cup_topic}, latency "
            f"{args.mocap_latency * 1e3:g} ms, loss {args.mocap_loss:g}; clock offset {args.clock_offset:g} s, "
            f"jitter {args.jitter * 1e3:g} ms; friction {args.friction:g}, mass scale {args.mass_scale:g}")

    # -- effort commands -----------------------------------------------------------------------
    def on_command(self, msg):
        tau = np.asarray(msg.data, dtype=float)
        if tau.shape != self.q.shape or not np.all(np.isfinite(tau)):
            self.stats["rejected_commands"] += 1
            self.warn_every("command", 1.0, f"rejected effort command ({len(msg.data)} values, "
                            f"expected {len(self.q)} finite): keeping the last one")
            return
        np.clip(tau, -self.limit, self.limit, out=self.tau_cmd)
        self.stats["commands"] += 1
        self.last_cmd_ns = time.monotonic_ns()
        if self.first_cmd is None:
            self.first_cmd = time.monotonic_ns()
            if not self.faulted:
                self.braked = False
                self.get_logger().info("first effort command: brakes released")

    def warn_every(self, key, period_s, message):
        """A warning at most every ``period_s`` per ``key``; ``message`` a string or a callable
        making it. (rclpy's own throttle inspects the caller's frame on every call, milliseconds
        on a slow host: from a control loop that makes every late tick later.)"""
        now = time.monotonic()
        if now < self.next_warning.get(key, 0.0):
            return
        self.next_warning[key] = now + period_s
        self.get_logger().warning(message() if callable(message) else message)

    # -- control loop ----------------------------------------------------------------------------
    def tick(self):
        now = time.monotonic_ns()
        span_ns, self.last_tick = now - self.last_tick, now
        st = self.stats
        st["ticks"] += 1
        if st["ticks"] > 1:
            st["max_tick_period_ms"] = max(st["max_tick_period_ms"], span_ns * 1e-6)
            if span_ns > 2 * self.period_ns:
                st["missed_deadlines"] += 1
                self.warn_every("deadline", 2.0, lambda: f"control tick {span_ns * 1e-6:.1f} ms after the "
                                f"last ({st['missed_deadlines']} missed deadlines so far)")
        span = min(span_ns * 1e-9, self.args.max_tick_span)
        if not self.braked:
            # how long the arm has run on the newest command: a controller starved of the CPU
            # leaves the arm open-loop on a stale torque, as no real-time controller would
            age_ms = (now - self.last_cmd_ns) * 1e-6
            st["max_command_age_ms"] = max(st["max_command_age_ms"], age_ms)
            if age_ms > 3e3 / self.args.rate:
                st["stale_command_ticks"] += 1
                if age_ms > 20.0:
                    self.warn_every("stale", 1.0, lambda: f"running on an effort command {age_ms:.0f} ms "
                                    f"old ({st['stale_command_ticks']} stale ticks so far)")
            self.integrate(span)
        self.clock_ns += int(span * 1e9)   # the driver's clock: the arm's time, not this host's
        self.faults(now)
        stamp = self.js_stamps(self.clock_ns)
        set_stamp(self.js.header, stamp)
        k = len(self.sel)
        self.pos_buf[:k] = self.q[self.sel]
        self.vel_buf[:k] = self.qd[self.sel]
        self.eff_buf[:k] = 0.0 if self.braked else self.tau_cmd[self.sel]
        self.js.position = array.array("d", self.pos_buf.tobytes())
        self.js.velocity = array.array("d", self.vel_buf.tobytes())
        self.js.effort = array.array("d", self.eff_buf.tobytes())
        self.js_pub.publish(self.js)
        st["published_states"] += 1
        self.publish_due(now)

    def integrate(self, span):
        n = max(1, math.ceil(span / SUBSTEP - 1e-9))
        h = span / n
        q_safe = self.q.copy()
        m, d, q, qd, fric = self.model, self.data, self.q, self.qd, self.args.friction
        # friction taken implicitly (qd_new = qd + h M^-1 (tau - b - c qd_new)): explicit
        # viscous friction is unstable at 1 ms on light wrist links. M^-1 of the tick's first
        # substep serves its others (a tick moves the arm by milliradians)
        minv = pin.computeMinverse(m, d, q)
        minv = np.triu(minv) + np.triu(minv, 1).T           # Pinocchio fills the upper half
        implicit = np.linalg.inv(np.eye(len(q)) + (h * fric) * minv)
        for _ in range(n):
            qdd = pin.aba(m, d, q, qd, self.tau_cmd - fric * qd)
            qd += implicit @ (h * qdd)
            q += h * qd
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            self.q[:], self.qd[:] = q_safe, 0.0
            self.braked = self.faulted = True
            self.get_logger().error("state became non-finite: brakes on, holding the last finite posture")

    def signalled_faults(self, now):
        """The faults asked for by SIGUSR1, in the order of --faults-on-signal."""
        while self.signalled and self.fault_plan:
            self.signalled.pop()
            fault = self.fault_plan.pop(0)
            if fault == "mocap_pause":
                self.mocap_on, self.mocap_resume = False, now + int(self.args.mocap_pause * 1e9)
                self.queue.clear()
            elif fault == "stamps_backwards":          # the host's clock steps back
                self.js_stamps.jump(-0.5)
                self.mocap_stamps.jump(-0.5)
            elif fault == "clock_jump":
                self.js_stamps.jump(5.0)
                self.mocap_stamps.jump(5.0)
            self.get_logger().warning(f"fault on signal: {fault}")
        if self.mocap_resume is not None and now >= self.mocap_resume:
            self.mocap_on, self.mocap_resume = True, None
            self.get_logger().warning("motion capture resumed")

    def faults(self, now):
        self.signalled_faults(now)
        if self.first_cmd is None:
            return
        t, a = (now - self.first_cmd) * 1e-9, self.args
        if a.fault_mocap_stop_after is not None and t >= a.fault_mocap_stop_after and self.mocap_on:
            self.mocap_on = False
            self.queue.clear()
            self.get_logger().warning("fault: motion capture stopped")
        if a.fault_stamps_backwards_at is not None and t >= a.fault_stamps_backwards_at \
                and "back" not in self.done_faults:
            self.done_faults.add("back")
            self.js_stamps.jump(-0.5)
            self.get_logger().warning("fault: joint-state stamps jump 0.5 s back")
        if a.fault_clock_jump_at is not None and t >= a.fault_clock_jump_at \
                and "jump" not in self.done_faults:
            self.done_faults.add("jump")
            self.js_stamps.jump(5.0)
            self.mocap_stamps.jump(5.0)
            self.get_logger().warning("fault: clock jumps 5 s forward")

    # -- motion capture ----------------------------------------------------------------------------
    def capture(self):
        now = time.monotonic_ns()
        if self.mocap_on:
            stamp = self.mocap_stamps(self.clock_ns)
            pin.framesForwardKinematics(self.model, self.kin, self.q)
            tool = self.kin.oMf[self.tool]
            rot, pos = tool.rotation, tool.translation
            rim = pos - 0.14 * rot[:, 1]
            ball = pos - 0.05 * rot[:, 1] - np.array([0.0, 0.0, BALL_DROP])
            cup_q = pin.Quaternion(rot @ RX90).coeffs()            # x, y, z, w
            loss = self.args.mocap_loss
            send_ball = not (loss and self.rng.random() < loss)
            send_cup = self.cup_pub is not None and not (loss and self.rng.random() < loss)
            self.stats["mocap_dropped"] += (not send_ball) + (self.cup_pub is not None and not send_cup)
            due = now + int(self.args.mocap_latency * 1e9)
            self.queue.append((due, stamp, ball if send_ball else None, (rim, cup_q) if send_cup else None))
        self.publish_due(now)

    def publish_due(self, now):
        """Publish every captured sample whose latency has passed (checked by both timers)."""
        while self.queue and self.queue[0][0] <= now:
            _, stamp, ball, cup = self.queue.popleft()
            if ball is not None:
                msg = self.ball_msg
                set_stamp(msg.header, stamp)
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in ball)
                self.ball_pub.publish(msg)
                self.stats["mocap_samples"] += 1
            if cup is not None:
                msg, (rim, quat) = self.cup_msg, cup
                set_stamp(msg.header, stamp)
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in rim)
                o = msg.pose.orientation
                o.x, o.y, o.z, o.w = (float(v) for v in quat)
                self.cup_pub.publish(msg)
                self.stats["mocap_samples"] += 1

    # -- statistics ----------------------------------------------------------------------------------
    def write_stats(self):
        path = self.args.stats_file
        if path:
            tmp = f"{path}.tmp{os.getpid()}"
            with open(tmp, "w") as f:
                json.dump(dict(self.stats, braked=self.braked, faulted=self.faulted), f)
            os.replace(tmp, path)


def main(argv=None):
    argv = sys.argv if argv is None else argv
    args = parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    if args.niceness is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, args.niceness)
            if os.path.exists("/proc/self/autogroup"):    # the scheduler weighs sessions' groups
                with open("/proc/self/autogroup", "w") as f:
                    f.write(str(args.niceness))
        except OSError as exc:
            print(f"arm_driver: warning: niceness {args.niceness} not set: {exc}", file=sys.stderr)
    # Our own SIGINT/SIGTERM handlers only set a flag; the loop below then stops spinning and
    # shuts down in order. (rclpy's handlers shut the context down under a spinning executor,
    # which can end in an RCLError from a wait set made on a dead context.) The control timer
    # wakes the wait every 1/rate s, so the Python handler runs promptly.
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    try:
        node = ArmDriver(args)
        executor = EventsExecutor()   # (the SingleThreadedExecutor spends more than the arm's physics)
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.write_stats()
            node.get_logger().info(f"arm_driver stopping: {json.dumps(node.stats)}")
            node.destroy_node()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
