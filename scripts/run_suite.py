#!/usr/bin/env python3
"""Run the test suite in its tiers (``make test``, ``make test-fast``).

``make test`` (the whole suite, what CI runs) is two pytest runs:

1. every test not marked ``realtime``, on ``--workers`` pytest-xdist workers (default: one per
   CPU), each worker with a ROS domain of its own (test/conftest.py claims one per session),
   each test file on one worker in its order (its module fixtures - a graph, a learner run -
   made once);
2. the ``realtime`` tests, one at a time in one process, with nothing else running: their
   outcome depends on the host keeping a wall-clock rate.

``make test-fast`` runs the fast tier alone: no ROS process, no other process, no real-time
loop (test/_tiers.py holds tests to it), on the same workers.

Both phases run even when the first fails; the exit status is the worse of the two. Each prints
pytest's 25 slowest durations; the last lines give each phase's wall time. The first line gives the
host's load and its speed (a fixed Python loop's time): durations compare only at the same speed.

usage: scripts/run_suite.py [--fast] [--workers N] [pytest arguments ...]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "test"))
from _tiers import FAST_TIER  # noqa: E402

#: pytest's exit status when a selection holds no test (e.g. -k matching only real-time tests)
NO_TESTS = 5


def _pytest(args: list[str]) -> tuple[int, float]:
    t0 = time.monotonic()
    code = subprocess.call([sys.executable, "-m", "pytest", *args], cwd=REPO)
    return code, time.monotonic() - t0


def _minutes(seconds: float) -> str:
    return f"{int(seconds // 60)}:{seconds % 60:04.1f}"


def _reference_loop() -> float:
    """Seconds this host takes for a fixed pure-Python loop (10 million additions, under a second): the
    suite's durations of two runs or machines compare only at the same speed."""
    t0 = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - t0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fast", action="store_true", help="the fast tier only")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="pytest-xdist workers of the parallel phase (default: the CPUs)")
    opts, extra = parser.parse_known_args(argv)
    if opts.workers < 1:
        parser.error(f"--workers must be >= 1, got {opts.workers}")
    parallel = ["-n", str(opts.workers), "--dist", "loadfile"] if opts.workers > 1 else ["-p", "no:xdist"]
    print(f"[run_suite] host: load average {os.getloadavg()[0]:.2f}, reference loop {_reference_loop():.2f} s",
          flush=True)
    if opts.fast:
        code, took = _pytest([*parallel, "-m", FAST_TIER, *extra])
        print(f"[run_suite] fast tier: {_minutes(took)} on {opts.workers} worker(s), exit {code}", flush=True)
        return code
    first, t1 = _pytest([*parallel, "-m", "not realtime", *extra])
    second, t2 = _pytest(["-p", "no:xdist", "-m", "realtime", *extra])
    print(f"[run_suite] parallel phase {_minutes(t1)} on {opts.workers} worker(s) (exit {first}), "
          f"real-time phase {_minutes(t2)} alone (exit {second}); whole suite {_minutes(t1 + t2)}", flush=True)
    if first == second == NO_TESTS:
        return NO_TESTS
    return max(0 if c == NO_TESTS else c for c in (first, second))


if __name__ == "__main__":
    sys.exit(main())
