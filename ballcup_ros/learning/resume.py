"""Resume and warm start: a learning run continued from the bag of an earlier one (no rclpy).

After every learning episode (after the optimizer's ``tell``) the learner node and
``learn(record=...)`` write an MCAP metadata record ``state``:

=============  ==========================================================================
key            value (str)
=============  ==========================================================================
index          0-based index of the episode just told
n_episodes     episodes told so far (index + 1)
return         the episode's return (JSON float)
success        JSON bool
state          JSON of ``EpisodicOptimizer.state_dict()``: mean, the importance-sampling
               memory of best rollouts (PoWER), exploration sigma, the Generator's
               ``bit_generator.state``, the episode count, the options
=============  ==========================================================================

A run of a perceptually coupled DMP (``learn(coupling=...)``) writes, before its first state, a
record ``coupling`` (``n_basis``: the gains' phase basis functions; ``expected``: JSON of the
expected perception, (n_ticks, 6), exact floats): what the optimizer's parameter vector means
beyond the weights. A resumed run takes it from there (it is measured on the robot, not
recomputed), and resumes coupled runs only as coupled runs.

A run with the model-based catch (``learn(catch=...)``, the learner's ``catch.*``) writes a record
``catch``: its settings (``catch.<name>``: JSON values). The policy is the DMP *and* its catch, so a
run resumes only with the same catch; a bag without the record was learned without one
(``catch: none``).

A resumed run's bag starts with a record ``resumed`` (``parent``: the parent bag,
``n_episodes``: k, ``returns`` / ``successes``: JSON lists of the k episodes before), so a
resumed run can itself be resumed and its history is whole.

Resuming from a bag whose last ``state`` record says k episodes: a fresh optimizer, built
with the same options, loads that state and the run continues with episode k + 1. Because
the state holds the Generator's state *after* episode k's ``tell`` (``ask`` draws nothing
else), the continued run asks exactly the parameters the uninterrupted run asked: on the
deterministic simulator the returns and weights are identical. An episode recorded after
the last ``state`` record (the writer was killed between the two records) is simply run
again - with the same parameters.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

import numpy as np

from ballcup_ros.io.bag import BagError, BagReader, BagWriter
from ballcup_ros.learning.policy_search import _plain
from ballcup_ros.task.catch.settings import CATCH_RECORD, settings_from_record, settings_record

__all__ = ["STATE_RECORD", "RESUMED_RECORD", "COUPLING_RECORD", "CATCH_RECORD", "coupling_record", "catch_record",
           "ResumePoint", "ResumeError", "state_record", "resumed_record", "load_resume_point", "resume_optimizer",
           "check_resumed_catch", "ResumeWriter"]

STATE_RECORD = "state"
RESUMED_RECORD = "resumed"
COUPLING_RECORD = "coupling"


class ResumeError(BagError):
    """A bag cannot be resumed from: no ``state`` records, gaps, another algorithm."""
def state_record(log, optimizer) -> dict[str, str]:
    """The ``state`` metadata record after ``optimizer.tell`` of the episode ``log``
    (an :class:`ballcup_ros.learning.loop.EpisodeLog`)."""
    return {"index": str(log.index), "n_episodes": str(optimizer.n_episodes),
            "return": json.dumps(float(log.reward)), "success": json.dumps(bool(log.success)),
            "state": json.dumps(optimizer.state_dict())}


#: the ``catch`` metadata record of a run's catch settings (a CatchSettings)
catch_record = settings_record


def coupling_record(policy) -> dict[str, str]:
    """The ``coupling`` metadata record of a coupled policy (:class:`ballcup_ros.task.coupled.CoupledPolicy`)."""
    return {"n_basis": str(policy.gains.shape[2]),
            "expected": json.dumps(np.asarray(policy.expected, dtype=float).tolist())}


@dataclass
class ResumePoint:
    """Where a recorded run stands.

    Attributes
    ----------
    bag : pathlib.Path
    n_episodes : int
        Learning episodes done (k).
    state : dict
        The optimizer's ``state_dict`` after episode k.
    returns : list of float
        The k returns, in order.
    successes : list of bool
    seed : int or None
    algorithm : str
    bag_metadata : dict
        The parent's ``bag`` record (seed, algorithm, options, dmp_file, ...).
    damage : str or None
        The parent bag's damage report (a killed run's bag is damaged).
    coupling : dict or None
        A coupled run's ``{"n_basis": int, "expected": ndarray (n_ticks, 6)}``; None for a plain one.
    catch : CatchSettings
        The catch the run learned with (``catch: none`` for a bag without a ``catch`` record).
    """

    bag: Path
    n_episodes: int
    state: dict
    returns: list
    successes: list
    seed: Optional[int]
    algorithm: str
    bag_metadata: dict
    damage: Optional[str]
    coupling: Optional[dict] = None
    catch: Optional[object] = None

    def merged(self, history):
        """``history`` of the continued run with the k earlier episodes put in front."""
        return replace(history,
                       returns=np.concatenate([np.asarray(self.returns, dtype=float),
                                               np.asarray(history.returns, dtype=float)]),
                       successes=np.concatenate([np.asarray(self.successes, dtype=bool),
                                                 np.asarray(history.successes, dtype=bool)]))


def resumed_record(point: ResumePoint) -> dict[str, str]:
    """The ``resumed`` metadata record a continued run writes first."""
    return {"parent": str(point.bag), "n_episodes": str(point.n_episodes),
            "returns": json.dumps([float(r) for r in point.returns]),
            "successes": json.dumps([bool(s) for s in point.successes]),
            "parent_damage": point.damage or ""}


def load_resume_point(path: str | os.PathLike) -> ResumePoint:
    """Read where the run recorded in ``path`` (the bag's folder or its .mcap file) stands
    (damaged bags too: a killed run).

    Raises
    ------
    ResumeError
        No ``state`` record; records not consecutive; a state that disagrees with its record.
    BagError
        Not a bag.
    """
    path = Path(path)
    reader = BagReader(path)
    bag_meta = dict(reader.metadata("bag")[0][1]) if reader.metadata("bag") else {}
    returns: list = []
    successes: list = []
    first = 0
    resumed = reader.metadata(RESUMED_RECORD)
    if resumed:
        v = resumed[0][1]
        returns = [float(x) for x in json.loads(v["returns"])]
        successes = [bool(x) for x in json.loads(v["successes"])]
        first = int(v["n_episodes"])
    states = reader.metadata(STATE_RECORD)
    if not states and not resumed:
        extra = f" (bag damaged: {reader.damage})" if reader.damage else ""
        raise ResumeError(f"{path}: no '{STATE_RECORD}' metadata records: not a learning run "
                          f"recorded with the optimizer's state{extra}")
    state = None
    for i, (_, v) in enumerate(states):
        index = int(v["index"])
        if index != first + i:
            raise ResumeError(f"{path}: '{STATE_RECORD}' record {i} is of episode index "
                              f"{index}, expected {first + i}")
        returns.append(float(json.loads(v["return"])))
        successes.append(bool(json.loads(v["success"])))
        state = v["state"]
    if state is None:       # a resumed bag killed before its first episode
        raise ResumeError(f"{path}: no '{STATE_RECORD}' record after its resume point; "
                          f"resume from its parent {resumed[0][1].get('parent')!r}")
    state = json.loads(state)
    if int(state.get("n_episodes", -1)) != len(returns):
        raise ResumeError(f"{path}: the last state has n_episodes = {state.get('n_episodes')}, "
                          f"but {len(returns)} episodes are recorded")
    seed = bag_meta.get("seed")
    coupling = None
    if reader.metadata(COUPLING_RECORD):
        v = reader.metadata(COUPLING_RECORD)[0][1]
        coupling = {"n_basis": int(v["n_basis"]), "expected": np.asarray(json.loads(v["expected"]), dtype=float)}
    records = reader.metadata(CATCH_RECORD)
    catch = settings_from_record(records[0][1] if records else None)
    return ResumePoint(bag=path, n_episodes=len(returns), state=state, returns=returns,
                       successes=successes, seed=int(seed) if seed not in (None, "", "None")
                       else None, algorithm=str(state.get("algorithm")),
                       bag_metadata=bag_meta, damage=reader.damage, coupling=coupling, catch=catch)


def check_resumed_catch(point: ResumePoint, settings) -> None:
    """ResumeError unless ``settings`` are the catch ``point``'s run learned with."""
    if settings.as_parameters() != point.catch.as_parameters():
        mine, theirs = settings.as_parameters(), point.catch.as_parameters()
        differ = sorted(k for k in mine if mine[k] != theirs[k])
        raise ResumeError(f"cannot resume {point.bag} with another catch: it was learned with catch.mode "
                          f"{point.catch.mode!r}" + (f" (differing: {', '.join(f'{k} {theirs[k]!r} -> {mine[k]!r}' for k in differ)})"
                                                     if differ else "") + "; resume it with its own catch settings")


def resume_optimizer(optimizer, point: ResumePoint) -> None:
    """Load ``point``'s state into ``optimizer`` (made with the same algorithm and options).

    Raises
    ------
    ResumeError
        Another algorithm, parameter count or options (named by ``load_state_dict``).
    """
    try:
        optimizer.load_state_dict(point.state)
    except ValueError as exc:
        raise ResumeError(f"cannot resume from {point.bag}: {exc}") from None


class ResumeWriter:
    """The ``state`` records of a direct-path run (``learn(record=...)``) in an MCAP file:
    a ``bag`` record (seed, algorithm, options, parent), a ``resumed`` record when continuing
    one, then one ``state`` record per episode, each flushed before the next episode."""

    def __init__(self, path: str | os.PathLike, *, seed, algorithm: str, options: dict,
                 parent: ResumePoint | None = None, coupled_policy=None, catch=None):
        meta = {"seed": str(seed), "algorithm": algorithm,
                "options": json.dumps(_plain(options)), "transport": "direct"}
        if parent is not None:
            meta.update(parent=str(parent.bag), resumed_at=str(parent.n_episodes))
        self.writer = BagWriter(path, metadata=meta)
        if coupled_policy is not None:
            self.writer.write_metadata(COUPLING_RECORD, coupling_record(coupled_policy))
        if catch is not None and catch.active:
            self.writer.write_metadata(CATCH_RECORD, catch_record(catch))
        if parent is not None:
            self.writer.write_metadata(RESUMED_RECORD, resumed_record(parent))

    def write_state(self, log, optimizer) -> None:
        self.writer.write_metadata(STATE_RECORD, state_record(log, optimizer))

    def close(self) -> None:
        self.writer.close()
