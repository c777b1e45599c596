"""What the model-based catch costs, side by side in one run (interleaved repetitions, medians).

    .venv/bin/python benchmarks/bench_catch.py [--episodes 8] [--quick]

On the swing-up PoWER learns without a catch (``learn(100, seed=10, catch="none")``), on the
nominal simulator:

* the direct episode (``DirectRobot.run``) with the catch against the same DMP without it;
* the catch's own work in the ``dmp`` node's control tick over topics (``CatchingDMPSource.tick``,
  timed inside the node while the learner's episode client runs the episode on the lockstep graph
  composed in this process), median and 99th percentile over the movement's ticks;
* a learner episode over topics (``RosRobot.run``: reset, start, movement, settle, the record)
  with the dmp node's catch on against the same graph with ``catch.mode:=none``;
* the same swing-up on the sim's hardware-like mode (real time; joint states on the node's clock
  with jitter, motion capture at its own rate, late, best effort, lossy), the learner on the
  running graph at an exploration of ~0 (``--hardware`` episodes with the catch, as many without):
  catches, hand-offs, plans scaled back, reference-guard clips and the torque node's safety stops.

Writes docs/catch_cost.json and the table between the markers in docs/catch.md.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "test"))
from _timing import machine, table  # noqa: E402

DOCS = ROOT / "docs"
BEGIN, END = "<!-- bench_catch:begin -->", "<!-- bench_catch:end -->"


def swing_up():
    from ballcup_ros.motion.dmp import DMP
    fixture = ROOT / "test" / "fixtures" / "swing_up.yaml"      # learn(100, seed=10, catch="none").policy
    if fixture.is_file():
        return DMP.load(fixture)
    from ballcup_ros.learning.loop import learn
    return learn(100, seed=10, catch="none", evaluate_final=False).policy


def direct(dmp, n: int) -> dict:
    from ballcup_ros.task.catch import CatchingPolicy, catch_settings
    from ballcup_ros.task.episode import DirectRobot
    robot = DirectRobot()
    policy = CatchingPolicy(dmp, catch_settings())
    robot.run(dmp), robot.run(policy)                            # warm (kinematics, caches)
    plain, caught = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        robot.run(dmp)
        plain.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        robot.run(policy)
        caught.append(time.perf_counter() - t0)
    return {"plain_s": float(np.median(plain)), "catch_s": float(np.median(caught)),
            "ratio": float(np.median(caught) / np.median(plain))}


def over_topics(dmp, n: int) -> dict:
    from _graph import ComposedGraph
    from ballcup_ros.task.catch import catch_settings
    from ballcup_ros.task.catch import source as catch_source
    ticks: list[float] = []
    original = catch_source.CatchingDMPSource.tick

    def timed(self, obs):
        t0 = time.perf_counter()
        out = original(self, obs)
        ticks.append(time.perf_counter() - t0)
        return out
    graphs = {"catch": ComposedGraph(), "none": ComposedGraph(["-p", "dmp:catch.mode:=none"])}
    try:
        for name, g in graphs.items():
            g.robot.wait_for_robot(15)
            g.robot.expected_catch = catch_settings("model" if name == "catch" else "none")
            g.robot.run(dmp.weights)                             # warm
        walls = {name: [] for name in graphs}
        catch_source.CatchingDMPSource.tick = timed
        for _ in range(n):
            for name, g in graphs.items():
                t0 = time.perf_counter()
                g.robot.run(dmp.weights)
                walls[name].append(time.perf_counter() - t0)
    finally:
        catch_source.CatchingDMPSource.tick = original
        for g in graphs.values():
            g.close()
    us = np.array(ticks) * 1e6
    return {"episode_catch_s": float(np.median(walls["catch"])), "episode_none_s": float(np.median(walls["none"])),
            "episode_ratio": float(np.median(walls["catch"]) / np.median(walls["none"])),
            "tick_us_median": float(np.median(us)), "tick_us_p99": float(np.percentile(us, 99)),
            "tick_us_max": float(us.max()), "ticks": int(us.size)}


def hardware(dmp_file: Path, mode: str, episodes: int) -> dict:
    """``episodes`` of one DMP on the hardware-like sim (``control_graph`` in its own process, the
    torque node in real time) with the dmp node's and the learner's ``catch.mode:=mode``."""
    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.ros.dds import apply_dds_defaults
    apply_dds_defaults(private_domain=True)
    env, py = dict(os.environ), [sys.executable, "-m", "ballcup_ros"]
    with tempfile.TemporaryDirectory(prefix="bench_catch-") as tmp:
        log_path = Path(tmp) / "graph.log"
        with open(log_path, "w") as log:
            graph = subprocess.Popen([*py, "control_graph", "--ros-args", "-p", "sim:mode:=hardware",
                                      "-p", "torque:timing:=realtime", "-p", f"dmp:dmp_file:={dmp_file}",
                                      "-p", f"dmp:catch.mode:={mode}"], env=env, stdout=log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + 60
            while log_path.read_text(errors="replace").count("ready") < 3:
                if graph.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"control_graph did not come up:\n{log_path.read_text()[-2000:]}")
                time.sleep(0.2)
            out = Path(tmp) / "runs"
            learner = subprocess.run([*py, "learner", "--ros-args", "-p", "use_sim:=false",
                                      "-p", f"episodes:={episodes}", "-p", "sigma:=1e-9",
                                      "-p", "evaluate_final:=false", "-p", f"dmp_file:={dmp_file}",
                                      "-p", f"catch.mode:={mode}", "-p", f"output_dir:={out}"],
                                     env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                     timeout=60 * episodes + 300)
            if learner.returncode != 0:
                raise RuntimeError(f"the learner exited {learner.returncode}:\n{learner.stderr[-3000:]}")
        finally:
            graph.terminate()
            try:
                graph.wait(timeout=15)
            except subprocess.TimeoutExpired:
                graph.kill()
        (run,) = [p for p in out.iterdir() if p.is_dir()]
        eps = [{k: json.loads(v) for k, v in values.items()}
               for _, values in BagReader(run / "episodes").metadata("episode")]
        graph_log = log_path.read_text(errors="replace")
    catches = [e.get("catch") or {} for e in eps]
    return {"mode": mode, "episodes": len(eps), "catches": int(sum(bool(e["success"]) for e in eps)),
            "handed_off": int(sum(bool(c.get("handed_off")) for c in catches)),
            "scaled_back": int(sum(bool(c.get("scaled_back")) for c in catches)),
            "clipped_ticks": int(sum(int(c.get("clipped_ticks") or 0) for c in catches)),
            "aborted_tries": int(sum(int(e.get("attempts", 1)) - 1 for e in eps)),
            "safety_stops": graph_log.count("safety stop"),
            "safety_stop_lines": [line for line in graph_log.splitlines() if "safety stop" in line]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8, help="interleaved repetitions of each case")
    ap.add_argument("--hardware", type=int, default=10,
                    help="episodes on the hardware-like sim with the catch and as many without (0: none)")
    ap.add_argument("--quick", action="store_true", help="2 repetitions, 1 hardware-like episode, no doc written")
    args = ap.parse_args(argv)
    n = 2 if args.quick else args.episodes
    n_hw = min(args.hardware, 1) if args.quick else args.hardware
    dmp = swing_up()
    t0 = time.perf_counter()
    result = {"machine": machine(), "episodes": n, "direct": direct(dmp, n), "topics": over_topics(dmp, n)}
    if n_hw:
        with tempfile.TemporaryDirectory() as tmp:
            dmp_file = Path(tmp) / "swing_up.yaml"
            dmp.save(dmp_file)
            result["hardware"] = [hardware(dmp_file, mode, n_hw) for mode in ("model", "none")]
    result["wall_s"] = time.perf_counter() - t0
    d, t = result["direct"], result["topics"]
    rows = [("direct episode (`DirectRobot.run`)", f"{d['plain_s'] * 1e3:.0f} ms", f"{d['catch_s'] * 1e3:.0f} ms",
             f"{d['ratio']:.2f}x", "1.5x"),
            ("learner episode over topics (`RosRobot.run`, lockstep graph)", f"{t['episode_none_s']:.2f} s",
             f"{t['episode_catch_s']:.2f} s", f"{t['episode_ratio']:.2f}x", "1.15x")]
    text = "\n".join([
        BEGIN,
        f"Measured by `python benchmarks/bench_catch.py --episodes {n} --hardware {n_hw}` on {machine()} ({n} interleaved "
        f"repetitions, medians; {result['wall_s']:.0f} s):",
        "",
        table(["episode", "without the catch", "with the catch", "ratio", "target"], rows),
        "",
        f"The catch's work in the dmp node's control tick over topics: median {t['tick_us_median']:.0f} us, "
        f"99th percentile {t['tick_us_p99']:.0f} us (target 300 us), longest {t['tick_us_max']:.0f} us "
        f"({t['ticks']} ticks; the longest are the ticks that commit a new plan and check it over the rest "
        "of the movement).",
        *(["", f"On the sim's hardware-like mode (real time; `control_graph -p sim:mode:=hardware -p "
            f"torque:timing:=realtime`, the learner at an exploration of ~0, {n_hw} episodes each):", "",
            table(["catch", "caught", "handed off", "plan scaled back", "reference-guard clips [ticks]",
                   "aborted tries", "torque node safety stops"],
                  [(h["mode"], f"{h['catches']}/{h['episodes']}", f"{h['handed_off']}/{h['episodes']}",
                    f"{h['scaled_back']}/{h['episodes']}", h["clipped_ticks"], h["aborted_tries"],
                    h["safety_stops"]) for h in result["hardware"]]),
            *[f"- {line.strip()}" for h in result["hardware"] for line in h["safety_stop_lines"]]]
          if n_hw else []),
        END])
    print(text)
    if not args.quick:
        (DOCS / "catch_cost.json").write_text(json.dumps(result, indent=1) + "\n")
        page = DOCS / "catch.md"
        old = page.read_text()
        page.write_text(re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: text, old, flags=re.S)
                        if BEGIN in old else old + "\n" + text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
