"""Soak: many learning episodes in one process, through the direct path and over topics, with no
failure and no memory growth.

    .venv/bin/python benchmarks/bench_soak.py [--direct 1000] [--topics 200]

Runs PoWER (the learner's defaults, seed 0) for ``--direct`` episodes on the direct path
(``DirectRobot``) and for ``--topics`` episodes over real ROS 2 topics (sim, torque and dmp
composed in this process with a ``RosRobot`` client, as ``learner`` does with ``use_sim:=true``),
sampling the resident set size (VmRSS) every 10 episodes. It reports failures (any exception
of an episode), aborted tries, rejected movements and the RSS slope (least squares over the
second half of the run, after the warm-up) in MB per 100 episodes, and writes them into the
``soak`` section of docs/reliability.md (and docs/soak.json).

The test suite runs a short soak through :func:`soak_direct` and :func:`soak_topics`
(test/test_faults.py).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
from ballcup_ros.robot.description import robot_description

ROOT = Path(__file__).resolve().parents[1]


def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _slope(samples) -> float:
    """MB per 100 episodes over the second half of ``samples`` [(episode, MB)]."""
    half = samples[len(samples) // 2:]
    if len(half) < 2:
        return float("nan")
    x, y = np.array(half, dtype=float).T
    return float(np.polyfit(x, y, 1)[0] * 100)


def _soak(loop, n: int, every: int = 10) -> dict:
    failures, aborted, rejected, samples = [], [0], 0, [(0, rss_mb())]
    loop.on_abort = lambda *_: aborted.__setitem__(0, aborted[0] + 1)
    t0 = time.perf_counter()
    done = 0
    for i in range(n):
        try:
            log = loop.step()
            rejected += log.rejected is not None
            done += 1
        except Exception as exc:  # noqa: BLE001 - a soak counts every failure
            failures.append(f"episode {i}: {type(exc).__name__}: {exc}")
        if (i + 1) % every == 0:
            samples.append((i + 1, rss_mb()))
    wall = time.perf_counter() - t0
    return {"episodes": n, "completed": done, "failures": failures, "aborted_tries": aborted[0],
            "rejected": rejected, "rss_mb": samples, "rss_start_mb": samples[0][1],
            "rss_end_mb": samples[-1][1], "rss_slope_mb_per_100": _slope(samples),
            "wall_s": wall, "s_per_episode": wall / max(n, 1)}


def _optimizer(dmp, seed: int):
    from ballcup_ros.learning.loop import optimizer_options
    from ballcup_ros.learning.policy_search import make_optimizer
    return make_optimizer("power", dmp.weights_flat, np.random.default_rng(seed),
                          **optimizer_options("power", dmp, {}))


def soak_direct(n: int, seed: int = 0) -> dict:
    """``n`` PoWER episodes through DirectRobot; see the module docstring for the result."""
    from ballcup_ros.task.episode import DirectRobot, default_dmp
    from ballcup_ros.learning.loop import LearningLoop
    dmp = default_dmp()
    robot = DirectRobot()
    loop = LearningLoop(robot, dmp, _optimizer(dmp, seed), robot.cup_geometry)
    return _soak(loop, n)


def soak_topics(n: int, seed: int = 0, domain_id: int | None = None) -> dict:
    """``n`` PoWER episodes over topics (sim, torque, dmp composed in this process)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from ballcup_ros.task.episode import default_dmp
    from ballcup_ros.learning.loop import LearningLoop
    from ballcup_ros.ros.nodes import control_graph
    from ballcup_ros.ros.nodes.learner import _Robot
    from ballcup_ros.ros.clients.dmp_episode_client import RosRobot
    from ballcup_ros.ros.dds import apply_dds_defaults
    apply_dds_defaults(private_domain=True)
    ctx = Context()
    rclpy.init(args=["soak"], context=ctx, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes, executor = [], None
    try:
        nodes = [make(context=ctx) for make in control_graph.factories()]
        client = rclpy.create_node("soak_client", context=ctx)
        nodes.append(client)
        executor = EventsExecutor(context=ctx)
        for node in nodes:
            executor.add_node(node)
        dmp = default_dmp()
        ros = RosRobot(client, executor, robot_description().joint_names, dmp.n_basis, dmp.dt)
        ros.wait_for_robot(20)
        robot = _Robot(ros, 20.0, lambda *_: None, gap_limit=0.1)
        loop = LearningLoop(robot, dmp, _optimizer(dmp, seed), robot_description().cup,
                            weights_only=True)
        result = _soak(loop, n, every=5)
        result["robot_faults"] = dict(ros.faults)
        return result
    finally:
        for node in nodes:
            node.destroy_node()
        if executor is not None:      # else it keeps the nodes, and their DDS entities, alive
            executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)


def _section(direct: dict, topics: dict) -> str:
    def row(name, r):
        return (f"| {name} | {r['episodes']} | {r['completed']} | {len(r['failures'])} | "
                f"{r['aborted_tries']} | {r['rejected']} | {r['rss_start_mb']:.0f} -> {r['rss_end_mb']:.0f} | "
                f"{r['rss_slope_mb_per_100']:+.2f} | {r['s_per_episode']:.2f} |")
    lines = ["| path | episodes | completed | failures | aborted tries | rejected | RSS [MB] | "
             "RSS slope [MB / 100 episodes] | s / episode |",
             "|---|---|---|---|---|---|---|---|---|", row("direct (DirectRobot)", direct),
             row("over topics (composed graph)", topics), "",
             f"Measured {time.strftime('%Y-%m-%d')} with `benchmarks/bench_soak.py --direct "
             f"{direct['episodes']} --topics {topics['episodes']}` (one process, PoWER, seed 0; "
             "RSS slope: least squares over the second half of each run)."]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--direct", type=int, default=1000)
    ap.add_argument("--topics", type=int, default=200)
    args = ap.parse_args(argv)
    direct = soak_direct(args.direct)
    print(f"direct: {direct['completed']}/{direct['episodes']}, {len(direct['failures'])} failures, "
          f"RSS slope {direct['rss_slope_mb_per_100']:+.2f} MB/100", flush=True)
    topics = soak_topics(args.topics)
    print(f"topics: {topics['completed']}/{topics['episodes']}, {len(topics['failures'])} failures, "
          f"RSS slope {topics['rss_slope_mb_per_100']:+.2f} MB/100", flush=True)
    (ROOT / "docs" / "soak.json").write_text(json.dumps({"direct": direct, "topics": topics}, indent=1))
    doc = ROOT / "docs" / "reliability.md"
    text = doc.read_text() if doc.exists() else "<!-- soak:begin -->\n<!-- soak:end -->\n"
    text = re.sub(r"<!-- soak:begin -->.*<!-- soak:end -->",
                  lambda _m: "<!-- soak:begin -->\n" + _section(direct, topics) + "\n<!-- soak:end -->",
                  text, flags=re.S)
    doc.write_text(text)
    return 0 if not direct["failures"] and not topics["failures"] else 1


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
