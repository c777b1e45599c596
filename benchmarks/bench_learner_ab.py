"""The learner as users run it (``python -m ballcup_ros learner``: embedded sim, every topic
recorded, live view off), two revisions side by side: runs of each, interleaved, so that the
machine's noise hits both alike; seconds per episode from each run's last progress line.

Each revision is checked out into a temporary git worktree and run from there (PYTHONPATH), on
a private ROS domain each (the learner's own self-contained defaults). Writes
docs/speed_learner_ab.json and prints a table.

usage: python benchmarks/bench_learner_ab.py REV_A REV_B [--rounds 3] [--episodes 6]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine, median  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "speed_learner_ab.json"
PER_EPISODE = re.compile(r"(\d+\.\d+) s/episode")


def checkout(rev: str, where: Path) -> Path:
    path = where / rev.replace("/", "_")
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-f", str(path), rev],
                   check=True, capture_output=True)
    return path


def run_learner(tree: Path, episodes: int, out: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("ROS_DOMAIN_ID", None)                  # the learner claims a private one
    proc = subprocess.run([sys.executable, "-m", "ballcup_ros", "learner", "--ros-args",
                           "-p", f"episodes:={episodes}", "-p", f"output_dir:={out}",
                           "-p", "evaluate_final:=false"],
                          env=env, cwd=tree, capture_output=True, text=True, timeout=1200)
    found = PER_EPISODE.findall(proc.stdout)
    if proc.returncode != 0 or not found:
        raise RuntimeError(f"learner of {tree} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return float(found[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("revs", nargs=2)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=6)
    args = ap.parse_args(argv)
    # by commit, so that the figures keep naming what ran ("HEAD" moves on)
    args.revs = [subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", rev], check=True,
                                capture_output=True, text=True).stdout.strip() for rev in args.revs]
    tmp = Path(tempfile.mkdtemp(prefix="bench_learner_ab-"))
    trees = {}
    try:
        for rev in args.revs:
            trees[rev] = checkout(rev, tmp)
        per: dict[str, list[float]] = {rev: [] for rev in args.revs}
        for k in range(args.rounds):
            order = args.revs if k % 2 == 0 else args.revs[::-1]
            for rev in order:
                per[rev].append(run_learner(trees[rev], args.episodes, tmp / f"out-{rev}-{k}"))
                print(f"round {k + 1}: {rev} {per[rev][-1]:.2f} s/episode", flush=True)
    finally:
        for path in trees.values():
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(path)],
                           capture_output=True)
    a, b = args.revs
    result = {"machine": machine(), "episodes": args.episodes, "rounds": args.rounds,
              "command": "python benchmarks/bench_learner_ab.py " + " ".join(argv or sys.argv[1:]),
              "s_per_episode": per, "median": {r: median(v) for r, v in per.items()},
              "speedup_b_over_a": median(per[a]) / median(per[b])}
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"| revision | s per episode (median of {args.rounds}) | runs |\n|---|---|---|")
    for rev in args.revs:
        print(f"| {rev} | {median(per[rev]):.2f} | {', '.join(f'{x:.2f}' for x in per[rev])} |")
    print(f"{b} is {result['speedup_b_over_a']:.2f}x as fast as {a}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
