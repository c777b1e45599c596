"""``torque`` - Pinocchio inverse dynamics: joint accelerations in, joint torques out.

Subscribes
  /joint_states               sensor_msgs/JointState        matched by joint name, not index (QoS state)
  /dmp/reference              trajectory_msgs/JointTrajectory  one point: positions, velocities,
                                                            accelerations; joint_names optional (QoS state)
  /dmp/done                   std_msgs/String               the dmp node's end of a motion: its stamps
Publishes
  /effort_controller/commands std_msgs/Float64MultiArray    one torque per joint, N m, URDF order
                                                            (ros2_control JointGroupEffortController topic)
  /torque/health              std_msgs/String               JSON, one per movement, once its last tick is
                                                            answered: the arm's health over the
                                                            movement's stamps (QoS state; see below)
Services
  /torque/status              std_srvs/Trigger              message = JSON counters
Parameters (config/torque.yaml)
  mode              computed: tau = RNEA(q, qd, qdd_ref) + damping qd + string load
                    + Kp (q_ref - q) + Kd (qd_ref - qd), saturated at the torque limits;
                    gravity_comp: only the gravity torques (kinesthetic teach-in). Settable at run time.
  timing            lockstep: answer each reference with exactly one command, computed from the
                    /joint_states of the same stamp; realtime: answer each /joint_states with the
                    latest reference (zero-order hold) under the watchdog
  kp, kd            one gain per joint each (N m/rad, N m s/rad)
  watchdog_timeout  s (stamp time) without a fresh reference in realtime -> hold the current posture
  position_margin   rad: references are stopped this short of the URDF position limits
  qos.joint_states  reliable | best_effort: the subscription of /joint_states (a driver
                    publishing best effort)
  joints, armature, cup and hanging ball come from the robot description (config/robot.yaml)

Faults: references or joint states with non-finite values, wrong lengths or unknown joints are
rejected (throttled error naming the topic and the fault, counted); joint names in another
order are mapped by name; a non-finite torque is never published; torques beyond the limits
are clipped and counted.
Safety: every reference passes a guard (ballcup_ros.robot.safety.ReferenceGuard) that stops its
positions position_margin short of the URDF position limits and clips its velocities at the
velocity limits (counted as "guarded", throttled warning); torques are saturated at the
URDF effort limits. In realtime, a measured speed beyond a velocity limit or a position beyond a
position limit (ballcup_ros.robot.safety.StateGuard) makes the node brake - gravity compensation and
damping, tau = g(q) - kd qd - until every joint is below 10 % of its velocity limit and inside
its limits (counted as "safety_stops", error logged). A measured posture that no motion within
the velocity limits reaches from the previous state (ballcup_ros.robot.safety.PostureJump: a
simulator's reset, a re-homed encoder) is held where it is now, and references answering
states from before it are dropped: the arm is never dragged back to where it was (counted as
"posture_jumps", warning logged).

Health (ballcup_ros.ros.logic.tick_health): every answered state is logged with its arrival
(when the executor hands it over) and its command's publication on the wall clock, and the age
of the reference that answered it; per /dmp/done the ticks of that motion's stamps are summed
into /torque/health: {"motion_id", "kind", "first_stamp_ns", "last_stamp_ns", "timing", "ticks",
"period_ms", "late_ticks", "late_share" (answered over one period after arrival, or arriving over
two periods after the previous state though the driver stamped them closer), "late_answers", "long_gaps", "worst_answer_ms",
"worst_gap_ms", "stale_ticks", "stale_share" (answered with a reference older than the state
two states before), 
"worst_reference_age_ms", "held_ticks", "braked_ticks", "safety_stops" ([{"stamp_ns",
"violations": [{"joint", "quantity", "value", "limit"}]}]), "guarded"}.

usage: ros2 run ballcup_ros torque [--ros-args ...]   |   python -m ballcup_ros torque
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ballcup_ros.common.params import ParameterError
from ballcup_ros.robot.description import robot_from_file
from ballcup_ros.robot.dynamics import TORQUE_SCHEMA, InverseDynamics, load_torque_config
from ballcup_ros.robot.joint_map import JointStateMapper
from ballcup_ros.robot.safety import PostureJump, ReferenceGuard, SafetyLimits, StateGuard
from ballcup_ros.ros.interfaces import DMP_DONE, DMP_REFERENCE, EFFORT_COMMANDS, JOINT_STATES, TORQUE_HEALTH
from ballcup_ros.ros.logic.stamp_join import StampJoin
from ballcup_ros.ros.logic.tick_health import ANSWERED, BRAKED, HELD, TickHealth
from ballcup_ros.ros.nodes._ros import Throttle, declare_and_validate, float64_field, qos, run, stamp_to_ns

SCHEMA = TORQUE_SCHEMA


class TorqueNode(Node):
    """The ``torque`` node: topics, services and parameters as in the module docstring; the
    lockstep pairing of states and references is :class:`ballcup_ros.ros.logic.stamp_join.StampJoin`."""

    def __init__(self, **node_kwargs):
        super().__init__("torque", **node_kwargs)
        p = declare_and_validate(self, SCHEMA, "torque")
        robot = robot_from_file(p["robot_config"])
        load_torque_config(p, n_joints=robot.n_joints)      # one gain per joint of this robot
        self.ctrl = InverseDynamics(robot, kp=p["kp"], kd=p["kd"])
        self.mode, self.timing = p["mode"], p["timing"]
        self.timeout_ns = int(p["watchdog_timeout"] * 1e9)
        self.mapper = JointStateMapper(self.ctrl.joint_names)
        limits = SafetyLimits.from_urdf(robot.urdf_path, margin=p["position_margin"])
        self.guard = ReferenceGuard(limits)
        self.state_guard = StateGuard(limits)
        self.jump = PostureJump(limits)
        self._jump_ns = -1          # stamp of the last state that jumped (realtime)
        self.stats = dict(commands=0, rejected_states=0, rejected_references=0,
                          clipped=0, no_state_for_reference=0, watchdog_holds=0,
                          guarded=0, safety_stops=0, posture_jumps=0, health_reports=0)
        self.health = TickHealth()
        self._done_pending: list[dict] = []     # /dmp/done records whose last tick is not answered yet
        self.join = StampJoin(depth=50)     # stamp -> (q, qd) and stamp -> reference
        self._ref = None            # (stamp_ns, q, qd, qdd) latest valid reference
        self._hold = None           # posture held by the watchdog
        self._warn = {k: Throttle(1.0) for k in ("state", "reference", "clip", "watchdog", "guard", "stop",
                                                 "jump")}
        self.pub = self.create_publisher(Float64MultiArray, EFFORT_COMMANDS,
                                         qos("state"))
        self._cmd = Float64MultiArray()
        self._cmd_tau = float64_field(self._cmd, "data", self.ctrl.n_joints)   # filled in place
        self.create_subscription(JointState, JOINT_STATES, self._on_state,
                                 qos("state") if p["qos.joint_states"] == "reliable" else qos("sensor"))
        self.create_subscription(JointTrajectory, DMP_REFERENCE, self._on_reference,
                                 qos("state"))
        self.create_subscription(String, DMP_DONE, self._on_done, qos("state"))
        self.health_pub = self.create_publisher(String, TORQUE_HEALTH, qos("state"))
        self.create_service(Trigger, "/torque/status", self._on_status)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f"inverse dynamics ready: mode={self.mode}, timing={self.timing}")

    # -- parameters at run time ---------------------------------------------------
    def _on_set_parameters(self, params):
        for prm in params:
            spec = next((s for s in SCHEMA if s.name == prm.name), None)
            if spec is None or prm.name not in ("mode", "kp", "kd", "watchdog_timeout"):
                return SetParametersResult(successful=False,
                                           reason=f"parameter '{prm.name}' cannot be changed at run time")
            try:
                value = spec.coerce(prm.value)
                if prm.name in ("kp", "kd") and len(value) != self.ctrl.n_joints:
                    raise ParameterError(prm.name, value, f"{self.ctrl.n_joints} gains, one per joint")
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if prm.name == "mode":
                self.mode, self._hold = value, None
                self.get_logger().info(f"mode -> {value}")
            elif prm.name == "watchdog_timeout":
                self.timeout_ns = int(value * 1e9)
            else:
                setattr(self.ctrl, prm.name, np.asarray(value, dtype=float))
        return SetParametersResult(successful=True)

    # -- inputs ---------------------------------------------------------------------
    def _on_state(self, msg):
        # wall ns when the executor hands the state over (the EventsExecutor passes no
        # reception time): a stalled loop shows as a long gap, then a burst
        arrival = time.time_ns()
        try:
            q, qd = self.mapper(msg.name, msg.position, msg.velocity)
        except ValueError as exc:
            self.stats["rejected_states"] += 1
            if self._warn["state"](str(exc)):
                self.get_logger().error(f"/joint_states rejected: {exc} "
                                        f"({self.stats['rejected_states']} rejected so far)")
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if self.mode == "gravity_comp":
            self._publish(self.ctrl.gravity(q))
            self._tick(stamp, arrival, -1, ANSWERED)
            return
        if self.timing == "realtime":
            self._realtime(stamp, arrival, q, qd)
            return
        ref = self.join.add_state(stamp, (q, qd, arrival))   # a reference that came first
        if ref is not None:
            self._answer(ref, (q, qd, arrival))

    def _on_reference(self, msg):
        ref = self._parse_reference(msg)
        if ref is None or ref[0] < self._jump_ns:       # none, or it answers a state from before a jump
            return
        self._ref = ref
        if self.mode != "computed" or self.timing != "lockstep":
            return
        state, dropped = self.join.add_reference(ref[0], ref)
        if state is None:                   # the state may still be on its way
            if dropped:
                self.stats["no_state_for_reference"] += dropped
                if self._warn["reference"]():
                    self.get_logger().error("/dmp/reference without /joint_states of the same stamp")
            return
        self._answer(ref, state)

    def _answer(self, ref, state):
        self._publish(self.ctrl.computed_torque(state[0], state[1], *ref[1:], saturate=False))
        self._tick(ref[0], state[2], 0, ANSWERED)

    # -- health ---------------------------------------------------------------------------
    def _tick(self, stamp: int, arrival: int, age: int, kind: int) -> None:
        self.health.tick(stamp, arrival, time.time_ns(), age, kind)
        if self._done_pending and stamp >= self._done_pending[0]["last_stamp_ns"]:
            self._report_health()

    def _on_done(self, msg):
        try:
            done = json.loads(msg.data)
            first, last = int(done["first_stamp_ns"]), int(done["last_stamp_ns"])
        except (ValueError, KeyError, TypeError):
            return                          # not a motion's end (the dmp node's aborts carry stamps too)
        self._done_pending.append(dict(motion_id=done.get("motion_id"), kind=done.get("kind"),
                                       first_stamp_ns=first, last_stamp_ns=last))
        if self.health.latest_stamp_ns >= last:
            self._report_health()

    def _report_health(self) -> None:
        """Publish /torque/health for every pending motion whose last tick is answered."""
        while self._done_pending and self.health.latest_stamp_ns >= self._done_pending[0]["last_stamp_ns"]:
            done = self._done_pending.pop(0)
            report = dict(done, timing=self.timing,
                          **self.health.movement(done["first_stamp_ns"], done["last_stamp_ns"]))
            self.stats["health_reports"] += 1
            self.health_pub.publish(String(data=json.dumps(report)))

    def _parse_reference(self, msg):
        fault = None
        if len(msg.points) != 1:
            fault = f"expected one trajectory point, got {len(msg.points)}"
        else:
            pt = msg.points[0]
            arrs = [np.asarray(v, dtype=float) for v in (pt.positions, pt.velocities, pt.accelerations)]
            names = list(msg.joint_names)
            if names and names != self.ctrl.joint_names:
                if sorted(names) != sorted(self.ctrl.joint_names):
                    fault = f"unknown joint names {names}"
                else:
                    idx = [names.index(n) for n in self.ctrl.joint_names]
                    arrs = [a[idx] if a.shape == (self.ctrl.n_joints,) else a for a in arrs]
            if fault is None:
                if any(a.shape != (self.ctrl.n_joints,) for a in arrs):
                    fault = f"expected {self.ctrl.n_joints} positions, velocities and accelerations, got {[a.size for a in arrs]}"
                elif not all(math.isfinite(a.sum()) for a in arrs):
                    fault = "non-finite values"
        if fault is not None:
            self.stats["rejected_references"] += 1
            if self._warn["reference"](fault):
                self.get_logger().error(f"/dmp/reference rejected: {fault} "
                                        f"({self.stats['rejected_references']} rejected so far)")
            return None
        q, qd, qdd, changed = self.guard(*arrs)
        if changed is not None:
            self.stats["guarded"] += 1
            self.health.guarded(stamp_to_ns(msg.header.stamp))
            if self._warn["guard"]():
                self.get_logger().warn(f"/dmp/reference beyond the limits: {changed} "
                                       f"({self.stats['guarded']} guarded so far)")
        return (stamp_to_ns(msg.header.stamp), q, qd, qdd)

    # -- realtime: zero-order hold + watchdog --------------------------------------
    def _realtime(self, stamp, arrival, q, qd):
        if self.jump(stamp, q):
            self.stats["posture_jumps"] += 1
            self._jump_ns, self._ref, self._hold = stamp, None, None
            if self._warn["jump"]():
                self.get_logger().warn("the measured posture jumped (a reset?): holding it where it is now")
        tripped = self.state_guard.tripped
        reason = self.state_guard(q, qd)
        if reason is not None:
            # beyond a velocity or position limit: brake (gravity + damping to rest) until
            # the arm is slow and inside its limits again
            if tripped is None:
                self.stats["safety_stops"] += 1
                self.health.safety_stop(stamp, self.state_guard.violations)
                if self._warn["stop"]():
                    self.get_logger().error(f"safety stop: {reason}; braking until the arm is at rest")
            self._hold = None
            self._publish(self.ctrl.gravity(q) - self.ctrl.kd * qd)
            self._tick(stamp, arrival, -1, BRAKED)
            return
        ref = self._ref
        if ref is None or stamp - ref[0] > self.timeout_ns:
            if self._hold is None:
                self._hold = q.copy()
                self.stats["watchdog_holds"] += 1
                if ref is not None and self._warn["watchdog"]():
                    self.get_logger().warn("no fresh /dmp/reference: holding the current posture")
            zero = np.zeros(self.ctrl.n_joints)
            self._publish(self.ctrl.computed_torque(q, qd, self._hold, zero, zero, saturate=False))
            self._tick(stamp, arrival, -1, HELD)
            return
        self._hold = None
        self._publish(self.ctrl.computed_torque(q, qd, *ref[1:], saturate=False))
        self._tick(stamp, arrival, stamp - ref[0], ANSWERED)

    def _publish(self, tau):
        tau, n = self.ctrl.saturate(tau)
        if n:
            self.stats["clipped"] += n
        if not math.isfinite(tau.sum()):          # never reaches the arm
            return
        self._cmd_tau[:] = tau
        self.stats["commands"] += 1
        self.pub.publish(self._cmd)

    def _on_status(self, _request, response):
        response.success = True
        response.message = json.dumps(dict(self.stats, mode=self.mode, timing=self.timing))
        return response


def make_node(**node_kwargs) -> TorqueNode:
    """Create the torque node (rclpy must be initialised)."""
    return TorqueNode(**node_kwargs)


def main(argv=None) -> int:
    return run("torque", __doc__, [make_node], argv)
