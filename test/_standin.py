"""A different robot behind the same topics: Pinocchio forward dynamics of the arm alone
(no MuJoCo, no string), with a made-up ball pose 0.4 m below the cup. Written for the
swappability test: it offers what the `sim` node offers, nothing more."""
from __future__ import annotations

import json

import numpy as np
import pinocchio as pin


def make_standin(**node_kwargs):
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from ballcup_ros.robot.dynamics import InverseDynamics
    from ballcup_ros.ros.nodes._ros import ns_to_stamp, qos
    from ballcup_ros.sim.config import load_sim_config

    class StandIn(Node):
        def __init__(self):
            super().__init__("sim", **node_kwargs)
            cfg = load_sim_config()
            idyn = InverseDynamics()
            self.names = list(idyn.joint_names)
            self.q0 = np.array(cfg["start_posture"])
            self.model, self.data = idyn.model, idyn.model.createData()
            self.damping = idyn.damping
            self.anchor = idyn._anchor_frame
            self.rim = self.model.addFrame(pin.Frame(
                "rim", self.model.frames[self.anchor].parentJoint,
                self.model.frames[self.anchor].placement * pin.SE3(np.eye(3), np.array([0, 0, 0.1])),
                pin.FrameType.OP_FRAME))
            self.data = self.model.createData()
            self.limit = idyn.torque_limits
            self.steps, self.t_ns, self.commands = 0, 0, 0
            self.q, self.qd = self.q0.copy(), np.zeros(7)
            self.js_pub = self.create_publisher(JointState, "/joint_states", qos("stream"))
            self.ball_pub = self.create_publisher(PoseStamped, "/ball/pose", qos("stream"))
            self.cup_pub = self.create_publisher(PoseStamped, "/cup/pose", qos("stream"))
            self.clock_pub = self.create_publisher(Clock, "/clock", qos("state"))
            self.create_subscription(Float64MultiArray, "/effort_controller/commands", self.on_cmd, qos("state"))
            self.create_service(Trigger, "/sim/reset", self.on_reset)
            self.create_service(Trigger, "/sim/status", self.on_status)
            self.publish()

        def on_cmd(self, msg):
            tau = np.clip(np.asarray(msg.data, float), -self.limit, self.limit)
            self.commands += 1
            for _ in range(2):                       # 2 x 1 ms, semi-implicit Euler
                qdd = pin.aba(self.model, self.data, self.q, self.qd, tau - self.damping * self.qd)
                self.qd = self.qd + 1e-3 * qdd
                self.q = self.q + 1e-3 * self.qd
            self.steps += 1
            self.t_ns += 2_000_000
            self.publish()

        def on_reset(self, _req, res):
            self.t_ns += 2_000_000
            self.q, self.qd = self.q0.copy(), np.zeros(7)
            self.publish()
            res.success, res.message = True, json.dumps({"episode_start_ns": self.t_ns})
            return res

        def on_status(self, _req, res):
            res.success = True
            res.message = json.dumps({"steps": self.steps, "commands": self.commands})
            return res

        def publish(self):
            stamp = ns_to_stamp(self.t_ns)
            pin.framesForwardKinematics(self.model, self.data, self.q)
            rim = self.data.oMf[self.rim]
            anchor = self.data.oMf[self.anchor].translation
            for pub, pos, rot in ((self.ball_pub, anchor - [0, 0, 0.4], np.eye(3)),
                                  (self.cup_pub, rim.translation, rim.rotation)):
                msg = PoseStamped()
                msg.header.stamp, msg.header.frame_id = stamp, "world"
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pos)
                quat = pin.Quaternion(rot)
                o = msg.pose.orientation
                o.x, o.y, o.z, o.w = quat.x, quat.y, quat.z, quat.w
                pub.publish(msg)
            self.clock_pub.publish(Clock(clock=stamp))
            js = JointState(name=self.names, position=self.q.tolist(), velocity=self.qd.tolist(),
                            effort=[0.0] * 7)
            js.header.stamp = stamp
            self.js_pub.publish(js)

    return StandIn()
