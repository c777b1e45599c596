"""The value-function route (Nemec et al. 2010): a SARSA swing-up and an analytic catch (no ROS).

The task is split in two phases, decided from what the robot observes every control tick
(joint states, ball and cup positions - what ``/joint_states``, ``/ball/pose`` and
``/cup/pose`` carry):

1. **Swing-up, learned.** Every ``decision_period`` the state - the cup's position ``x`` and
   velocity ``xd`` along one world direction, the ball's angle ``phi`` from the cup's
   downward axis in the plane of that direction and its rate ``phid`` - is discretised
   (:class:`~ballcup_ros.learning.sarsa.Discretiser`) and SARSA(lambda)
   (:class:`~ballcup_ros.learning.sarsa.SarsaAgent`) picks one of five cup accelerations. Between
   decisions the action is held; every tick the Cartesian acceleration is turned into a joint
   reference by differential IK (:class:`~ballcup_ros.robot.kinematics.CupReference`).
2. **Catch, fixed.** As soon as the string is slack and the ball's ballistic apex is above the
   rim (the hand-off), the ball's flight is predicted as a point mass
   (:mod:`ballcup_ros.task.ballistic`) and the cup is moved, in the horizontal plane, to where the
   ball comes down through the rim's plane, arriving there when it does, with the ball's
   horizontal velocity (re-planned every tick as a cubic with that end state).

:class:`SwingUpCatch` is the one episode implementation: ``tick(observation)`` returns the
joint reference ``(q, qd, qdd)`` for this tick or None when the episode is over. Two
transports drive it: :func:`run_direct` (BallCupSim + InverseDynamics in one loop) and the
``sarsa_learner`` node (over the ``sim`` and ``torque`` nodes' topics). Episodes are scored
with :func:`ballcup_ros.task.episode.evaluate` (rim reward, ball in the cup the last 0.5 s), like
PoWER's. :func:`learn_sarsa` runs the learning on the direct path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional

import numpy as np

from ballcup_ros.common import resources
from ballcup_ros.common.params import (
    Param, ParameterError, in_range, json_object, load_parameter_file, non_negative, one_of, positive,
    validate)
from ballcup_ros.learning.loop import learn
from ballcup_ros.learning.policy_search import Optimizer, register_optimizer
from ballcup_ros.learning.sarsa import Discretiser, SarsaAgent
from ballcup_ros.robot.kinematics import CupKinematics, CupReference
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.task import ballistic
from ballcup_ros.task.catch.handoff import HandOff
from ballcup_ros.task.metrics import CatchIndices
from ballcup_ros.task.reward import score_episode
from ballcup_ros.task.runner import Observation, observe, run_episode

__all__ = ["SARSA_SCHEMA", "load_sarsa_config", "Observation", "SwingUpCatch", "run_direct",
           "SarsaHistory", "SarsaSwingUp", "learn_sarsa", "make_agent", "build_episode", "observe",
           "make_discretiser"]




def _increasing(x) -> Optional[str]:
    if len(x) < 1 or any(b <= a for a, b in zip(x, x[1:])):
        return "a non-empty strictly increasing list"
    return None


def _unit_horizontal(x) -> Optional[str]:
    if len(x) != 3:
        return "a list of 3 values"
    n = math.sqrt(sum(v * v for v in x))
    if abs(n - 1.0) > 1e-6 or abs(x[2]) > 1e-6:
        return "a horizontal unit vector [x, y, 0]"
    return None


def _five_increasing(x) -> Optional[str]:
    if len(x) != 5 or any(b <= a for a, b in zip(x, x[1:])):
        return "5 strictly increasing accelerations"
    if any(abs(v) > 30.0 for v in x):
        return "5 strictly increasing accelerations within +-30 m/s^2"
    return None


def _only_one(x) -> str | None:
    return None if x == 1 else ("1: SARSA learns inside one episode and cannot evaluate several at once "
                                "(the learner's batch is for the episodic optimizers)")


#: every parameter of config/sarsa.yaml (the node's and the core's)
SARSA_SCHEMA = [
    Param("episodes", int, "learning episodes", in_range(1, 100000)),
    Param("seed", int, "seed of the run's Generator", non_negative),
    Param("output_dir", str, "folder for the run's folders"),
    Param("use_sim", bool, "bring up the simulated robot in this process"),
    Param("sim_overrides", str, "JSON of config/sim.yaml overrides for the embedded sim", json_object('{"string.length": 0.35}')),
    Param("record", bool, "write the MCAP bag"),
    Param("batch", int, "episodes per update: only 1", _only_one),
    Param("robot_timeout", float, "s", positive),
    Param("evaluate_final", bool, "run the greedy policy at the end"),
    Param("q_table_in", str, "saved Q-table to start from ('' = none)"),
    Param("q_table_out", str, "where to save the Q-table ('' = run folder)"),
    Param("alpha", float, "learning rate", in_range(0.0, 1.0, lo_open=True)),
    Param("gamma", float, "discount", in_range(0.0, 1.0)),
    Param("epsilon", float, "initial exploration probability", in_range(0.0, 1.0)),
    Param("epsilon_decay", float, "factor per episode", in_range(0.0, 1.0, lo_open=True)),
    Param("epsilon_min", float, "lowest exploration probability", in_range(0.0, 1.0)),
    Param("lam", float, "eligibility-trace decay", in_range(0.0, 1.0)),
    Param("traces", str, "replacing or accumulating", one_of("replacing", "accumulating")),
    Param("q_init", float, "initial Q value"),
    Param("decision_period", float, "s between decisions", in_range(0.002, 1.0)),
    Param("accelerations", "float[]", "m/s^2, the 5 actions", _five_increasing),
    Param("direction", "float[]", "horizontal unit vector of the swing-up", _unit_horizontal),
    Param("x_limit", float, "m, cup travel allowed", in_range(0.01, 0.5)),
    Param("swing_timeout", float, "s", in_range(0.1, 60.0)),
    Param("bins.x", "float[]", "m, inner bin edges of the cup position", _increasing),
    Param("bins.xd", "float[]", "m/s, inner bin edges of the cup velocity", _increasing),
    Param("bins.phi", "float[]", "rad, inner bin edges of the ball angle", _increasing),
    Param("bins.phid", "float[]", "rad/s, inner bin edges of the ball's angular velocity", _increasing),
    Param("reward.energy", float, "weight of the potential-based energy shaping", non_negative),
    Param("reward.progress", float, "per string length of new maximum height", non_negative),
    Param("reward.handoff", float, "for reaching the ballistic hand-off", non_negative),
    Param("reward.catch", float, "times the rim reward", non_negative),
    Param("reward.success", float, "for a catch", non_negative),
    Param("reward.workspace", float, "for leaving the workspace (<= 0)", in_range(-1e6, 0.0)),
    Param("reward.timeout", float, "for no hand-off within swing_timeout (<= 0)", in_range(-1e6, 0.0)),
    Param("centring.kp", float, "1/s^2, centring spring added to every action", non_negative),
    Param("centring.kd", float, "1/s, centring damper added to every action", non_negative),
    Param("catch.apex_margin", float, "m", in_range(0.0, 0.5)),
    Param("catch.slack_margin", float, "m", in_range(0.0, 0.05)),
    Param("catch.hold_time", float, "s", in_range(0.5, 10.0)),
    Param("catch.max_acceleration", float, "m/s^2", in_range(0.1, 100.0)),
    Param("catch.min_horizon", float, "s", in_range(0.002, 1.0)),
    Param("catch.velocity_match", float, "fraction", in_range(0.0, 1.0)),
    Param("catch.max_velocity", float, "m/s", non_negative),
]

#: the parameters that shape the task and the learner (the rest are the node's)
TASK_KEYS = [p.name for p in SARSA_SCHEMA if p.name not in (
    "episodes", "seed", "output_dir", "use_sim", "sim_overrides", "record", "batch", "robot_timeout",
    "evaluate_final", "q_table_in", "q_table_out")]


def load_sarsa_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The shipped ``config/sarsa.yaml`` (section ``sarsa_learner``) with ``overrides``
    (dotted names), validated; flat. Raises ParameterError naming a bad value."""
    flat = sarsa_defaults()
    flat.update(overrides or {})
    flat = validate(SARSA_SCHEMA, flat)
    if flat["epsilon_min"] > flat["epsilon"]:
        raise ParameterError("epsilon_min", flat["epsilon_min"], f"a value <= epsilon = {flat['epsilon']}")
    return flat


def sarsa_defaults() -> dict[str, Any]:
    """The flat shipped defaults of ``config/sarsa.yaml``."""
    return load_parameter_file(resources.config_path("sarsa.yaml"), "sarsa_learner")


def make_discretiser(cfg: Mapping[str, Any]) -> Discretiser:
    """The state grid of the flat config: (x, xd, phi, phid)."""
    return Discretiser([cfg["bins.x"], cfg["bins.xd"], cfg["bins.phi"], cfg["bins.phid"]],
                       ["x", "xd", "phi", "phid"])


def make_agent(cfg: Mapping[str, Any], rng: np.random.Generator,
               discretiser: Optional[Discretiser] = None) -> SarsaAgent:
    """A SARSA agent over the config's grid and 5 actions, exploring with ``rng``."""
    disc = discretiser or make_discretiser(cfg)
    return SarsaAgent(disc.n_states, len(cfg["accelerations"]), rng, alpha=cfg["alpha"],
                      gamma=cfg["gamma"], epsilon=cfg["epsilon"], lam=cfg["lam"],
                      traces=cfg["traces"], q_init=cfg["q_init"])




class SwingUpCatch:
    """One episode of SARSA swing-up and analytic catch, tick by tick.

    Parameters
    ----------
    cfg : mapping
        Flat configuration (:func:`load_sarsa_config`).
    agent : SarsaAgent
        Its table is used (and updated when ``learn``).
    kinematics : CupKinematics
        Pinocchio model of the arm with the cup (differential IK).
    dt : float
        Control period (s).
    cup : CupGeometry
        For scoring the episode (terminal reward).
    discretiser : Discretiser, optional
        Default :func:`make_discretiser` of ``cfg``.
    """

    #: s of bringing the cup to rest after a failed swing-up (the episode then ends)
    STOP_TIME = 0.6
    #: m, how far the catch may move the cup across the swing direction
    CATCH_SIDE = 0.05

    def __init__(self, cfg: Mapping[str, Any], agent: SarsaAgent, kinematics, dt: float, cup,
                 discretiser: Optional[Discretiser] = None):
        self.cfg = dict(cfg)
        self.agent, self.kin, self.dt, self.cup = agent, kinematics, float(dt), cup
        self.disc = discretiser or make_discretiser(cfg)
        if self.disc.n_states != agent.n_states or agent.n_actions != 5:
            raise ValueError(f"agent table {agent.q.shape} does not fit {self.disc.n_states} states x 5 actions")
        self.accel = np.asarray(cfg["accelerations"], dtype=float)
        self.e = np.asarray(cfg["direction"], dtype=float)
        self.decision_ticks = max(1, int(round(cfg["decision_period"] / self.dt)))
        self._ref_cls = CupReference
        self.ref = None
        self.handoff = HandOff(cfg["catch.slack_margin"], cfg["catch.apex_margin"])
        self.learn, self.explore = True, True
        self.active = False

    # -- episode -----------------------------------------------------------------------------
    def configure(self, *, learn: bool = True, explore: bool = True) -> None:
        """Whether the next episodes update the table (``learn``) and explore (epsilon-greedy)."""
        self.learn, self.explore = bool(learn), bool(explore)

    def begin(self, q0, *, learn: bool | None = None, explore: bool | None = None) -> None:
        """Start an episode from the measured posture ``q0`` (n_joints,) rad (the arm at rest);
        ``learn``/``explore`` given here replace the :meth:`configure` ones."""
        if self.ref is None:
            self.ref = self._ref_cls(self.kin, q0, self.dt)
        else:
            self.ref.reset(q0)
        self.configure(learn=self.learn if learn is None else learn,
                       explore=self.explore if explore is None else explore)
        self.active = True
        self.k = 0
        self.phase = "swing"
        self.prev: Optional[Observation] = None
        self.cup0: Optional[np.ndarray] = None
        self.length = None
        self.h_max = None
        self.pending_reward = 0.0
        self.shaped_return = 0.0
        self.potential_prev: Optional[float] = None
        self.sa: Optional[tuple[int, int]] = None
        self.action = 2
        self.states: list[np.ndarray] = []
        self.actions: list[int] = []
        self.history: dict[str, list] = {"ball": [], "cup": [], "axis": []}
        self.outcome = "running"
        self.t_handoff: Optional[float] = None
        self.t_end: Optional[float] = None
        self.crossed = False
        self.prediction: Optional[ballistic.Crossing] = None
        self.score = None
        self._last = None
        self.agent.begin_episode()

    @property
    def time(self) -> float:
        return self.k * self.dt

    def features(self, obs: Observation) -> np.ndarray:
        """The continuous swing-up state (x m, xd m/s, phi rad, phid rad/s) of ``obs``, with the
        rates by finite differences from the previous tick (zero at the first)."""
        x = float((obs.cup_pos - self.cup0) @ self.e)
        phi = self._angle(obs)
        cached, self._last = getattr(self, "_last", None), (obs, x, phi)
        if self.prev is None:
            return np.array([x, 0.0, phi, 0.0])
        if cached is not None and cached[0] is self.prev:
            x_prev, phi_prev = cached[1], cached[2]
        else:
            x_prev, phi_prev = float((self.prev.cup_pos - self.cup0) @ self.e), self._angle(self.prev)
        dphi = (phi - phi_prev + math.pi) % (2 * math.pi) - math.pi
        return np.array([x, (x - x_prev) / self.dt, phi, dphi / self.dt])

    def _anchor(self, obs: Observation) -> np.ndarray:
        return obs.cup_pos - self.kin.rim_height * obs.cup_axis

    def _angle(self, obs: Observation) -> float:
        down = -obs.cup_axis
        side = self.e - (self.e @ obs.cup_axis) * obs.cup_axis
        side /= np.linalg.norm(side)
        d = obs.ball_pos - self._anchor(obs)
        return math.atan2(float(d @ side), float(d @ down))

    def tick(self, obs: Observation):
        """Answer one observation.

        Returns
        -------
        tuple of ndarray (q, qd, qdd), each (7,), or None
            The joint reference for this tick; None once the episode is over (then
            :attr:`outcome`, :attr:`score` and :attr:`shaped_return` tell how it went).
        """
        if not self.active:
            return None
        h = self.history
        h["ball"].append(np.array(obs.ball_pos, dtype=float))
        h["cup"].append(np.array(obs.cup_pos, dtype=float))
        h["axis"].append(np.array(obs.cup_axis, dtype=float))
        if self.prev is None:
            self.cup0 = np.array(obs.cup_pos, dtype=float)
            self.length = self.handoff.measure(obs.ball_pos, self._anchor(obs))
            self.h_max = self._height(obs)
        try:
            if self.phase == "swing":
                out = self._swing(obs)
            elif self.phase == "catch":
                out = self._catch(obs)
            else:
                out = self._stop()
        finally:
            self.prev = obs
            self.k += 1
        if out is None:
            self.active = False
        return out

    # -- swing-up ------------------------------------------------------------------------------
    def _height(self, obs: Observation) -> float:
        return float((obs.ball_pos - self._anchor(obs))[2]) / self.length

    def _swing(self, obs: Observation):
        cfg = self.cfg
        hgt = self._height(obs)
        if hgt > self.h_max:
            r = cfg["reward.progress"] * (hgt - self.h_max)
            self.pending_reward += r
            self.h_max = hgt
        state = self.features(obs)
        self.state = state
        handoff = self.prev is not None and self._handoff(obs)
        outside = abs(state[0]) > cfg["x_limit"]
        timeout = self.time >= cfg["swing_timeout"]
        decision = self.k % self.decision_ticks == 0
        if handoff or outside or timeout or decision:      # a SARSA transition ends here
            self._shape(state)
        if handoff:
            self.phase = "catch"
            self.t_handoff = self.time
            self.pending_reward += cfg["reward.handoff"]
            return self._catch(obs)
        if outside:
            return self._fail("workspace", cfg["reward.workspace"])
        if timeout:
            return self._fail("timeout", cfg["reward.timeout"])
        if decision:
            s = self.disc.index(state)
            a = self.agent.act(s, explore=self.explore)
            if self.sa is not None and self.learn:
                self.agent.update(*self.sa, self.pending_reward, s, a)
            self.shaped_return += self.pending_reward
            self.pending_reward = 0.0
            self.sa = (s, a)
            self.action = a
            self.states.append(state)
            self.actions.append(a)
        free = np.abs(self.e) > 0
        acc = self.accel[self.action] - cfg["centring.kp"] * state[0] - cfg["centring.kd"] * state[1]
        return self.ref.step(acc * self.e, free)

    def potential(self, state: np.ndarray) -> float:
        """The ball's swing energy in the cup's frame, in units of the energy it takes to
        reach the top at rest: (1 - cos phi) / 2 + L phid^2 / (4 g); 0 hanging at rest."""
        phi, phid = float(state[2]), float(state[3])
        return 0.5 * (1.0 - math.cos(phi)) + self.length * phid * phid / (4.0 * _G)

    def _shape(self, state: np.ndarray) -> None:
        """Add the potential-based shaping reward w (gamma Phi(s') - Phi(s)) of the decision
        in progress (Ng et al. 1999) to the pending reward; Phi = :meth:`potential`."""
        w = self.cfg["reward.energy"]
        pot = self.potential(state)
        if w and self.potential_prev is not None:
            self.pending_reward += w * (self.cfg["gamma"] * pot - self.potential_prev)
        self.potential_prev = pot

    def _ball_velocity(self, obs: Observation) -> np.ndarray:
        return ballistic.velocity_from_positions(self.prev.ball_pos, obs.ball_pos, self.dt)

    def _handoff(self, obs: Observation) -> bool:
        if not self.handoff.slack(obs.ball_pos, self._anchor(obs)):
            return False
        return self.handoff.clears_rim(obs.ball_pos, self._ball_velocity(obs), float(obs.cup_pos[2]))

    # -- catch ----------------------------------------------------------------------------------
    def _catch(self, obs: Observation):
        cfg = self.cfg
        plane = float(obs.cup_pos[2])
        if not self.crossed and obs.ball_pos[2] < plane:
            self.crossed = True
        pred = None
        if not self.crossed:
            pred = ballistic.crossing_down(obs.ball_pos, self._ball_velocity(obs), plane)
        if pred is not None:
            self.prediction = pred
            if self.t_end is None:
                self.t_end = self.time + pred.time + cfg["catch.hold_time"]
        if self.t_end is None:                        # handed off but never reaches the plane
            self.t_end = self.time + cfg["catch.hold_time"]
        if self.time >= self.t_end:
            return self._finish("caught_or_missed", None)

        def acceleration(ref_pos, ref_vel):
            if pred is not None:
                horizon = max(pred.time, cfg["catch.min_horizon"])
                # (the reference's rim is aimed at the point itself: correcting for the tracking
                # error would feed a lagging arm's error back into its own target)
                target = self._reachable(pred.position[:2])
                v_end = np.clip(cfg["catch.velocity_match"] * pred.velocity[:2],
                                -cfg["catch.max_velocity"], cfg["catch.max_velocity"])
                p0, v0 = ref_pos[:2], ref_vel[:2]
                # initial acceleration of the cubic from (p0, v0) to (target, v_end) in `horizon`
                acc = 6.0 * (target - p0) / horizon ** 2 - (4.0 * v0 + 2.0 * v_end) / horizon
            else:
                acc = -ref_vel[:2] / 0.15                 # come to rest smoothly
            return np.array([*_limit(acc, cfg["catch.max_acceleration"]), 0.0])

        return self.ref.step(acceleration, _HORIZONTAL)

    def _reachable(self, point: np.ndarray) -> np.ndarray:
        """The horizontal ``point`` (2,) clipped to the workspace: within x_limit of the start
        along the swing direction and CATCH_SIDE across it (the arm's reach is no wider)."""
        e = self.e[:2]
        side = np.array([-e[1], e[0]])
        rel = point - self.cup0[:2]
        along = float(np.clip(rel @ e, -self.cfg["x_limit"], self.cfg["x_limit"]))
        across = float(np.clip(rel @ side, -self.CATCH_SIDE, self.CATCH_SIDE))
        return self.cup0[:2] + along * e + across * side

    # -- the end ----------------------------------------------------------------------------------
    def _fail(self, outcome: str, terminal: float):
        """The swing-up failed: learn from it now, then bring the cup to rest for STOP_TIME."""
        r = self.pending_reward + terminal
        if self.sa is not None and self.learn:
            self.agent.update(*self.sa, r, None, None)
        self.shaped_return += r
        self.pending_reward = 0.0
        self.sa = None
        self.outcome = outcome
        self.phase = "stop"
        self.t_end = self.time + self.STOP_TIME
        return self._stop()

    def _stop(self):
        if self.time >= self.t_end:
            return self._finish(self.outcome, 0.0)
        amax = self.cfg["catch.max_acceleration"]
        return self.ref.step(lambda _p, v: np.array([*_limit(-v[:2] / 0.1, amax), 0.0]), _HORIZONTAL)

    def _finish(self, outcome: str, terminal: Optional[float]):
        """End the episode; the terminal SARSA update gets the pending reward + ``terminal``
        (None: the catch's score)."""
        cfg = self.cfg
        t = np.arange(len(self.history["ball"])) * self.dt
        self.score = score_episode(t, np.array(self.history["ball"]), np.array(self.history["cup"]),
                                   np.array(self.history["axis"]), self.cup)
        if terminal is None:
            terminal = cfg["reward.catch"] * self.score.reward + cfg["reward.success"] * float(self.score.success)
            outcome = "caught" if self.score.success else "missed"
        r = self.pending_reward + terminal
        if self.sa is not None and self.learn:
            self.agent.update(*self.sa, r, None, None)
        self.shaped_return += r
        self.pending_reward = 0.0
        self.outcome = outcome
        return None

    def info(self) -> dict:
        """The episode record's facts of this source."""
        return {"sarsa": self.summary()}

    def summary(self) -> dict:
        """Facts of the finished (or running) episode, JSON-friendly."""
        return {"outcome": self.outcome, "shaped_return": float(self.shaped_return),
                "ticks": self.k, "decisions": len(self.actions),
                "t_handoff": self.t_handoff, "max_height": None if self.h_max is None else float(self.h_max),
                "string_length_measured": self.length,
                "predicted_crossing": None if self.prediction is None else
                [float(v) for v in self.prediction.position]}


_HORIZONTAL = np.array([True, True, False])
_G = 9.81            # m/s^2, for the potential's units only


def _limit(acc: np.ndarray, amax: float) -> np.ndarray:
    norm = float(np.linalg.norm(acc))
    return acc * (amax / norm) if norm > amax else acc


# -- the direct transport ---------------------------------------------------------------------------

def run_direct(sim, controller, episode: SwingUpCatch, *, learn: bool = True,
               explore: bool = True, max_ticks: int = 100000):
    """One episode of ``episode`` on BallCupSim through the computed-torque ``controller``
    (the one episode loop, :func:`ballcup_ros.task.runner.run_episode`).

    Returns
    -------
    EpisodeRecord
        One row per observation (the reset state first, the state the episode ended on
        last), like ``DirectRobot.run``.
    """
    episode.configure(learn=learn, explore=explore)
    return run_episode(sim, controller, episode, max_ticks=max_ticks)



# -- learning ------------------------------------------------------------------------------------------

@dataclass
class SarsaHistory(CatchIndices):
    """What a SARSA run produced: the fields of PoWER's ``History`` and SARSA's own.

    Attributes
    ----------
    returns : ndarray, (n,)
        Rim reward of each learning episode (the same score as PoWER's returns).
    successes : ndarray of bool, (n,)
    weights : ndarray, (n_states, 5)
        The final Q-table - the SARSA run's "policy parameters".
    episodes : list of EpisodeLog
        ``details`` hold the outcome, the shaped return, epsilon and the episode's summary.
    evaluation : EpisodeLog or None
        The greedy policy, once, without learning.
    seed, algorithm, options, crossing_offset
    shaped_returns : ndarray, (n,)
        Sum of SARSA's rewards per episode.
    outcomes : list of str
    agent : SarsaAgent
        The final table (``agent.q``).
    """

    returns: np.ndarray
    successes: np.ndarray
    weights: np.ndarray
    episodes: list
    evaluation: Optional[Any]
    seed: Optional[int]
    algorithm: str
    options: dict
    crossing_offset: Optional[float] = None
    shaped_returns: np.ndarray = None
    outcomes: list = None
    agent: SarsaAgent = None


@register_optimizer("sarsa")
class SarsaSwingUp(Optimizer):
    """SARSA swing-up and analytic catch as an optimizer that learns inside the episode.

    :meth:`ask` returns the episode (a :class:`SwingUpCatch` reference source) exploring with
    this episode's epsilon and updating the table while it runs; :meth:`tell` closes it (the
    epsilon schedule moves on). :meth:`greedy` is the same source without exploration or
    learning.

    Parameters
    ----------
    cfg : mapping
        Flat configuration (:func:`load_sarsa_config`).
    episode : SwingUpCatch
    """

    in_episode = True
    history_class = SarsaHistory

    def __init__(self, cfg: Mapping[str, Any], episode: SwingUpCatch):
        self.cfg, self.episode = dict(cfg), episode
        self.n_told = 0

    @classmethod
    def for_learning(cls, *, dmp=None, rng: np.random.Generator, sim=None, q_table=None,
                     agent: SarsaAgent | None = None, **options) -> tuple["SarsaSwingUp", dict]:
        """``options`` are ``config/sarsa.yaml`` names; ``q_table`` (a saved table) or ``agent``
        (its table) start the table; the controller's model is the shipped robot description
        whatever ``sim`` simulates (the sim-to-real step). ``dmp`` is not used."""
        cfg = load_sarsa_config(options)
        episode, _ = build_episode(cfg, rng, dt=0.002 if sim is None else sim.dt)
        if agent is not None:
            episode.agent.q = agent.q.copy()
            episode.agent.visits = agent.visits.copy()
        if q_table is not None:
            episode.agent.load(q_table, episode.disc)
        return cls(cfg, episode), {k: cfg[k] for k in TASK_KEYS}

    @property
    def agent(self) -> SarsaAgent:
        return self.episode.agent

    def epsilon_for(self, index: int) -> float:
        c = self.cfg
        return max(c["epsilon_min"], c["epsilon"] * c["epsilon_decay"] ** index)

    def ask(self) -> SwingUpCatch:
        self.agent.epsilon = self.epsilon_for(self.n_told)
        self.episode.configure(learn=True, explore=True)
        return self.episode

    def tell(self, policy, ret: float, credit=None) -> None:
        self.n_told += 1

    def greedy(self) -> SwingUpCatch:
        self.agent.epsilon = 0.0
        self.episode.configure(learn=False, explore=False)
        return self.episode

    def details(self, policy) -> dict:
        summary = self.episode.summary()
        return {"outcome": summary["outcome"], "shaped_return": summary["shaped_return"],
                "epsilon": self.agent.epsilon, "summary": summary}

    def history_fields(self, logs: list) -> dict:
        return {"agent": self.agent, "weights": self.agent.q,
                "shaped_returns": np.array([l.details["shaped_return"] for l in logs]),
                "outcomes": [l.details["outcome"] for l in logs]}


def build_episode(cfg, rng: np.random.Generator, robot=None, dt: float = 0.002):
    """The agent, the controller's kinematics and the episode for a robot model (default the
    shipped description: the controller's model, as the torque node has, whatever the sim)."""
    disc = make_discretiser(cfg)
    agent = make_agent(cfg, rng, disc)
    kin = CupKinematics(robot=robot)
    cup = kin.robot.cup
    return SwingUpCatch(cfg, agent, kin, dt, cup, disc), cup


def learn_sarsa(episodes: int = 300, seed: int | None = 0, *, sim=None, sim_config=None,
                q_table=None, agent: SarsaAgent | None = None, evaluate_final: bool = True,
                on_episode: Callable | None = None, **options) -> SarsaHistory:
    """``learn(episodes, seed, "sarsa", ...)``: the swing-up learned with SARSA on the simulated
    arm through the direct path (no ROS).

    Parameters
    ----------
    episodes : int
        Learning episodes, >= 1.
    seed : int or None
        Seed of the run's Generator (exploration), recorded in the history.
    sim : BallCupSim, optional
        The robot (default: the shipped configuration, or ``sim_config`` overrides). The
        controller always uses the shipped robot description - on a changed sim this is the
        sim-to-real step.
    q_table : path, optional
        Start from a saved table (e.g. learned on the nominal model).
    agent : SarsaAgent, optional
        Continue with this agent's table (its generator is replaced by the run's).
    evaluate_final : bool
        One greedy episode without learning at the end.
    on_episode : callable, optional
        ``on_episode(log, record)`` after each episode.
    **options
        Overrides of ``config/sarsa.yaml`` (dotted names), e.g. ``alpha=0.3``.

    Returns
    -------
    SarsaHistory
        ``.returns`` (rim reward per episode), ``.successes``, ``.first_catch``,
        ``.regular_success``, ``.agent`` (the table), ``.evaluation``.
    """
    sim = sim if sim is not None else BallCupSim(sim_config)
    return learn(episodes, seed, "sarsa", sim=sim, evaluate_final=evaluate_final,
                 on_episode=on_episode, q_table=q_table, agent=agent, **options)
