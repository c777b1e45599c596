"""A batch of episodes on several robots over topics at once: robot ``i`` of the batch runs
policy ``i`` in a thread of its own, spinning its own executor (its nodes and its episode
client), so that K simulated robots - or K arms - move together while one learner waits."""
from __future__ import annotations

import threading
from typing import Sequence

__all__ = ["RobotBatch"]


class RobotBatch:
    """``run_many`` for :meth:`ballcup_ros.learning.loop.LearningLoop.step_batch` over K robots.

    Parameters
    ----------
    robots : sequence
        One object with ``run(policy) -> EpisodeRecord`` per robot (the learner's checked
        episode client of that robot); each runs in its own thread, so each must own its executor.
    namespaces : sequence of str
        Each robot's namespace, written into its records' ``info["robot"]``.
    """

    def __init__(self, robots: Sequence, namespaces: Sequence[str]):
        if len(robots) != len(namespaces) or not robots:
            raise ValueError(f"one namespace per robot, at least one robot: {len(robots)} robots, "
                             f"{len(namespaces)} namespaces")
        self.robots, self.namespaces = list(robots), list(namespaces)

    def run_many(self, policies: Sequence) -> list:
        """Policy ``i`` on robot ``i``, all at once; one outcome per policy, in order: the
        EpisodeRecord, or the exception its run raised (an abort, a refusal, an interrupt)."""
        if len(policies) > len(self.robots):
            raise ValueError(f"{len(policies)} policies for {len(self.robots)} robots")
        outcomes: list = [None] * len(policies)

        def work(i: int, policy) -> None:
            try:
                record = self.robots[i].run(policy)
                record.info["robot"] = self.namespaces[i]
                outcomes[i] = record
            except BaseException as exc:     # handed to the learning loop, which scores or raises it
                outcomes[i] = exc

        threads = [threading.Thread(target=work, args=(i, p), name=f"episode{self.namespaces[i].replace('/', '_')}",
                                    daemon=True) for i, p in enumerate(policies)]
        for t in threads:
            t.start()
        for t in threads:
            while t.is_alive():              # short joins: the main thread still takes signals
                t.join(timeout=0.1)
        return outcomes

    def close(self) -> None:
        pass
