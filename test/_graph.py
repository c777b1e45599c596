"""Test helpers: the control graph composed in the test process, DMP files for tests."""
from __future__ import annotations

import numpy as np
import pytest

from ballcup_ros.motion.dmp import DMP
from ballcup_ros.sim.config import load_sim_config
from ballcup_ros.robot.description import robot_description


def swing_dmp(amplitude=None, duration=3.0, n_basis=31) -> DMP:
    """A smooth swing out and back from the start posture, fitted as a DMP."""
    q0 = np.array(load_sim_config()["start_posture"])
    amp = np.array([0.3, 0.2, 0.3, -0.4, 0.3, 0.3, 0.4]) if amplitude is None else np.asarray(amplitude)
    t = np.arange(0, duration + 1e-9, 0.002)
    s = (1 - np.cos(2 * np.pi * t / duration)) / 2 * np.sin(np.pi * t / duration)
    q = q0 + s[:, None] * amp
    return DMP(7, n_basis, duration, 0.002).fit(t, q)


#: s of the swing the graph tests run (``dmp_file``): what they check does not need the shipped
#: 4 s movement, and each episode over topics is a quarter shorter
SWING_S = 2.0
#: ticks of one episode of it: the movement, the dmp node's 1 s settle time, the state it ends on
SWING_TICKS = int(round((SWING_S + 1.0) / 0.002)) + 1


@pytest.fixture(scope="module")
def dmp_file(tmp_path_factory):
    """The swing DMP (``SWING_S``) saved to a file (for ``-p dmp_file:=...``), once per test module."""
    path = tmp_path_factory.mktemp("dmp") / "swing.yaml"
    swing_dmp(duration=SWING_S).save(path)
    return path


class ComposedGraph:
    """sim + torque + dmp (or other factories) and a RosRobot client in one rclpy context.

    On ``domain_id``, or else on a domain claimed for this graph alone (released by
    :meth:`close`): a graph kept for a module would otherwise serve its latched topics (weights,
    expected perception) to the processes that module's other tests start on the session's domain."""

    def __init__(self, ros_args=(), factories=None, n_basis=31, domain_id=None):
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        from ballcup_ros.ros.nodes import control_graph
        from ballcup_ros.ros.clients.dmp_episode_client import RosRobot

        from ballcup_ros.ros.dds import claim_domain_id

        self.rclpy = rclpy
        self._own_domain = None
        if domain_id is None:
            domain_id = self._own_domain = claim_domain_id(exclude=_session_domain())
        self.domain_id = domain_id
        self.ctx = Context()
        rclpy.init(args=["test", "--ros-args", *ros_args], context=self.ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        factories = control_graph.factories() if factories is None else factories
        self.nodes = [make(context=self.ctx) for make in factories]
        self.client = rclpy.create_node("episode_client", context=self.ctx)
        self.executor = EventsExecutor(context=self.ctx)
        for node in [*self.nodes, self.client]:
            self.executor.add_node(node)
        names = robot_description().joint_names
        self.robot = RosRobot(self.client, self.executor, names, n_basis)
        self._clients = {}

    def status(self, service: str) -> dict:
        """JSON counters of a Trigger status service (e.g. /sim/status)."""
        import json

        from std_srvs.srv import Trigger
        client = self._clients.get(service) or self.client.create_client(Trigger, service)
        self._clients[service] = client
        return json.loads(self.robot.call(client).message)

    def node(self, name):
        return next(n for n in self.nodes if n.get_name() == name)

    def spin(self, seconds):
        import time
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        for node in [*self.nodes, self.client]:
            node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        self.rclpy.try_shutdown(context=self.ctx)
        if self._own_domain is not None:
            from ballcup_ros.ros.dds import release_domain_id
            release_domain_id(self._own_domain)
            self._own_domain = None


def _session_domain() -> tuple[int, ...]:
    """The session's domain id (to be left to the session's processes), as an exclude list."""
    import os
    value = os.environ.get("ROS_DOMAIN_ID", "")
    return (int(value),) if value.isdigit() else ()


@pytest.fixture(scope="module")
def graph(dmp_file):
    """The control graph composed in the test process, on the swing DMP, once per test module."""
    g = ComposedGraph(["-p", f"dmp:dmp_file:={dmp_file}"])
    g.robot.wait_for_robot(15)
    yield g
    g.close()
