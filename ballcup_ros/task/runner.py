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
the last one answered), ``info()``, facts for the record (``{name: {...}}``; with
``reports_saturations`` True the loop adds the ticks whose torques passed an effort limit to
them as ``torque_saturations``), and ``n_ticks``, the most ticks. A source whose ``wants_observation`` is False is ticked with
None (it plays a fixed trajectory), which keeps that loop lean.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from ballcup_ros.task.episode_record import EpisodeRecord
from ballcup_ros.task.reward import quaternion_z_axis

__all__ = ["Observation", "TrajectorySource", "EpisodeStepper", "run_episode", "observe", "axis_of_quaternion"]


class Observation:
    """What a reference source reads at one tick (the runner fills it from the sim, the episode
    clients from topics).

    Attributes
    ----------
    q, qd : ndarray, (n_joints,)
        Measured joint positions (rad) and velocities (rad/s).
    ball_pos, cup_pos : ndarray, (3,)
        Ball centre and rim centre (m, world); ``cup_pos`` None (and no orientation) for a
        source that takes the cup from the joints (the catch).
    cup_axis : ndarray, (3,)
        Unit vector out of the cup's opening, from the cup's orientation quaternion (as
        ``/cup/pose`` carries it), so both transports see the same bits. Given, or computed
        from ``cup_quaternion`` (w, x, y, z, or a callable giving it) when first read: most
        sources never read it, and at every tick it cost as much as the rest of the observation.
    ball_time, cup_time : float or None
        s since the movement's start at which the ball and cup samples were *captured* (motion
        capture's stamps: a late or held-over sample keeps its own), on the joint states' time
        line; None: at this tick. Both transports compute them as ``ns * 1e-9`` of integer ns.
    """

    __slots__ = ("q", "qd", "ball_pos", "cup_pos", "_cup_axis", "_cup_quaternion", "ball_time", "cup_time")

    def __init__(self, q: np.ndarray, qd: np.ndarray, ball_pos: np.ndarray, cup_pos: np.ndarray,
                 cup_axis: Optional[np.ndarray] = None, *, cup_quaternion: Optional[np.ndarray] = None,
                 ball_time: Optional[float] = None, cup_time: Optional[float] = None):
        if (cup_axis is None) == (cup_quaternion is None) and cup_pos is not None:
            raise ValueError("Observation: give exactly one of cup_axis and cup_quaternion")
        self.q, self.qd, self.ball_pos, self.cup_pos = q, qd, ball_pos, cup_pos
        self._cup_axis = cup_axis
        self._cup_quaternion = cup_quaternion
        self.ball_time, self.cup_time = ball_time, cup_time

    @property
    def cup_axis(self) -> np.ndarray:
        if self._cup_axis is None:
            self._cup_axis = axis_of_quaternion(self.cup_quaternion)
        return self._cup_axis

    @property
    def cup_quaternion(self) -> Optional[np.ndarray]:
        """The cup's orientation (w, x, y, z) as given (or from the callable given, at first
        read: the direct loop's, valid until the simulator steps), None when only its axis was."""
        if callable(self._cup_quaternion):
            self._cup_quaternion = self._cup_quaternion()
        return self._cup_quaternion

    def __repr__(self) -> str:
        return (f"Observation(q={self.q!r}, qd={self.qd!r}, ball_pos={self.ball_pos!r}, "
                f"cup_pos={self.cup_pos!r}, cup_axis={self.cup_axis!r}, ball_time={self.ball_time!r}, "
                f"cup_time={self.cup_time!r})")


def axis_of_quaternion(quat_wxyz: np.ndarray) -> np.ndarray:
    """The z axis (3,) of the rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat_wxyz
    return quaternion_z_axis(np.array([[x, y, z, w]]))[0]


def observe(sim) -> Observation:
    """The observation of a BallCupSim now, as the topics would carry it."""
    return Observation(q=sim.q, qd=sim.qd, ball_pos=sim.ball_pos, cup_pos=sim.cup_pos,
                       cup_quaternion=sim.cup_quaternion)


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


class EpisodeStepper:
    """The episode loop's body, one control tick per :meth:`step`: what :func:`run_episode`
    drives from a reference source, and what a step-based environment (``ballcup_ros.gym``)
    drives from an agent. Rows are preallocated for ``max_ticks`` ticks.

    Parameters
    ----------
    sim : BallCupSim
    controller : InverseDynamics
        ``computed_torque`` turns each reference into torques, saturated at the effort limits.
    max_ticks : int
        Most control ticks of an episode (>= 0).
    on_torque : callable, optional
        Called with each tick's torques (n_joints,) N m before saturation.
    """

    def __init__(self, sim, controller, max_ticks: int, on_torque: Optional[Callable[[np.ndarray], None]] = None):
        if int(max_ticks) < 0:
            raise ValueError(f"max_ticks must be >= 0, got {max_ticks!r}")
        self.sim, self.controller, self.max_ticks = sim, controller, int(max_ticks)
        self.on_torque = on_torque
        self._dt_ns = int(round(sim.dt * 1e9))
        self.saturated_ticks = 0        # ticks whose computed torques passed an effort limit
        self.n = 0
        self.rec: dict[str, np.ndarray] = {}

    def reset(self, q0=None) -> np.ndarray:
        """Reset the sim to ``q0`` (default its start posture) and record row 0; returns the
        measured start posture (n_joints,) rad."""
        self.sim.reset(q0)
        self.saturated_ticks = 0
        self.rec = _alloc(self.max_ticks + 1, self.sim.n_joints)
        self.sim.write_observation(self.rec, 0)
        self.n = 0
        return self.rec["q"][0]

    @property
    def done(self) -> bool:
        """All ``max_ticks`` ticks have run."""
        return self.n >= self.max_ticks

    def observation(self) -> Observation:
        """The latest row as a reference source reads it (views into the record: copy to keep),
        with the poses' capture times (s since the reset)."""
        rec, n = self.rec, self.n
        captured = self.sim.measured_pose_step * self._dt_ns * 1e-9
        # the quaternion when a source first reads it (this tick, before the step)
        return Observation(q=rec["q"][n], qd=rec["qd"][n], ball_pos=rec["ball_pos"][n],
                           cup_pos=rec["cup_pos"][n], cup_quaternion=self._cup_quaternion,
                           ball_time=captured, cup_time=captured)

    def _cup_quaternion(self) -> np.ndarray:
        return self.sim.cup_quaternion

    def step(self, q, qd, qdd) -> None:
        """One control tick towards the reference ``(q, qd, qdd)`` (each (n_joints,), rad,
        rad/s, rad/s^2): computed torque from the latest row, physics step, next row recorded."""
        rec, n = self.rec, self.n
        if n >= self.max_ticks:
            raise RuntimeError(f"the episode has run its {self.max_ticks} ticks")
        rec["q_ref"][n] = q
        # the state just stored is sim.q, sim.qd: reuse it rather than read it again
        tau = self.controller.computed_torque(rec["q"][n], rec["qd"][n], q, qd, qdd, saturate=False, check=False)
        if self.on_torque is not None:
            self.on_torque(tau)
        tau, clipped = self.controller.saturate(tau)
        if clipped:
            self.saturated_ticks += 1
        self.sim.step(tau)
        self.n = n + 1
        self.sim.write_observation(rec, n + 1)

    def step_torque(self, tau) -> None:
        """One control tick with joint torques ``tau`` (n_joints,) N m, saturated at the effort
        limits (no reference: the row's reference is the measured posture)."""
        rec, n = self.rec, self.n
        if n >= self.max_ticks:
            raise RuntimeError(f"the episode has run its {self.max_ticks} ticks")
        rec["q_ref"][n] = rec["q"][n]
        self.sim.step(self.controller.saturate(np.asarray(tau, dtype=float))[0])
        self.n = n + 1
        self.sim.write_observation(rec, n + 1)

    def record(self, final_reference=None, info: Optional[dict] = None) -> EpisodeRecord:
        """The rows so far as an EpisodeRecord; the last row's reference is ``final_reference``
        (default the last one stepped to, or the start posture)."""
        rec, n = self.rec, self.n
        q_ref = rec["q_ref"]
        q_ref[n] = final_reference if final_reference is not None else (q_ref[n - 1] if n else rec["q"][0])
        out = {k: v[:n + 1] for k, v in rec.items()}
        return EpisodeRecord(t=np.arange(n + 1) * self.sim.dt, **out,
                             info={"transport": "direct", "episode_params": dict(self.sim.episode_params),
                                   **(info or {})})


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
    stepper = EpisodeStepper(sim, controller, source.n_ticks if max_ticks is None else int(max_ticks),
                             on_torque=on_torque)
    source.begin(stepper.reset(q0))
    observes = getattr(source, "wants_observation", True)
    while not stepper.done:
        ref = source.tick(stepper.observation() if observes else None)
        if ref is None:
            break
        stepper.step(*ref)
    final = getattr(source, "final_reference", None)
    info = getattr(source, "info", None)
    info = info() if info is not None else None
    if getattr(source, "reports_saturations", False):     # in the source's own facts (the catch's)
        next(iter(info.values()))["torque_saturations"] = stepper.saturated_ticks
    return stepper.record(final() if final is not None else None, info)


def _alloc(n: int, n_joints: int) -> dict[str, np.ndarray]:
    return {"q": np.empty((n, n_joints)), "qd": np.empty((n, n_joints)),
            "effort": np.empty((n, n_joints)), "q_ref": np.empty((n, n_joints)),
            "ball_pos": np.empty((n, 3)), "cup_pos": np.empty((n, 3)), "cup_axis": np.empty((n, 3))}
