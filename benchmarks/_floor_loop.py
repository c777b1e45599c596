"""What rclpy allows: the lockstep 3-hop loop with the least Python around it.

Three nodes in one process on one EventsExecutor, the graph's message types, every message
object made once and filled in place (arrays through a numpy view of the message's own
``array.array``):

* "state"     publishes a JointState, a ball and a cup PoseStamped;
* "reference" takes the JointState and publishes a one-point JointTrajectory;
* "command"   takes the reference (and keeps the latest JointState) and publishes a
  Float64MultiArray, on which "state" steps and publishes the next state.

With ``work=True`` the hops do the project's work - the physics steps (``BallCupSim.step``),
the reference is the DMP's precomputed rollout, the torques come from
``InverseDynamics.computed_torque`` - so the difference to the learner's path is glue alone.
Nothing is checked, mapped, guarded or recorded: a floor, not a robot.
"""
from __future__ import annotations

import time

import numpy as np


class FloorLoop:
    """The loop on its own rclpy context and domain; :meth:`run` times one episode."""

    def __init__(self, domain_id: int, dmp, work: bool):
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        from ballcup_ros.robot.dynamics import InverseDynamics
        from ballcup_ros.sim.simulator import BallCupSim
        from ballcup_ros.ros.nodes._ros import float64_field, qos

        self.rclpy, self.ctx = rclpy, Context()
        rclpy.init(args=["floor"], context=self.ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.executor = EventsExecutor(context=self.ctx)
        mk = [rclpy.create_node(f"{n}_{domain_id}", context=self.ctx) for n in ("floor_state", "floor_ref", "floor_cmd")]
        self.nodes = mk
        for node in mk:
            self.executor.add_node(node)
        self.work = work
        self.sim = BallCupSim() if work else None
        self.ctrl = InverseDynamics() if work else None
        _, self.q_ref, self.qd_ref, self.qdd_ref = dmp.rollout()
        n, stream = 7, qos("stream")

        js, ball, cup = JointState(name=[f"j{i}" for i in range(n)]), PoseStamped(), PoseStamped()
        self.js_q, self.js_qd, self.js_e = float64_field(js, "position", n), float64_field(js, "velocity", n), float64_field(js, "effort", n)
        traj = JointTrajectory(joint_names=list(js.name), points=[JointTrajectoryPoint()])
        pt = traj.points[0]
        self.r_q, self.r_qd, self.r_qdd = float64_field(pt, "positions", n), float64_field(pt, "velocities", n), float64_field(pt, "accelerations", n)
        cmd = Float64MultiArray()
        self.c = float64_field(cmd, "data", n)
        self.msgs = js, ball, cup, traj, cmd
        s, r, c = mk
        self.js_pub = s.create_publisher(JointState, "/floor/joint_states", stream)
        self.ball_pub = s.create_publisher(PoseStamped, "/floor/ball", stream)
        self.cup_pub = s.create_publisher(PoseStamped, "/floor/cup", stream)
        self.ref_pub = r.create_publisher(JointTrajectory, "/floor/reference", stream)
        self.cmd_pub = c.create_publisher(Float64MultiArray, "/floor/commands", stream)
        s.create_subscription(Float64MultiArray, "/floor/commands", self._on_command, stream)
        r.create_subscription(JointState, "/floor/joint_states", self._on_state_ref, stream)
        c.create_subscription(JointState, "/floor/joint_states", self._on_state_cmd, stream)
        c.create_subscription(JointTrajectory, "/floor/reference", self._on_reference, stream)
        self.state = None
        self.tick = self.n_steps = 0
        deadline = time.monotonic() + 10
        while (self.cmd_pub.get_subscription_count() == 0 or self.js_pub.get_subscription_count() < 2
               or self.ref_pub.get_subscription_count() == 0) and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    # the three hops
    def _publish_state(self):
        js, ball, cup = self.msgs[:3]
        stamp = js.header.stamp
        stamp.sec, stamp.nanosec = divmod(self.tick * 2_000_000, 1_000_000_000)
        ball.header.stamp = cup.header.stamp = stamp
        if self.work:
            sim = self.sim
            self.js_q[:], self.js_qd[:], self.js_e[:] = sim.q, sim.qd, sim.effort
            b, p = sim.measured_ball_pos, ball.pose.position
            p.x, p.y, p.z = float(b[0]), float(b[1]), float(b[2])
            b, p = sim.measured_cup_pos, cup.pose.position
            p.x, p.y, p.z = float(b[0]), float(b[1]), float(b[2])
        self.ball_pub.publish(ball)
        self.cup_pub.publish(cup)
        self.js_pub.publish(js)

    def _on_state_ref(self, js):
        k = min(self.tick, len(self.q_ref) - 1)
        self.r_q[:], self.r_qd[:], self.r_qdd[:] = self.q_ref[k], self.qd_ref[k], self.qdd_ref[k]
        self.ref_pub.publish(self.msgs[3])

    def _on_state_cmd(self, js):
        self.state = js

    def _on_reference(self, traj):
        if self.work:
            js, pt = self.state, traj.points[0]
            tau = self.ctrl.computed_torque(np.frombuffer(js.position), np.frombuffer(js.velocity),
                                            np.frombuffer(pt.positions), np.frombuffer(pt.velocities),
                                            np.frombuffer(pt.accelerations))
            self.c[:] = tau
        self.cmd_pub.publish(self.msgs[4])

    def _on_command(self, cmd):
        if self.work:
            self.sim.step(np.frombuffer(cmd.data))
        self.tick += 1
        if self.tick < self.n_steps:
            self._publish_state()
        else:
            self.done.set_result(True)

    def run(self, n_steps: int) -> int:
        """One episode of ``n_steps`` control steps; returns the steps run."""
        from rclpy.task import Future
        if self.work:
            self.sim.reset()
        self.tick, self.n_steps, self.done = 0, n_steps, Future()
        self._publish_state()
        self.executor.spin_until_future_complete(self.done, timeout_sec=60)
        if not self.done.done():
            raise RuntimeError(f"floor loop stalled at step {self.tick} of {n_steps}")
        return n_steps

    def close(self) -> None:
        for node in self.nodes:
            node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        self.rclpy.try_shutdown(context=self.ctx)
