"""What an episode costs in each Gymnasium environment, side by side in one run.

    .venv/bin/python benchmarks/bench_gym.py [--episodes 5] [--quick]

Times, on the shipped DMP (the imitated weights, action 0): ``rollout()`` (the direct episode
the learner's ``learn()`` runs, the reference), ``BallInCup-v0`` (episodic, one step per
movement), ``BallInCupStep-v0`` (one step per 2 ms control tick: acceleration control, the DMP
residual variant with zero actions, and torque control with gravity-compensating torques) and
``BallInCupRos-v0`` and ``BallInCupStepRos-v0`` (episodic and step-based over ROS 2 topics, the
lockstep sim composed in this process on a private DDS domain). Reports wall time per episode, the ratio to ``rollout()``, and for the
step environments the time per step.

Writes docs/gymnasium_cost.json and the table between the markers in docs/gymnasium.md.
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _episodes(run_one, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        steps = run_one()
        out.append((time.perf_counter() - t0, steps))
    return out


def measure(n: int) -> dict:
    import gymnasium as gym

    import ballcup_ros.envs  # noqa: F401
    from ballcup_ros.task.episode import default_dmp, rollout

    dmp = default_dmp()
    rows = {}

    def direct():
        rollout(dmp)
        return 1
    rows["rollout() (learn's episode)"] = _episodes(direct, n)

    episodic = gym.make("ballcup_ros/BallInCup-v0")
    zero = np.zeros(episodic.action_space.shape)

    def one_movement(env=episodic):
        env.reset()
        env.step(zero)
        return 1
    rows["BallInCup-v0 (episodic)"] = _episodes(one_movement, n)

    def stepped(env, action_of):
        def run():
            obs, _ = env.reset()
            steps = 0
            while True:
                obs, _, terminated, truncated, _ = env.step(action_of(env, obs))
                steps += 1
                if terminated or truncated:
                    return steps
        return run

    acc = gym.make("ballcup_ros/BallInCupStep-v0")
    rows["BallInCupStep-v0, acceleration 0"] = _episodes(stepped(acc, lambda e, o: np.zeros(7)), n)
    res = gym.make("ballcup_ros/BallInCupStep-v0", residual=True)
    rows["BallInCupStep-v0, residual 0 (the DMP)"] = _episodes(stepped(res, lambda e, o: np.zeros(7)), n)
    tor = gym.make("ballcup_ros/BallInCupStep-v0", control="torque")

    def gravity(env, obs):
        return env.unwrapped.controller.gravity(obs[:7])
    rows["BallInCupStep-v0, torque (gravity)"] = _episodes(stepped(tor, gravity), n)

    ros = gym.make("ballcup_ros/BallInCupRos-v0")
    rows["BallInCupRos-v0 (episodic, topics, lockstep)"] = _episodes(
        lambda env=ros: (env.reset(), env.step(zero), 1)[-1], n)
    ros.close()
    step_ros = gym.make("ballcup_ros/BallInCupStepRos-v0", residual=True)
    rows["BallInCupStepRos-v0, residual 0 (topics, lockstep)"] = _episodes(
        stepped(step_ros, lambda e, o: np.zeros(7)), n)
    step_ros.close()

    out = {}
    base = float(np.median([t for t, _ in rows["rollout() (learn's episode)"]]))
    for name, samples in rows.items():
        times = [t for t, _ in samples]
        steps = [s for _, s in samples]
        med = float(np.median(times))
        out[name] = {"episode_s": med, "ratio_to_rollout": med / base, "steps": int(np.median(steps)),
                     "step_ms": 1e3 * med / float(np.median(steps)), "samples_s": times}
    return out


def table(results: dict) -> str:
    lines = ["| environment | wall time per episode | x rollout() | steps per episode | per step |",
             "|---|---|---|---|---|"]
    for name, r in results.items():
        per_step = f"{r['step_ms']:.3f} ms" if r["steps"] > 1 else "-"
        lines.append(f"| {name} | {r['episode_s']:.3f} s | {r['ratio_to_rollout']:.2f} | {r['steps']} | {per_step} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=5, help="episodes per environment (median reported)")
    ap.add_argument("--quick", action="store_true", help="1 episode each, no docs written")
    ap.add_argument("--out", type=Path, default=ROOT / "docs")
    args = ap.parse_args()
    n = 1 if args.quick else args.episodes
    t0 = time.monotonic()
    results = measure(n)
    text = table(results)
    print(text)
    if args.quick:
        return 0
    stamp = dt.date.today().isoformat()
    (args.out / "gymnasium_cost.json").write_text(json.dumps(
        {"date": stamp, "episodes": n, "wall_s": time.monotonic() - t0, "results": results}, indent=1))
    page = args.out / "gymnasium.md"
    begin, end = "<!-- bench_gym:begin -->", "<!-- bench_gym:end -->"
    block = (f"{begin}\n{text}\n\nMedian of {n} episodes each, measured {stamp} on 2 cores with "
             f"`.venv/bin/python benchmarks/bench_gym.py` ({time.monotonic() - t0:.0f} s).\n{end}")
    body = page.read_text()
    page.write_text(re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, body, flags=re.S))
    return 0


if __name__ == "__main__":
    sys.exit(main())
