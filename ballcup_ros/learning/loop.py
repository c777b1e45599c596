"""Episodic policy search on the DMP weights: the loop that orchestrates and logs.

dmpbbo-style roles: the *task* scores a rollout (:func:`ballcup_ros.task.episode.evaluate`, the
rim reward), the *task solver* turns parameters into a rollout (a robot transport: the
direct :class:`~ballcup_ros.task.episode.DirectRobot` or the ROS ``RosRobot``), the *updater* is an
:class:`~ballcup_ros.learning.policy_search.EpisodicOptimizer` (PoWER and the baselines). The
:class:`LearningLoop` here only connects them, retries aborted episodes with the same
parameters (never fed to the optimizer) and reports each episode to callbacks (recording,
progress, plots). :func:`learn` runs it on the direct path for scripts and benchmarks.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from ballcup_ros.learning.batch import rollouts_for
from ballcup_ros.learning.exploration import (
    DEFAULT_COUPLING_SIGMA, DEFAULT_SIGMA, DEFAULT_SIGMA_SCALING, default_options, exploration_sigma,
    optimizer_options)
from ballcup_ros.learning.policy_search import EpisodicOptimizer, episodic_optimizers, optimizer_class
from ballcup_ros.learning.resume import ResumeWriter, check_resumed_catch, load_resume_point, resume_optimizer
from ballcup_ros.motion.coupling import CouplingGains
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.safety import TrajectoryRejected
from ballcup_ros.task.catch.policy import CatchingPolicy
from ballcup_ros.task.catch.settings import catch_settings
from ballcup_ros.task.coupled import N_FEATURES, CoupledPolicy, expected_perception
from ballcup_ros.task.episode import (
    DirectRobot, EpisodeResult, default_crossing_offset, default_dmp, evaluate)
from ballcup_ros.task.metrics import CatchIndices, first_catch_index, regular_success_index

__all__ = ["DEFAULT_SIGMA", "DEFAULT_SIGMA_SCALING", "exploration_sigma", "optimizer_options",
           "EpisodeAborted", "TrackingFault", "EpisodeLog", "History", "LearningLoop", "learn",
           "regular_success_index", "first_catch_index", "default_options", "reward_credit",
           "initial_coupled_policy"]

def reward_credit(dmp: DMP, t_c: Optional[float]) -> np.ndarray:
    """Share of each DMP weight's influence that precedes the reward at ``t_c``.

    Weight i of a joint drives the forcing term through ``phi_i(t) = psi_i x / sum_j psi_j``
    (:meth:`DMP.features`), so its share before the reward is
    ``sum_{t <= t_c} phi_i(t) / sum_t phi_i(t)`` over the movement's control ticks: the
    return-to-go weighting of PoWER's per-time-step update, with a reward only at ``t_c``
    (Q(t) = r for t <= t_c, 0 after).

    Parameters
    ----------
    dmp : DMP
    t_c : float or None
        s from the movement start; None (no rim crossing, return 0) gives zeros.

    Returns
    -------
    ndarray, shape (n_joints * n_basis,)
        In [0, 1], in the flat weight order (joint after joint; the same for every joint).
    """
    if t_c is None:
        return np.zeros(dmp.n_weights)
    t = np.arange(dmp.n_steps + 1) * dmp.dt
    phi = dmp.features(t)                                   # (n_steps + 1, n_basis)
    total = phi.sum(axis=0)
    before = phi[t <= t_c].sum(axis=0)
    share = np.divide(before, total, out=np.zeros_like(total), where=total > 0)
    return np.tile(np.clip(share, 0.0, 1.0), dmp.n_joints)


def _dmp_of(policy) -> DMP:
    """The DMP of a policy (a DMP, or a CatchingPolicy's)."""
    return policy.dmp if isinstance(policy, CatchingPolicy) else policy


class EpisodeAborted(RuntimeError):
    """The episode's data is unusable (a gap, a lost robot): retry it, do not learn from it."""


class TrackingFault(EpisodeAborted):
    """The arm did not do what it was asked (a safety stop, a loop late or fed stale references)
    though the references were within the limits: the host's fault, not the policy's - retried,
    never learned from. ``health``: the movement's health record (JSON-ready dict)."""

    def __init__(self, reason: str, health: Optional[dict] = None):
        super().__init__(reason)
        self.health = health

    def __reduce__(self):            # pickles with its health (worker processes)
        return type(self), (str(self), self.health)


def _rejected_result(exc) -> EpisodeResult:
    """The score of a movement the robot refused to run (a limit): return 0, no catch."""
    return EpisodeResult(reward=0.0, success=False, t_c=None, miss_distance=None,
                         record=None, score=None)


@dataclass
class EpisodeLog:
    """One episode as the loop saw it.

    Attributes
    ----------
    index : int
        0-based count of episodes fed to the optimizer (or -1 for evaluations).
    params : ndarray, (n_params,) or None
        The explored DMP weights (flat, joint after joint); None for an optimizer that learns
        inside the episode (SARSA).
    reward, success, t_c, miss_distance :
        From :func:`ballcup_ros.task.episode.evaluate`.
    kind : str
        "explore" (fed to the optimizer) or "evaluate" (the mean, no exploration).
    attempts : int
        1 + the number of aborted tries before this one.
    wall_time : float
        s spent on the episode (all attempts).
    result : EpisodeResult
        (``record`` and ``score`` are None for a rejected movement)
    rejected : str or None
        Why the robot refused the movement (a limit it would break,
        :class:`ballcup_ros.robot.safety.TrajectoryRejected`); None when it ran. A rejected
        episode has return 0 and *is* fed to the optimizer: it is the true outcome of the
        explored parameters (deterministic, nothing went wrong), unlike an aborted episode.
    details : dict
        The optimizer's facts of the episode (:meth:`Optimizer.details`; SARSA: outcome,
        shaped return, epsilon, summary).
    """

    index: int
    params: np.ndarray
    reward: float
    success: bool
    t_c: Optional[float]
    miss_distance: Optional[float]
    kind: str
    attempts: int
    wall_time: float
    result: EpisodeResult = field(repr=False)
    rejected: Optional[str] = None
    details: dict = field(default_factory=dict)


@dataclass
class History(CatchIndices):
    """What a learning run produced.

    Attributes
    ----------
    returns : ndarray, (n,)
        Return of each learning episode, in order.
    successes : ndarray of bool, (n,)
    weights : ndarray, (n_joints, n_basis)
        The final mean policy.
    episodes : list of EpisodeLog
    evaluation : EpisodeLog or None
        The final run of the mean policy without exploration.
    seed : int or None
    algorithm : str
    options : dict
    crossing_offset : float or None
        m, the reward's crossing plane above the rim plane (see :mod:`ballcup_ros.task.reward`).
    policy : DMP, CatchingPolicy, CoupledPolicy or None
        The final mean policy, runnable (``rollout(history.policy, seed=k)``) and savable
        (a CatchingPolicy's ``save`` keeps its catch settings); None for an optimizer that learns
        inside the episode.
    """

    returns: np.ndarray
    successes: np.ndarray
    weights: np.ndarray
    episodes: list
    evaluation: Optional[EpisodeLog]
    seed: Optional[int]
    algorithm: str
    options: dict
    crossing_offset: Optional[float] = None
    policy: Optional[Any] = None



class LearningLoop:
    """Ask, run, score, tell - one episode at a time.

    Parameters
    ----------
    robot : object
        A transport with ``run(policy) -> EpisodeRecord``: a DMP or a reference source
        (DirectRobot), the weights (RosRobot; see ``weights_only``) or a reference source
        (SarsaRosRobot). It raises :class:`EpisodeAborted`
        (or RobotError) when an episode's data is unusable, and
        :class:`ballcup_ros.robot.safety.TrajectoryRejected` when it refuses the movement (a limit):
        such an episode is scored 0 and fed to the optimizer (see ``EpisodeLog.rejected``).
    dmp : DMP or None
        The policy of an episodic optimizer; its weights are replaced by the optimizer's
        parameters per episode (None for an optimizer that learns inside the episode).
    optimizer : Optimizer
        An episodic one over ``dmp.weights_flat``, or one whose ``ask`` gives the episode's
        reference source (``in_episode``).
    cup : CupGeometry
        For scoring.
    on_episode : callable, optional
        ``on_episode(log: EpisodeLog, record: EpisodeRecord)`` after each episode (``record``
        is None for a rejected movement, ``log.rejected`` says why).
    on_abort : callable, optional
        ``on_abort(params, error, attempt)`` after an aborted try.
    max_attempts : int
        Tries per episode before giving up (the error is re-raised).
    weights_only : bool
        True when ``robot.run`` takes the (n_joints, n_basis) weights instead of a DMP.
    crossing_offset : float, optional
        Height (m) of the reward's crossing plane above the rim plane; None = the shipped
        default (:func:`ballcup_ros.task.episode.default_crossing_offset`, the ball radius).
    first_index : int
        Index of the first episode this loop runs (> 0 when a run is resumed:
        ``ballcup_ros.learning.resume``).
    keep_records : bool
        Keep each learning episode's time series in ``logs[i].result.record`` (default False:
        ``on_episode`` receives it, the logs keep only the score, so memory stays flat over
        long runs).
    rollouts_per_sample : int
        Episodes run with each asked parameter vector, >= 1 (default 1): the optimizer is told
        their mean return, a less noisy one where the robot or the toy varies from episode
        to episode. Each is an episode of its own in the logs. Only with ``credit="episode"``.
    reevaluate_every : int
        0 (default): every step explores. m > 0: every m-th episode (counted over the whole
        run, so a resumed run keeps the cadence) runs the optimizer's best stored rollout
        again (``reevaluation_params``) and reports it with ``retell``, which ranks the memory
        by the mean return of each entry's evaluations (PoWER; log ``details["reevaluated"]``).
    """

    def __init__(self, robot, dmp: DMP, optimizer: EpisodicOptimizer, cup, *,
                 on_episode: Callable | None = None, on_abort: Callable | None = None,
                 max_attempts: int = 5, weights_only: bool = False,
                 crossing_offset: float | None = None, first_index: int = 0,
                 keep_records: bool = False, rollouts_per_sample: int = 1, reevaluate_every: int = 0):
        if not optimizer.in_episode and optimizer.n_params != dmp.n_params:
            raise ValueError(f"optimizer has {optimizer.n_params} parameters, the policy {dmp.n_params}")
        if (isinstance(rollouts_per_sample, bool) or not isinstance(rollouts_per_sample, (int, np.integer))
                or rollouts_per_sample < 1):
            raise ValueError(f"rollouts_per_sample must be an integer >= 1, got {rollouts_per_sample!r}")
        if rollouts_per_sample > 1 and (optimizer.in_episode or getattr(optimizer, "uses_credit", False)):
            raise ValueError("rollouts_per_sample > 1: only for an episodic optimizer with credit='episode'")
        self.rollouts_per_sample = int(rollouts_per_sample)
        if (isinstance(reevaluate_every, bool) or not isinstance(reevaluate_every, (int, np.integer))
                or reevaluate_every < 0 or reevaluate_every == 1):
            raise ValueError(f"reevaluate_every must be 0 (off) or an integer >= 2, got {reevaluate_every!r}")
        if reevaluate_every and not hasattr(optimizer, "retell"):
            raise ValueError(f"reevaluate_every: the {type(optimizer).__name__} optimizer cannot re-evaluate "
                             "its rollouts (PoWER can)")
        if reevaluate_every and (rollouts_per_sample > 1 or getattr(optimizer, "uses_credit", False)):
            raise ValueError("reevaluate_every: not with rollouts_per_sample > 1 or credit='time'")
        self.reevaluate_every = int(reevaluate_every)
        self.robot, self.optimizer, self.cup = robot, optimizer, cup
        self.dmp = None if dmp is None else dmp.copy()
        self.on_episode, self.on_abort = on_episode, on_abort
        self.max_attempts, self.weights_only = max_attempts, weights_only
        self.crossing_offset = (default_crossing_offset() if crossing_offset is None
                                else float(crossing_offset))
        self.first_index = int(first_index)
        self.keep_records = keep_records
        self.logs: list[EpisodeLog] = []

    def _policy(self, params):
        """What the robot runs: the DMP with ``params`` as weights (or the weights alone), or the
        optimizer's reference source itself."""
        if self.optimizer.in_episode:
            return params
        self.dmp.params_flat = params
        if not self.weights_only:
            return self.dmp
        return self.dmp.rows if isinstance(self.dmp, CoupledPolicy) else self.dmp.weights

    def _run(self, params, index: int, kind: str, details: Optional[dict] = None) -> EpisodeLog:
        t0 = time.perf_counter()
        outcome = self._outcome(self.robot.run, self._policy(params), params)
        return self._log(params, index, kind, details, outcome, time.perf_counter() - t0)

    def _outcome(self, run, policy, params, first=None):
        """``(record, result, rejected, attempts)`` of one episode of ``policy`` through ``run``,
        retrying aborted tries; ``first``: the outcome of a try already made (a batch's)."""
        for attempt in range(1, self.max_attempts + 1):
            try:
                if first is not None:
                    got, first = first, None
                    if isinstance(got, BaseException):
                        raise got
                    record = got
                else:
                    record = run(policy)
                return record, evaluate(record, self.cup, self.crossing_offset), None, attempt
            except TrajectoryRejected as exc:
                return None, _rejected_result(exc), str(exc), attempt
            except EpisodeAborted as exc:
                if self.on_abort is not None:
                    self.on_abort(params, exc, attempt)
                if attempt == self.max_attempts:
                    raise

    def _log(self, params, index, kind, details, outcome, wall_time) -> EpisodeLog:
        record, result, rejected, attempt = outcome
        log = EpisodeLog(index=index, params=params.copy() if isinstance(params, np.ndarray) else None,
                         reward=result.reward, success=result.success, t_c=result.t_c,
                         miss_distance=result.miss_distance, kind=kind, attempts=attempt,
                         wall_time=wall_time, result=result, rejected=rejected,
                         details={**self.optimizer.details(params), **(details or {})})
        if self.on_episode is not None:
            self.on_episode(log, record)
        return log

    def step(self) -> EpisodeLog:
        """One learning sample: ask, run (retrying aborts) ``rollouts_per_sample`` episodes,
        score, tell; returns the last episode's log. Every ``reevaluate_every``-th episode
        re-runs the best stored rollout instead and retells it."""
        m = self.reevaluate_every
        if m and (self.first_index + len(self.logs) + 1) % m == 0 and self.optimizer.memory:
            params = self.optimizer.reevaluation_params()
            log = self._episode(params, details={"reevaluated": True})
            self.optimizer.retell(params, max(log.reward, 0.0))
            return log
        params = self.optimizer.ask()
        logs = [self._episode(params) for _ in range(self.rollouts_per_sample)]
        if getattr(self.optimizer, "uses_credit", False):
            (log,) = logs
            self.optimizer.tell(params, max(log.reward, 0.0), credit=reward_credit(_dmp_of(self.dmp), log.t_c))
        else:
            self.optimizer.tell(params, float(np.mean([max(log.reward, 0.0) for log in logs])))
        return logs[-1]

    def _episode(self, params, details: Optional[dict] = None) -> EpisodeLog:
        return self._keep(self._run(params, self.first_index + len(self.logs), "explore", details))

    def _keep(self, log: EpisodeLog) -> EpisodeLog:
        if not self.keep_records and log.result.record is not None:
            # the time series (~0.6 MB per episode) went to on_episode; keeping every one made
            # a 1000-episode run grow by 600 MB (benchmarks/bench_soak.py)
            log.result = dataclasses.replace(log.result, record=None)
        self.logs.append(log)
        return log

    def step_batch(self, size: int, rollouts, on_told: Callable | None = None) -> list[EpisodeLog]:
        """One update from ``size`` explored samples: ask them all from the same policy, run them
        on ``rollouts`` (``run_many(policies) -> records or exceptions``, e.g.
        :class:`ballcup_ros.learning.batch.RayRollouts`: at once), then tell each in order and
        call ``on_told(log)`` after each tell (the learner records the optimizer's state there).
        Aborted tries are retried on ``rollouts`` one by one. A sample whose run fails for good
        (the robot lost, an interrupt) ends the run: the batch's other samples are logged and
        told first, then its error is raised. Returns the batch's logs, in order. ``size=1``
        gives :meth:`step`'s episode (with ``details["batch"]``)."""
        if self.optimizer.in_episode or self.rollouts_per_sample != 1 or self.reevaluate_every:
            raise ValueError("a batch needs an episodic optimizer, one rollout per sample and no re-evaluation")
        if size > 1 and not getattr(self.optimizer, "batchable", False):
            raise ValueError(f"{type(self.optimizer).__name__} cannot take {size} samples of one policy "
                             "before its update")
        params = [self.optimizer.ask() for _ in range(size)]
        policies = []
        for p in params:                    # _policy reuses one DMP: each sample gets a copy
            policy = self._policy(p)
            policies.append(policy.copy() if hasattr(policy, "copy") else policy)
        t0 = time.perf_counter()
        first = rollouts.run_many(policies)
        wall = (time.perf_counter() - t0) / size

        def run_again(policy):              # an aborted try, once more
            got = rollouts.run_many([policy])[0]
            if isinstance(got, BaseException):
                raise got
            return got

        logs, told, fatal = [], [], None
        for p, policy, got in zip(params, policies, first):
            try:
                outcome = self._outcome(run_again, policy, p, first=got)
            except BaseException as exc:    # ends the run, after the others are logged and told
                fatal = fatal or exc
                continue
            logs.append(self._keep(self._log(p, self.first_index + len(self.logs), "explore",
                                             {"batch": size}, outcome, wall)))
            told.append(p)
        for p, log in zip(told, logs):
            if getattr(self.optimizer, "uses_credit", False):
                self.optimizer.tell(p, max(log.reward, 0.0), credit=reward_credit(_dmp_of(self.dmp), log.t_c))
            else:
                self.optimizer.tell(p, max(log.reward, 0.0))
            if on_told is not None:
                on_told(log)
        if fatal is not None:
            raise fatal
        return logs

    def evaluate_mean(self) -> EpisodeLog:
        """Run the current policy without exploration (not fed to the optimizer)."""
        return self._run(self.optimizer.greedy(), -1, "evaluate")

    def history(self, evaluation: EpisodeLog | None, seed, algorithm: str, options: dict) -> History:
        """The run's history: the optimizer's ``history_class`` (default :class:`History`) with
        its own fields (:meth:`Optimizer.history_fields`)."""
        fields = dict(returns=np.array([l.reward for l in self.logs]),
                      successes=np.array([l.success for l in self.logs], dtype=bool),
                      episodes=list(self.logs), evaluation=evaluation, seed=seed,
                      algorithm=algorithm, options=dict(options), crossing_offset=self.crossing_offset)
        fields.update(self.optimizer.history_fields(self.logs))
        if "weights" not in fields:
            self.dmp.params_flat = self.optimizer.mean
            fields["weights"] = self.dmp.weights.copy()
            fields["policy"] = self.dmp.copy()
        return (self.optimizer.history_class or History)(**fields)


def _coupling_spec(coupling) -> dict:
    spec = {} if coupling is True else dict(coupling)
    unknown = set(spec) - {"n_basis", "sigma"}
    if unknown:
        raise ValueError(f"coupling: unknown keys {sorted(unknown)}; allowed: n_basis, sigma")
    return spec


def initial_coupled_policy(dmp: DMP, coupling=True) -> CoupledPolicy:
    """The coupled policy :func:`learn` starts from with ``coupling``: ``dmp``'s weights, gains 0,
    the expected ball states from ``dmp``'s episode on the nominal simulator (deterministic:
    set ``params_flat`` of a learned run on it to rebuild that run's policy).

    Parameters
    ----------
    dmp : DMP
    coupling : True or dict
        ``{"n_basis": 5, "sigma": 300.0}`` or a part of it (``sigma`` is the exploration's,
        not used here).
    """
    spec = _coupling_spec(coupling)
    reference = DirectRobot().run(dmp)                      # the nominal simulator
    n_move = len(dmp.rollout()[0])
    return CoupledPolicy(dmp.copy(), CouplingGains(dmp.n_joints, N_FEATURES, int(spec.get("n_basis", 5))),
                         expected_perception(reference, n_move))


def _resumed_coupled_policy(dmp: DMP, coupling, recorded: dict) -> CoupledPolicy:
    """The coupled policy of a resumed run: ``dmp``, gains 0 over the recorded ``n_basis``
    and the recorded expected perception (``coupling``'s n_basis, if given, must agree)."""
    spec = _coupling_spec(coupling)
    n_basis = int(spec.get("n_basis", recorded["n_basis"]))
    if n_basis != recorded["n_basis"]:
        raise ValueError(f"coupling: n_basis = {n_basis}, but the run resumed has {recorded['n_basis']}")
    return CoupledPolicy(dmp.copy(), CouplingGains(dmp.n_joints, N_FEATURES, n_basis), recorded["expected"])


def learn(episodes: int = 100, seed: int | None = 0, algorithm: str = "power", *,
          dmp: DMP | None = None, sim=None, evaluate_final: bool = True,
          on_episode: Callable | None = None, crossing_offset: float | None = None,
          record=None, resume_from=None, coupling=None, rollouts_per_sample: int = 1,
          reevaluate_every: int = 0, batch: int = 1, workers=None, catch=None, **options) -> History:
    """Learn ball-in-a-cup on the simulated arm through the direct path (no ROS).

    Runs the same episodes as the learner node: the same initial DMP, reward, settle time
    and optimizer, one seeded numpy Generator (``numpy.random.default_rng(seed)``) for the
    optimizer's exploration.

    Parameters
    ----------
    episodes : int
        Learning episodes (each fed to the optimizer), >= 1.
    seed : int or None
        Seed of the run's Generator (recorded in the history).
    algorithm : str
        A registered optimizer (``ballcup_ros.learning.policy_search.available_optimizers()``).
        "sarsa" learns inside the episode (the swing-up with the analytic catch,
        :class:`ballcup_ros.learning.swingup.SarsaSwingUp`): its ``options`` are
        ``config/sarsa.yaml`` names plus ``q_table``/``agent``, ``dmp`` is not used, the
        result a :class:`~ballcup_ros.learning.swingup.SarsaHistory`, and it cannot resume.
    dmp : DMP, optional
        Initial policy; default the shipped imitated demonstration.
    sim : BallCupSim, optional
        Default: the shipped configuration (deterministic).
    evaluate_final : bool
        Run the final mean policy once without exploration.
    on_episode : callable, optional
        ``on_episode(log, record)`` after every episode (progress, recording).
    crossing_offset : float, optional
        Height (m) of the reward's crossing plane above the rim plane; None = the shipped
        default (``config/learner.yaml``, the ball radius; see :mod:`ballcup_ros.task.reward`).
    record : str or os.PathLike, optional
        An MCAP file that gets, after every episode, the optimizer's state (a metadata record
        ``state``, :func:`ballcup_ros.learning.resume.state_record`), flushed: a run killed at any
        moment can be resumed from it.
    resume_from : str or os.PathLike, optional
        A bag with ``state`` records (written with ``record=`` or by the learner node):
        continue that run from its last recorded episode k (``episodes`` stays the total
        count: ``episodes - k`` more are run). The optimizer's options must be the same;
        ``seed`` is replaced by the recorded one. The history holds all episodes.
    coupling : dict or bool, optional
        Learn a perceptually coupled DMP (:mod:`ballcup_ros.task.coupled`): the weights and the
        coupling gains together, from gains 0, the expected ball states taken from the initial
        DMP's episode on the nominal simulator. ``True`` or ``{"n_basis": 5, "sigma": 300.0}``
        (gains per joint and feature over ``n_basis`` phase basis functions, explored with std
        ``sigma``, phase-scaled like the weights). With ``record`` the bag gets the expected
        perception too, and ``resume_from`` a coupled run takes it from there. Not with
        ``credit="time"``.
    rollouts_per_sample : int
        Episodes per explored parameter vector, their mean return told to the optimizer
        (:class:`LearningLoop`); ``episodes`` stays the count of episodes run (the last sample
        may be cut short). Not with ``resume_from``/``record`` yet.
    reevaluate_every : int
        0 (off) or m >= 2: every m-th episode re-runs PoWER's best stored rollout and ranks its
        memory by mean returns (:class:`LearningLoop`); robust search on a perturbed ``sim``.
    batch : int
        Explored samples per update, >= 1: ``batch`` parameter vectors are asked from the same
        policy, run, then told in order (:meth:`LearningLoop.step_batch`); ``episodes`` stays the
        count of episodes (the last batch may be smaller). 1 (default) is the episode-by-episode
        loop. Only for an episodic optimizer (not SARSA), without ``rollouts_per_sample``,
        ``reevaluate_every``, ``record`` or ``resume_from``.
    workers : int, optional
        Where a batch runs: None (default) one episode after another on this process's
        simulator; n: at once on n Ray actors, each a DirectRobot on its own simulator of
        ``sim``'s configuration (:class:`ballcup_ros.learning.batch.RayRollouts`; a local Ray on
        loopback unless Ray is initialised). On the deterministic simulator the results do not
        depend on ``workers``; on a perturbed one each actor draws its own perturbations.
    catch : "model", "none", mapping or None
        The catch after the DMP's swing-up (:mod:`ballcup_ros.task.catch`): ``"model"`` (the
        shipped ``config/catch.yaml``), ``"none"`` (the DMP alone, open loop) or a mapping of
        catch parameters over the shipped ones (``{"max_drop": 0.1}``). None (default): ``"model"``
        for a new run, the recorded catch for ``resume_from`` (a bag without one: ``"none"``);
        another one than recorded is refused. PoWER learns the DMP's weights with the catch in the
        loop, the reward unchanged; ``history.policy`` carries both. Not with ``coupling`` (learned
        coupling gains are refused with a catch; pass ``catch="none"``). SARSA (``"sarsa"``) has
        its own catch (``config/sarsa.yaml``) and ignores this.
    **options
        Optimizer options, over the shipped ones (:func:`ballcup_ros.learning.exploration.default_options`,
        e.g. ``sigma=10.0``), and ``sigma_scaling`` ("phase", default, or "uniform"; see
        :func:`exploration_sigma`).

    Returns
    -------
    History
        ``.returns``, ``.successes`` (one per episode, in order), ``.weights`` (final mean,
        (n_joints, n_basis)), ``.first_catch``, ``.regular_success``, ``.evaluation``.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    cls = optimizer_class(algorithm)
    if not cls.resumable and (record is not None or resume_from is not None):
        raise ValueError(f"record/resume_from: the {algorithm!r} optimizer keeps no resumable state")
    dmp = default_dmp() if dmp is None else dmp
    if rollouts_per_sample != 1 and (record is not None or resume_from is not None):
        raise ValueError("rollouts_per_sample: not with record or resume_from (not built yet)")
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be an integer >= 1, got {batch!r}")
    batched = batch > 1 or workers is not None
    if batched and cls.in_episode:
        raise ValueError(f"batch = {batch}, workers = {workers!r}: the {algorithm!r} optimizer learns inside "
                         "one episode and cannot evaluate several at once (use batch=1 without workers)")
    if batch > 1 and not cls.batchable:
        raise ValueError(f"batch = {batch}: the {algorithm!r} optimizer cannot take several samples of one "
                         f"policy before its update (batchable: {[n for n in episodic_optimizers() if optimizer_class(n).batchable]})")
    if batched and (rollouts_per_sample != 1 or reevaluate_every or record is not None
                    or resume_from is not None):
        raise ValueError("batch > 1 or workers: not with rollouts_per_sample, reevaluate_every, record or "
                         "resume_from (not built yet)")
    point = None
    if resume_from is not None:
        point = load_resume_point(resume_from)
        seed = point.seed
    coupled = coupling is not None and coupling is not False
    if point is not None and (point.coupling is not None) != coupled:
        raise ValueError(f"resume_from: {resume_from} is a {'coupled' if point.coupling else 'plain'} "
                         f"DMP's run; resume it {'with' if point.coupling else 'without'} coupling=")
    if catch is None:
        settings = point.catch if point is not None else catch_settings("none" if coupled else "model")
    else:
        settings = catch_settings(catch)
        if point is not None:
            check_resumed_catch(point, settings)
    if coupled and settings.active:
        raise ValueError("coupling and catch together: learned coupling gains and the model-based catch are "
                         "two ways of closing the loop; pass catch='none' to learn coupling gains")
    if coupled:
        if options.get("credit") == "time":
            raise ValueError("coupling: not with credit='time' (the gains have no time credit)")
        if point is not None:
            dmp = _resumed_coupled_policy(dmp, coupling, point.coupling)
        else:
            dmp = initial_coupled_policy(dmp, coupling)
        options["coupling_sigma"] = float(_coupling_spec(coupling).get("sigma", DEFAULT_COUPLING_SIGMA))
    robot = DirectRobot(sim)
    rng = np.random.default_rng(seed)
    optimizer, recorded = cls.for_learning(dmp=dmp, rng=rng, sim=robot.sim, **options)
    if settings.active and not cls.in_episode:
        dmp = CatchingPolicy(dmp, settings)
    if point is not None:
        resume_optimizer(optimizer, point)
        if point.n_episodes > episodes:
            raise ValueError(f"episodes = {episodes}, but {resume_from} already holds "
                             f"{point.n_episodes} episodes")
    done = 0 if point is None else point.n_episodes
    writer = None if record is None else ResumeWriter(record, seed=seed, algorithm=algorithm,
                                                     options=recorded, parent=point,
                                                     coupled_policy=dmp if coupled else None,
                                                     catch=settings if not cls.in_episode else None)
    rollouts = None
    try:
        loop = LearningLoop(robot, dmp, optimizer, robot.cup_geometry, on_episode=on_episode,
                            crossing_offset=crossing_offset, first_index=done,
                            rollouts_per_sample=rollouts_per_sample, reevaluate_every=reevaluate_every)
        if batch > 1 or workers is not None:
            rollouts = rollouts_for(workers, robot)
        while rollouts is not None and len(loop.logs) < episodes:
            loop.step_batch(min(batch, episodes - len(loop.logs)), rollouts)
        while len(loop.logs) < episodes - done:
            loop.rollouts_per_sample = min(rollouts_per_sample, episodes - done - len(loop.logs))
            log = loop.step()
            if writer is not None:
                writer.write_state(log, optimizer)
        evaluation = loop.evaluate_mean() if evaluate_final else None
    finally:
        if writer is not None:
            writer.close()
        if rollouts is not None:
            rollouts.close()
    history = loop.history(evaluation, seed, algorithm, recorded)
    return history if point is None else point.merged(history)
