"""The one episode loop of the direct path: reset the simulated arm, then at every control tick
observe it, ask a reference source for the joint reference, turn it into torques with the
computed-torque controller and step the physics - until the source says the episode is over.

Every direct route is this loop with another source: a DMP's rollout and its settle time
(:class:`TrajectorySource`, ``DirectRobot``), the SARSA swing-up and catch
(``ballcup_ros.learning.swingup.SwingUpCatch``), a teach-in or planned joint reference played
back (``ballcup_ros.imitation.demonstration.track_direct``). Over ROS the same sources run in the
episode clients, fed from topics.

A source has ``begin(q0)`` (the measured start posture, rad) and ``tick(observation)``, which
returns ``(q, qd, qdd)`` (each (n_joints,), rad, rad/s, rad/s^2) or None when the episode is
over; optionally ``final_reference()``, the posture recorded as the last row's reference (else
the last one answered), ``info()``, facts for the record, and ``n_ticks``, the most ticks. A source whose ``wants_observation`` is False is ticked with
None (it plays a fixed trajectory), which keeps that loop lean.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ballcup_ros.task.episode_record import EpisodeRecord
from ballcup_ros.task.reward import quaternion_z_axis

__all__ = ["Observation", "TrajectorySource", "run_episode", "observe", "axis_of_quaternion"]


@dataclass
class Observation:
    """What a reference source reads at one tick (the runner fills it from the sim, the episode
    clients from topics).

    Attributes
    ----------
    q, qd : ndarray, (n_joints,)
        Measured joint positions (rad) and velocities (rad/s).
    ball_pos, cup_pos : ndarray, (3,)
        Ball centre and rim centre (m, world).
    cup_axis : ndarray, (3,)
        Unit vector out of the cup's opening, from the cup's orientation quaternion (as
        ``/cup/pose`` carries it), so both transports see the same bits.
    """

    q: np.ndarray
    qd: np.ndarray
    ball_pos: np.ndarray
    cup_pos: np.ndarray
    cup_axis: np.ndarray


def axis_of_quaternion(quat_wxyz: np.ndarray) -> np.ndarray:
    """The z axis (3,) of the rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat_wxyz
    return quaternion_z_axis(np.array([[x, y, z, w]]))[0]


def observe(sim) -> Observation:
    """The observation of a BallCupSim now, as the topics would carry it."""
    return Observation(q=sim.q, qd=sim.qd, ball_pos=sim.ball_pos, cup_pos=sim.cup_pos,
                       cup_axis=axis_of_quaternion(sim.cup_quaternion))


class TrajectorySource:
    """A sampled joint trajectory, then ``settle_ticks`` of holding its last posture.

    Parameters
    ----------
    q, qd, qdd : ndarray, (m, n_joints)
        rad, rad/s, rad/s^2, one row per control tick.
    settle_ticks : int
        Ticks of holding ``q[-1]`` at rest after the trajectory.
    final : ndarray, (n_joints,), optional
        The reference recorded on the episode's last row (default the held posture).
    """

    wants_observation = False

    def __init__(self, q, qd, qdd, settle_ticks: int = 0, final=None):
        self.q, self.qd, self.qdd = q, qd, qdd
        self.n_move = len(q)
        self.n_ticks = self.n_move + int(settle_ticks)
        self.hold = q[-1]
        self._zero = np.zeros(q.shape[1])
        self._final = self.hold if final is None else final
        self.k = 0

    def begin(self, q0) -> None:
        self.k = 0

    def tick(self, _observation=None):
        k = self.k
        if k >= self.n_ticks:
            return None
        self.k = k + 1
        if k < self.n_move:
            return self.q[k], self.qd[k], self.qdd[k]
        return self.hold, self._zero, self._zero

    def final_reference(self) -> np.ndarray:
        return self._final

    def info(self) -> dict:
        return {}


def run_episode(sim, controller, source, *, q0=None, max_ticks: Optional[int] = None,
                on_torque: Optional[Callable[[np.ndarray], None]] = None) -> EpisodeRecord:
    """Run one episode of ``source`` on ``sim`` through ``controller``.

    Parameters
    ----------
    sim : BallCupSim
        Reset to ``q0`` (default its start posture) first.
    controller : InverseDynamics
        ``computed_torque`` turns each reference into torques, saturated at the effort limits.
    source : reference source
        See the module docstring.
    q0 : array_like, (n_joints,), optional
    max_ticks : int, optional
        Most control ticks (default the source's ``n_ticks``); the episode ends earlier when the
        source returns None.
    on_torque : callable, optional
        Called with each tick's torques (n_joints,) N m before saturation.

    Returns
    -------
    EpisodeRecord
        One row per observation: the reset state first, the state the episode ended on last.
    """
    max_ticks = source.n_ticks if max_ticks is None else int(max_ticks)
    sim.reset(q0)
    rec = _alloc(max_ticks + 1, sim.n_joints)
    sim.write_observation(rec, 0)
    source.begin(rec["q"][0])
    observes = getattr(source, "wants_observation", True)
    q, qd, q_ref = rec["q"], rec["qd"], rec["q_ref"]
    n = 0
    while n < max_ticks:
        obs = (Observation(q=q[n], qd=qd[n], ball_pos=rec["ball_pos"][n], cup_pos=rec["cup_pos"][n],
                           cup_axis=axis_of_quaternion(sim.cup_quaternion)) if observes else None)
        ref = source.tick(obs)
        if ref is None:
            break
        q_ref[n] = ref[0]
        # the state just stored is sim.q, sim.qd: reuse it rather than read it again
        if on_torque is None:
            tau = controller.computed_torque(q[n], qd[n], *ref, check=False)
        else:
            tau = controller.computed_torque(q[n], qd[n], *ref, saturate=False, check=False)
            on_torque(tau)
            tau = controller.saturate(tau)[0]
        sim.step(tau)
        n += 1
        sim.write_observation(rec, n)
    final = getattr(source, "final_reference", None)
    q_ref[n] = final() if final is not None else (q_ref[n - 1] if n else q[0])
    info = getattr(source, "info", None)
    out = {k: v[:n + 1] for k, v in rec.items()}
    return EpisodeRecord(t=np.arange(n + 1) * sim.dt, **out,
                         info={"transport": "direct", "episode_params": dict(sim.episode_params),
                               **(info() if info is not None else {})})


def _alloc(n: int, n_joints: int) -> dict[str, np.ndarray]:
    return {"q": np.empty((n, n_joints)), "qd": np.empty((n, n_joints)),
            "effort": np.empty((n, n_joints)), "q_ref": np.empty((n, n_joints)),
            "ball_pos": np.empty((n, 3)), "cup_pos": np.empty((n, 3)), "cup_axis": np.empty((n, 3))}
