"""How fast ``replay`` answers on a whole run's bag: list, info, and the start of playing one episode.

    .venv/bin/python benchmarks/bench_replay.py [--bag runs/<run>/episodes] [--episode 50] [--repeats 3]

The bag: ``--bag``, else the newest run folder under ``runs/`` (``make run``: 100 episodes and the
final evaluation). Per repetition, interleaved: ``replay list:=true`` and ``info:=true`` from the
command's start to its exit; ``replay episode:=<n>`` (rate 1, start_delay 0.5 s as shipped) from
the command's start to its ``[replay] episode <n>`` line (its first message is being published),
then stopped. Beside them, in this process, the time to the first message of that episode
through the summary's chunk and metadata indexes (what play does) and through reading every
chunk checked at open (``BagReader(verify=True)``, what play did). Each target (2 s) is said met,
or missed by how much. Writes docs/replay_speed.json.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from _timing import machine  # noqa: E402

TARGET_S = 2.0


def _newest_run() -> Path:
    runs = sorted((p for p in (ROOT / "runs").glob("*-seed*") if (p / "episodes").is_dir()),
                  key=lambda p: p.stat().st_mtime)
    if not runs:
        raise SystemExit("no run folder under runs/: make run (or give --bag)")
    return runs[-1] / "episodes"


def _command(bag: Path, *params: str) -> list[str]:
    return [sys.executable, "-m", "ballcup_ros", "replay", "--ros-args", "-p", f"bag:={bag}",
            *[a for p in params for a in ("-p", p)]]


def _until_exit(argv) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, timeout=600)
    return time.perf_counter() - t0


def _until_line(argv, line: str) -> float:
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        for text in proc.stdout:
            if text.startswith(line):
                return time.perf_counter() - t0
        raise RuntimeError(f"replay ended without {line!r} (exit {proc.wait()})")
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def _first_message(bag: Path, episode: int, verify: bool) -> float:
    from ballcup_ros.io import replay
    from ballcup_ros.io.bag import BagReader
    t0 = time.perf_counter()
    reader = BagReader(bag, verify=verify)
    chosen = replay.select(replay.list_episodes(reader), str(episode))
    next(iter(replay.episode_messages(reader, chosen, on_damage=lambda what: None)))
    return time.perf_counter() - t0


def _verdict(seconds: float) -> str:
    return "met" if seconds <= TARGET_S else f"missed by {seconds - TARGET_S:.2f} s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", type=Path, default=None)
    ap.add_argument("--episode", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    from ballcup_ros.ros.dds import apply_dds_defaults
    apply_dds_defaults(private_domain=True)
    bag = args.bag or _newest_run()
    times = {k: [] for k in ("list", "info", "play", "first message, indexed", "first message, all chunks checked")}
    for _ in range(args.repeats):
        times["list"].append(_until_exit(_command(bag, "list:=true")))
        times["info"].append(_until_exit(_command(bag, "info:=true")))
        times["play"].append(_until_line(_command(bag, f"episode:={args.episode}"), f"[replay] episode {args.episode}"))
        times["first message, indexed"].append(_first_message(bag, args.episode, verify=False))
        times["first message, all chunks checked"].append(_first_message(bag, args.episode, verify=True))
    med = {k: round(statistics.median(v), 3) for k, v in times.items()}
    from ballcup_ros.io.bag import BagReader
    reader = BagReader(bag)
    out = {"machine": machine(), "command": "benchmarks/bench_replay.py " + " ".join(argv or sys.argv[1:]),
           "bag_mib": round(reader.path.stat().st_size / 2**20, 1), "episodes": len(reader.metadata("episode")),
           "chunks": reader.chunk_count, "episode_played": args.episode, "repeats": args.repeats,
           "median_s": med, "all_s": {k: [round(x, 3) for x in v] for k, v in times.items()},
           "target_s": TARGET_S, "verdict": {k: _verdict(med[k]) for k in ("list", "info", "play")},
           "indexed_over_all_chunks": round(med["first message, indexed"] / med["first message, all chunks checked"], 4)}
    (ROOT / "docs" / "replay_speed.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
