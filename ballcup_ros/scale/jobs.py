"""Sweep jobs of the studies, as module-level functions a Ray worker imports (no rclpy)."""
from __future__ import annotations

import time

__all__ = ["learning_job", "learning_run"]


def learning_job(algorithm: str, seed: int, episodes: int, **options) -> dict:
    """The job of one learning run: JSON data, the key of its result in a sweep's journal."""
    return {"algorithm": algorithm, "seed": int(seed), "episodes": int(episodes), "options": dict(options)}


def learning_run(job: dict) -> dict:
    """``learn(episodes, seed, algorithm, **options)`` on the direct path, summarised.

    Parameters
    ----------
    job : dict
        ``{"algorithm": str, "seed": int, "episodes": int, "options": dict}`` (:func:`learning_job`);
        ``options`` are :func:`ballcup_ros.learning.loop.learn`'s keyword arguments.

    Returns
    -------
    dict
        ``returns`` and ``successes`` (one per episode), ``first_catch``, ``regular_success``
        (episode numbers or None), ``weights`` ((n_joints, n_basis) nested lists, the final mean
        policy; None for SARSA), the final evaluation's ``final_return``, ``final_success``,
        ``final_miss`` (None when not evaluated), ``crossing_offset``, ``recorded_options`` (what
        the run recorded) and ``wall_time`` (s; the one field that differs between runs).
    """
    from ballcup_ros.learning.loop import learn
    t0 = time.perf_counter()
    h = learn(episodes=job["episodes"], seed=job["seed"], algorithm=job["algorithm"], **job.get("options", {}))
    ev = h.evaluation
    weights = None if h.policy is None else h.weights.tolist()
    return {"returns": h.returns.tolist(), "successes": [int(s) for s in h.successes],
            "first_catch": h.first_catch, "regular_success": h.regular_success, "weights": weights,
            "final_return": None if ev is None else float(ev.reward),
            "final_success": None if ev is None else bool(ev.success),
            "final_miss": None if ev is None or ev.miss_distance is None else float(ev.miss_distance),
            "crossing_offset": h.crossing_offset, "recorded_options": h.options,
            "wall_time": time.perf_counter() - t0}
