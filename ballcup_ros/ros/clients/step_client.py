"""RosStepper - the episode loop's body over ROS 2 topics, one control tick per call: the
transport twin of :class:`ballcup_ros.task.runner.EpisodeStepper`, for the step-based
Gymnasium environment on the lockstep simulated graph (``ballcup_ros.ros.gym_env``).

Each :meth:`RosStepper.step` answers the latest ``/joint_states`` (joined with the ``/ball/pose``
and ``/cup/pose`` of the same stamp) with one ``/dmp/reference`` of that stamp - the lockstep
protocol the ``dmp`` node and the SARSA client follow - and waits for the state of the next
stamp, which the ``torque`` node's command produced. The rows it records are the ones
:class:`~ballcup_ros.task.runner.EpisodeStepper` records (the cup's axis from ``/cup/pose``'s
quaternion, as every ROS episode record has it).

Uses /joint_states, /ball/pose, /cup/pose (subscribed, reliable), /dmp/reference (published,
QoS stream), /sim/reset (through :class:`~ballcup_ros.ros.clients.dmp_episode_client.RosRobot`).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ballcup_ros.robot.joint_map import JointStateMapper
from ballcup_ros.ros.clients.dmp_episode_client import RosRobot
from ballcup_ros.ros.clients.lockstep_io import SENSOR_TOPICS, ReferencePublisher, SameStampSensors, cup_axis
from ballcup_ros.ros.nodes._ros import stamp_to_ns
from ballcup_ros.task.episode_record import EpisodeRecord
from ballcup_ros.task.runner import _alloc

__all__ = ["RosStepper"]


class RosStepper:
    """One control tick per :meth:`step` on a lockstep graph (see the module docstring).

    Parameters
    ----------
    node, executor :
        The rclpy node to attach to and the executor that contains it.
    joint_names : list of str
    dt : float
        Control period (s).
    max_ticks : int
        Most control ticks of an episode.
    timeout : float
        s to wait for each next state.
    """

    def __init__(self, node, executor, joint_names, dt: float, max_ticks: int, timeout: float = 10.0):
        self.robot = RosRobot(node, executor, joint_names, n_basis=1, dt=dt,
                              qos_choice={t: "reliable" for t in SENSOR_TOPICS})
        self.joint_names, self.dt, self.max_ticks = list(joint_names), float(dt), int(max_ticks)
        self.dt_ns = int(round(dt * 1e9))
        self.timeout = float(timeout)
        self._mapper = JointStateMapper(self.joint_names)
        self.sensors = SameStampSensors(node, keep=100)
        self.references = ReferencePublisher(node, self.joint_names)
        self.n, self.rec = 0, {}
        self._stamp: Optional[int] = None
        self.start_ns: Optional[int] = None

    def wait_for_robot(self, timeout: float = 10.0) -> None:
        """Wait for the robot's first joint states."""
        self.robot.wait_for_robot(timeout)

    def _wait_for(self, stamp: int) -> dict:
        self.robot.spin_until(lambda: self.sensors.complete(stamp), self.timeout,
                              f"the state of stamp {stamp} ns (joint states, ball and cup poses)")
        return self.sensors.pop(stamp)

    def _write(self, entry: dict, i: int) -> None:
        js, ball, cup = entry["js"], entry["ball"].pose, entry["cup"].pose
        q, qd = self._mapper(js.name, js.position, js.velocity)
        rec = self.rec
        rec["q"][i], rec["qd"][i] = q, qd
        effort = np.asarray(js.effort, dtype=float)
        rec["effort"][i] = effort[self._mapper._index] if effort.size == len(js.name) else np.nan
        rec["ball_pos"][i] = (ball.position.x, ball.position.y, ball.position.z)
        rec["cup_pos"][i] = (cup.position.x, cup.position.y, cup.position.z)
        rec["cup_axis"][i] = cup_axis(cup)
        self._stamp = stamp_to_ns(js.header.stamp)

    # -- EpisodeStepper's interface ------------------------------------------------------------
    def reset(self, q0=None) -> np.ndarray:
        """``/sim/reset`` and the first state (``q0`` must be None: the sim's start posture)."""
        if q0 is not None:
            raise ValueError("q0: the simulated graph resets to its configured start posture")
        info = self.robot.reset()
        start = info.get("episode_start_ns", self.robot.latest_js_ns)
        self.sensors.drop_before(start)
        self.rec = _alloc(self.max_ticks + 1, len(self.joint_names))
        self.n, self.start_ns = 0, start
        self._write(self._wait_for(start), 0)
        return self.rec["q"][0]

    @property
    def done(self) -> bool:
        return self.n >= self.max_ticks

    def step(self, q, qd, qdd) -> None:
        """Publish the reference for the latest state and record the state it produces."""
        n = self.n
        if n >= self.max_ticks:
            raise RuntimeError(f"the episode has run its {self.max_ticks} ticks")
        self.rec["q_ref"][n] = q
        self.references.publish(self._stamp, self.start_ns, q, qd, qdd)
        entry = self._wait_for(self._stamp + self.dt_ns)
        self.n = n + 1
        self._write(entry, n + 1)

    def step_torque(self, tau) -> None:
        raise NotImplementedError("torque control is not offered over ROS (the torque node computes them)")

    def record(self, final_reference=None, info: Optional[dict] = None) -> EpisodeRecord:
        rec, n = self.rec, self.n
        rec["q_ref"][n] = final_reference if final_reference is not None else (rec["q_ref"][n - 1] if n else rec["q"][0])
        out = {k: v[:n + 1] for k, v in rec.items()}
        return EpisodeRecord(t=np.arange(n + 1) * self.dt, **out,
                             info={"transport": "ros", "first_stamp_ns": self.start_ns, **(info or {})})
