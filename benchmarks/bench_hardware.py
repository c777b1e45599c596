"""The learner against the sim's hardware-like mode, side by side with the lockstep simulator.

    .venv/bin/python benchmarks/bench_hardware.py [--episodes 40] [--seed 0] [--catch model|none]

Brings up ``sim`` with ``mode:=hardware``, ``torque`` and ``dmp`` each in its own process (``--graph
composed``: ``control_graph``, the three in one) (joint-state stamps from the node's
clock with jitter, ball and cup poses at 200 Hz on their own timer, 3 ms late, best effort,
1 % lost), the torque node with ``timing:=realtime``, and runs ``learner --ros-args -p use_sim:=false``
on it from the shipped demonstration's DMP, in real time, on a private ROS domain, the dmp node's
and the learner's ``catch.mode`` as ``--catch`` says (the default: the model-based catch). In the same
run it learns the same seed on the lockstep simulator (the direct path, which is bit-identical
to lockstep over topics) for the side-by-side curve. Then for 10 of the hardware run's
explored weight sets (evenly spread over the run) it replays the weights on the lockstep sim
and compares the rim miss and the catch outcome with what the hardware-like run measured.

Writes docs/hardware_mode.md, docs/hardware_mode.json and docs/figures/hardware_mode.png.
Took 4 min for 40 episodes (5.6 s of real time each: the reset, the 4.1 s movement, 1 s
of settling; measured 2026-12-17 on 2 cores).
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _spawn(argv, env, log):
    return subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _wait_for(path: Path, text: str, count: int, timeout: float, proc) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.read_text(errors="replace").count(text) >= count:
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args} exited {proc.returncode}:\n{path.read_text()[-2000:]}")
        time.sleep(0.2)
    raise RuntimeError(f"timed out waiting for {count} x {text!r} in {path}")


def hardware_run(episodes: int, seed: int, out: Path, catch: str, graph: str) -> tuple[Path, int]:
    """The learner over the hardware-like sim; returns the run's bag and the torque node's safety
    stops. ``graph``: ``separate`` (sim, torque and dmp each in its own process, as a real arm's
    driver is) or ``composed`` (``control_graph``: the three in one process and one executor)."""
    from ballcup_ros.ros.dds import apply_dds_defaults
    apply_dds_defaults(private_domain=True)
    env = dict(os.environ)
    py = [sys.executable, "-m", "ballcup_ros"]
    out.mkdir(parents=True, exist_ok=True)
    if graph == "composed":
        commands = {"control_graph": ["control_graph", "--ros-args", "-p", "sim:mode:=hardware",
                                      "-p", "torque:timing:=realtime", "-p", f"dmp:catch.mode:={catch}"]}
    else:
        commands = {"sim": ["sim", "--ros-args", "-p", "mode:=hardware"],
                    "torque": ["torque", "--ros-args", "-p", "timing:=realtime"],
                    "dmp": ["dmp", "--ros-args", "-p", f"catch.mode:={catch}"]}
    nodes = {}
    try:
        for name, argv in commands.items():
            with open(out / f"{name}.log", "w") as log:
                nodes[name] = _spawn([*py, *argv], env, log)
        for name, proc in nodes.items():
            _wait_for(out / f"{name}.log", "ready", 3 if name == "control_graph" else 1, 60, proc)
        learner = subprocess.run([*py, "learner", "--ros-args", "-p", "use_sim:=false",
                                  "-p", f"episodes:={episodes}", "-p", f"seed:={seed}",
                                  "-p", "evaluate_final:=false", "-p", f"catch.mode:={catch}",
                                  "-p", f"output_dir:={out / 'runs'}"],
                                 env=env, stdin=subprocess.DEVNULL, timeout=60 * episodes + 300)
        if learner.returncode != 0:
            raise RuntimeError(f"the learner exited {learner.returncode}")
    finally:
        for proc in nodes.values():
            proc.terminate()
        for proc in nodes.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    stops = sum((out / f"{name}.log").read_text(errors="replace").count("safety stop") for name in commands)
    (run,) = sorted((out / "runs").iterdir())[-1:]
    return run / "episodes", stops


def episode_records(bag: Path) -> list[dict]:
    from ballcup_ros.io.bag import BagReader
    reader = BagReader(bag)
    return [{k: json.loads(v) for k, v in values.items()} for _, values in reader.metadata("episode")]


def lockstep_replay(weights, crossing_offset: float, catch: str):
    """(miss distance or None, success) of weights on the lockstep simulator (direct path)."""
    from ballcup_ros.task.catch.policy import with_catch
    from ballcup_ros.task.episode import default_dmp, rollout
    dmp = default_dmp()
    dmp.weights = np.asarray(weights, dtype=float).reshape(dmp.n_joints, dmp.n_basis)
    result = rollout(with_catch(dmp, catch), crossing_offset=crossing_offset)
    return result.miss_distance, bool(result.success)


def first_catch(successes) -> int | None:
    hits = np.flatnonzero(np.asarray(successes, dtype=bool))
    return int(hits[0]) + 1 if hits.size else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pairs", type=int, default=10, help="weight sets compared with the lockstep sim")
    ap.add_argument("--catch", default="model", choices=("model", "none"), help="catch.mode on both robots")
    ap.add_argument("--graph", default="separate", choices=("separate", "composed"),
                    help="sim, torque and dmp in their own processes, or composed in control_graph")
    args = ap.parse_args(argv)
    from ballcup_ros.common.params import load_defaults
    from ballcup_ros.learning.loop import learn

    offset = float(load_defaults("learner")["crossing_offset"])
    work = ROOT / "runs" / f"bench_hardware-{dt.datetime.now():%Y%m%d-%H%M%S}"
    t0 = time.monotonic()
    bag, stops = hardware_run(args.episodes, args.seed, work, args.catch, args.graph)
    hw_wall = time.monotonic() - t0
    eps = [e for e in episode_records(bag) if e.get("kind") == "explore"]
    t1 = time.monotonic()
    direct = learn(args.episodes, seed=args.seed, evaluate_final=False, catch=args.catch)
    direct_wall = time.monotonic() - t1
    hw_returns = np.array([e["return"] for e in eps])
    hw_success = np.array([bool(e["success"]) for e in eps])
    picks = np.unique(np.linspace(0, len(eps) - 1, args.pairs).round().astype(int))
    pairs = []
    for i in picks:
        e = eps[i]
        miss_lock, success_lock = lockstep_replay(e["weights"], offset, args.catch)
        pairs.append({"episode": int(e["index"]) + 1, "miss_hardware": e["miss_distance"],
                      "miss_lockstep": miss_lock, "success_hardware": bool(e["success"]),
                      "success_lockstep": success_lock})
    both = [p for p in pairs if p["miss_hardware"] is not None and p["miss_lockstep"] is not None]
    diffs = [abs(p["miss_hardware"] - p["miss_lockstep"]) for p in both]
    agree = sum(p["success_hardware"] == p["success_lockstep"] for p in pairs)
    stream = {k: [e[k] for e in eps if e.get(k)] for k in ("rates_hz", "longest_gap", "stale_samples")}
    result = {
        "episodes": len(eps), "seed": args.seed, "catch": args.catch, "graph": args.graph,
        "safety_stops": stops,
        "first_catch_hardware": first_catch(hw_success),
        "first_catch_lockstep": first_catch(direct.successes),
        "catches_hardware": int(hw_success.sum()), "catches_lockstep": int(np.sum(direct.successes)),
        "aborted_tries": sum(int(e.get("attempts", 1)) - 1 for e in eps),
        "pairs": pairs, "median_miss_difference_m": float(np.median(diffs)) if diffs else None,
        "pairs_with_both_crossings": len(both), "outcome_agrees": agree,
        "mocap_rate_hz_median": float(np.median([r["ball"] for r in stream["rates_hz"]])),
        "joint_state_rate_hz_median": float(np.median([r["joint_states"] for r in stream["rates_hz"]])),
        "longest_ball_gap_s_max": float(max(g["ball"] for g in stream["longest_gap"])),
        "stale_ball_samples_total": int(sum(s["ball"] for s in stream["stale_samples"])),
        "wall_time_hardware_s": round(hw_wall, 1), "wall_time_lockstep_s": round(direct_wall, 1),
        "bag": str(bag.relative_to(ROOT)), "command": "benchmarks/bench_hardware.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "measured": dt.datetime.now().isoformat(timespec="seconds"),
    }
    out_json = ROOT / "docs" / "hardware_mode.json"
    earlier = json.loads(out_json.read_text()).get("runs", []) if out_json.exists() else []
    earlier = [x for x in earlier if "catch" in x]      # runs before the torque node held a reset's posture
    keys = ("measured", "catch", "graph", "safety_stops", "first_catch_hardware", "first_catch_lockstep", "catches_hardware",
            "median_miss_difference_m", "outcome_agrees", "aborted_tries")
    result["runs"] = [*earlier, {k: result[k] for k in keys}]     # run-to-run spread, real time
    out_json.write_text(json.dumps(result, indent=1))
    _plot(hw_returns, hw_success, direct.returns, direct.successes, ROOT / "docs" / "figures" / "hardware_mode.png")
    _write_md(result)
    print(json.dumps({k: v for k, v in result.items() if k != "pairs"}, indent=1))
    return 0


def _plot(hw, hw_s, lock, lock_s, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 3.5))
    x = np.arange(1, len(hw) + 1)
    ax.plot(x, lock[:len(hw)], "-", color="0.5", label="lockstep sim (direct path)")
    ax.plot(x, hw, "-", color="C0", label="hardware-like sim over topics")
    ax.plot(x[np.asarray(hw_s, bool)], hw[np.asarray(hw_s, bool)], "o", color="C0", label="catch (hardware-like)")
    ls = np.asarray(lock_s[:len(hw)], bool)
    ax.plot(x[ls], np.asarray(lock[:len(hw)])[ls], "s", mfc="none", color="0.4", label="catch (lockstep)")
    ax.set_xlabel("episode")
    ax.set_ylabel("return exp(-100 d^2)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("PoWER, seed 0: real-time, jittered, lossy mocap vs lockstep")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_md(r: dict) -> None:
    rows = "\n".join(
        f"| {p['episode']} | {_cm(p['miss_hardware'])} | {_cm(p['miss_lockstep'])} | "
        f"{'catch' if p['success_hardware'] else 'miss'} | {'catch' if p['success_lockstep'] else 'miss'} |"
        for p in r["pairs"])
    runs = "\n".join(f"| {x['measured']} | {x['catch']} | {x['graph']} | {x['safety_stops']} | {x['first_catch_hardware']} | {x['first_catch_lockstep']} | "
                     f"{x['catches_hardware']} | {_cm(x['median_miss_difference_m'])} | {x['outcome_agrees']} of "
                     f"{len(r['pairs'])} | {x['aborted_tries']} |" for x in r.get("runs", []))
    text = f"""# The learner on a hardware-like robot

Measured {r['measured']} with `{r['command'].strip()}` (2 cores; real time, so it takes
minutes). One seed, one run: the curves part after a few episodes because different outcomes
steer the optimizer differently, so the first catch of one run says little more than "it learns".
Both robots run with `catch.mode: {r['catch']}` (`docs/catch.md`; `--catch none` for the DMP alone).

The sim's `mode:=hardware` (`config/sim.yaml`, `hardware.*`) behaves like a real arm's driver
and motion capture: `/joint_states` stamped by the node's clock with 0.2 ms jitter, `/ball/pose`
and `/cup/pose` at 200 Hz on their own timer, 3 ms late, best effort, 1 % of them lost; the
torque node runs `timing:=realtime` (zero-order hold, watchdog). This run: {'sim, torque and dmp each in its own process' if r['graph'] == 'separate' else 'sim, torque and dmp composed in one process (`control_graph`)'}, {r['safety_stops']} safety stops of the torque node. The learner (`use_sim:=false`,
`qos.*:=auto`) assembles each episode by time (`ballcup_ros.task.timeline`): the joint states'
stamps are the time line and the poses are interpolated onto it.

| | hardware-like, over topics | lockstep sim, direct path |
|---|---|---|
| first catch (episode) | {r['first_catch_hardware']} | {r['first_catch_lockstep']} |
| catches in {r['episodes']} episodes | {r['catches_hardware']} | {r['catches_lockstep']} |
| wall time | {r['wall_time_hardware_s']:.0f} s | {r['wall_time_lockstep_s']:.0f} s |

Streams as the learner measured them (median over episodes): joint states
{r['joint_state_rate_hz_median']:.0f} Hz, ball {r['mocap_rate_hz_median']:.0f} Hz; the longest ball
gap of any episode {r['longest_ball_gap_s_max'] * 1e3:.0f} ms; {r['stale_ball_samples_total']} ticks
with a ball pose older than `max_sample_age` (50 ms); {r['aborted_tries']} aborted tries.

![returns per episode](figures/hardware_mode.png)

**The same weights on both robots.** {len(r['pairs'])} of the hardware-like run's explored
weight sets, evenly spread over the run, replayed on the lockstep sim: the median difference of
the rim miss is {_cm(r['median_miss_difference_m'])} (over the {r['pairs_with_both_crossings']} with
a crossing on both), and the catch outcome agrees on {r['outcome_agrees']} of {len(r['pairs'])}.

| episode | miss, hardware-like | miss, lockstep | hardware-like | lockstep |
|---|---|---|---|---|
{rows}

**Every run of this benchmark** (real time, so each differs):

| measured | catch | nodes | torque node safety stops | first catch, hardware-like | first catch, lockstep | catches (hardware-like) | median miss difference | outcome agrees | aborted tries |
|---|---|---|---|---|---|---|---|---|---|
{runs}

With the three nodes composed in one process (`--graph composed`) the sim's 500 Hz timer
shares one executor with the dmp node, whose ticks that commit a catch plan take up to ~2 ms: the
sim then steps late while its stamps follow the wall clock, the reference runs ahead of the arm,
and the torque node brakes when the arm races to catch up. Run a hardware-like sim as its own
process, as a real arm's driver is.

The differences come from real-time control: the torque node holds the latest reference
(zero-order hold) instead of answering each state with the reference of its own stamp, and the
sim runs on a wall-clock timer whose ticks are late now and then on a loaded machine.
"""
    (ROOT / "docs" / "hardware_mode.md").write_text(text)


def _cm(d) -> str:
    return "-" if d is None else f"{d * 100:.1f} cm"


if __name__ == "__main__":
    sys.exit(main())
