"""Sweep jobs over ROS (:func:`ballcup_ros.scale.sweep.run_sweep`): a learner run on topics in a
Ray worker, on a ROS domain of the job's own, so that runs side by side on one machine never
hear each other. No rclpy in this process: the learner runs as a child."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ballcup_ros.ros.dds import apply_dds_defaults, claim_domain_id, release_domain_id

__all__ = ["learner_job", "learner_run"]


def learner_job(seed: int, episodes: int, timeout: float = 3600.0, **parameters) -> dict:
    """The job of one ``learner`` run: its seed, episodes and further learner parameters
    (``batch=2``, ``algorithm="fd"``, ...; the embedded simulated robot)."""
    return {"seed": int(seed), "episodes": int(episodes), "timeout": float(timeout), "parameters": dict(parameters)}


def _ros_value(v) -> str:
    return ("true" if v else "false") if isinstance(v, bool) else str(v)


def learner_run(job: dict) -> dict:
    """Run ``python -m ballcup_ros learner`` for ``job`` (:func:`learner_job`) on a ROS domain
    claimed for it (loopback DDS), and summarise its history.

    Returns
    -------
    dict
        ``returns``, ``successes``, ``first_catch``, ``regular_success``, ``final_weights``,
        ``evaluation`` (history.json's), ``domain`` (the ROS_DOMAIN_ID it ran on) and ``wall_time`` (s).

    Raises
    ------
    RuntimeError
        The learner exited non-zero (its last output in the message).
    """
    domain = claim_domain_id()
    t0 = time.perf_counter()
    try:
        env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
        apply_dds_defaults(env, announce=False)
        env["ROS_DOMAIN_ID"] = str(domain)
        with tempfile.TemporaryDirectory(prefix="learner-job-") as out:
            params = {"seed": job["seed"], "episodes": job["episodes"], "output_dir": out, **job.get("parameters", {})}
            argv = [sys.executable, "-m", "ballcup_ros", "learner", "--ros-args"]
            for k, v in params.items():
                argv += ["-p", f"{k}:={_ros_value(v)}"]
            proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=job.get("timeout", 3600.0),
                                  stdin=subprocess.DEVNULL)
            if proc.returncode != 0:
                raise RuntimeError(f"learner exited {proc.returncode}: {(proc.stderr or proc.stdout)[-2000:]}")
            (path,) = Path(out).glob("*/history.json")
            history = json.loads(path.read_text())
    finally:
        release_domain_id(domain)
    keep = ("returns", "successes", "first_catch", "regular_success", "final_weights", "evaluation")
    return {**{k: history.get(k) for k in keep}, "domain": domain, "wall_time": time.perf_counter() - t0}
