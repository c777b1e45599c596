"""Where a batch of explored rollouts runs: one after another on the loop's own robot, or at
once on Ray actors that each own a simulator (no rclpy; Ray imported only by
:class:`RayRollouts`)."""
from __future__ import annotations

import os
from typing import Sequence

import numpy as np

__all__ = ["SerialRollouts", "RayRollouts", "rollouts_for"]


class SerialRollouts:
    """The batch's episodes in turn on ``robot`` (``robot.run(policy) -> EpisodeRecord``)."""

    def __init__(self, robot):
        self.robot = robot

    def run_many(self, policies: Sequence) -> list:
        """One outcome per policy, in order: an EpisodeRecord, or the exception its run raised."""
        out = []
        for policy in policies:
            try:
                out.append(self.robot.run(policy))
            except Exception as exc:         # scored by the loop (a refused movement, an abort)
                out.append(exc)
        return out

    def close(self) -> None:
        pass


class _SimulatedRobot:
    """A Ray actor: a DirectRobot on a simulator of its own."""

    def __init__(self, config, seed):
        from ballcup_ros.sim.simulator import BallCupSim
        from ballcup_ros.task.episode import DirectRobot
        self.robot = DirectRobot(BallCupSim(config, rng=np.random.default_rng(seed)))

    def run(self, policy):
        record = self.robot.run(policy)
        record.info["actor_pid"] = os.getpid()      # where it ran (the tests check that actors did)
        return record


class RayRollouts:
    """The batch's episodes on ``n_workers`` Ray actors, each a DirectRobot on its own
    :class:`~ballcup_ros.sim.simulator.BallCupSim` built from ``sim_config``: policy ``i`` of a
    batch on actor ``i mod n_workers`` (at once up to ``n_workers``, in turn beyond). Records
    carry ``info["actor_pid"]``.

    Parameters
    ----------
    n_workers : int
        Actors (>= 1), one CPU each; ValueError when Ray has fewer CPUs.
    sim_config : dict
        The simulator's configuration (``BallCupSim.config``).
    seed : int
        Actor ``i``'s simulator draws its perturbations from ``default_rng(seed + i)`` (a
        deterministic simulator draws none: its episodes equal the serial ones bit for bit).
    address : str, optional
        A Ray cluster to join; None starts a local Ray on loopback
        (:func:`ballcup_ros.common.local_ray.ray_session`) unless one runs already.
    """

    def __init__(self, n_workers: int, sim_config: dict, seed: int = 0, address=None):
        if isinstance(n_workers, bool) or not isinstance(n_workers, (int, np.integer)) or n_workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {n_workers!r}")
        import ray
        from ballcup_ros.common.local_ray import ray_session
        self._session = ray_session(address)
        self._session.__enter__()
        cpus = ray.cluster_resources().get("CPU", 0)
        if n_workers > cpus:                # the actors beyond the CPUs would never start
            self._session.__exit__(None, None, None)
            raise ValueError(f"workers = {n_workers}: Ray has {cpus:g} CPUs (one per actor)")
        actor = ray.remote(num_cpus=1)(_SimulatedRobot)
        self._actors = [actor.remote(sim_config, int(seed) + i) for i in range(int(n_workers))]
        self._ray = ray

    def run_many(self, policies: Sequence) -> list:
        refs = [self._actors[i % len(self._actors)].run.remote(p) for i, p in enumerate(policies)]
        out = []
        for ref in refs:
            try:
                out.append(self._ray.get(ref))
            except self._ray.exceptions.RayTaskError as exc:
                out.append(exc.as_instanceof_cause())    # TrajectoryRejected stays one
            except self._ray.exceptions.RayError as exc:  # an actor lost: this sample's outcome
                out.append(exc)
        return out

    def close(self) -> None:
        for a in self._actors:
            self._ray.kill(a)
        self._actors = []
        self._session.__exit__(None, None, None)


def rollouts_for(workers, robot):
    """``workers=None``: :class:`SerialRollouts` on ``robot``; an int: :class:`RayRollouts` with
    that many actors on ``robot.sim``'s configuration."""
    if workers is None:
        return SerialRollouts(robot)
    return RayRollouts(workers, robot.sim.config, seed=int(robot.sim.config.get("seed") or 0))
