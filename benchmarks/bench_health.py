"""The arm's health per movement: what it costs the torque node, and what it says of a graph.

    .venv/bin/python benchmarks/bench_health.py [--ticks 2500] [--repeats 15] [--graphs]

Cost, in this process, on the shipped arm: one control tick's computed torque (the torque node's
``InverseDynamics.computed_torque``, Pinocchio RNEA + PD) against the health log's share of the
same tick (``TickHealth.tick`` with its wall-clock read), and the per-movement summary
(``TickHealth.movement`` over a full ring of 32768 ticks, a movement of ``--ticks``) with the
size of its /torque/health message - interleaved repetitions, medians.

``--graphs`` also runs the learner (``use_sim:=false``, 2 episodes of the shipped DMP, unattended)
on real-time graphs of separate processes - the independent arm stand-in (test/independent_arm.py)
at 250 Hz on an idle host, the same at 500 Hz next to two busy processes (bounded, ended by their
PIDs), the sim's hardware mode at 500 Hz on an idle host - and reports per graph what the start-up
check measured, the movements told and aborted as tracking faults, the torque node's safety
stops, each movement's late and stale shares and the learner's last line. Writes docs/health.json.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from _timing import interleaved, machine, median  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=2500, help="ticks of the summed movement (2500: 5 s at 500 Hz)")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--graphs", action="store_true", help="also the learner on three real-time graphs (~4 min)")
    args = ap.parse_args(argv)
    from ballcup_ros.robot.description import robot_description
    from ballcup_ros.robot.dynamics import InverseDynamics
    from ballcup_ros.ros.logic.tick_health import TickHealth

    robot = robot_description()
    ctrl = InverseDynamics(robot, kp=[200.0] * robot.n_joints, kd=[20.0] * robot.n_joints)
    rng = np.random.default_rng(0)
    q, qd, qr, qdr, qddr = (rng.normal(0, 0.3, robot.n_joints) for _ in range(5))
    log = TickHealth()
    n_inner = 2000
    stamp = [10**15]

    def torques():
        for _ in range(n_inner):
            ctrl.computed_torque(q, qd, qr, qdr, qddr, saturate=False)

    def health_ticks():
        for _ in range(n_inner):
            stamp[0] += 2_000_000
            log.tick(stamp[0], time.time_ns(), time.time_ns(), 2_000_000, 0)

    times = interleaved({"torque": torques, "health": health_ticks}, args.repeats)
    tick_us = {k: median(v) / n_inner * 1e6 for k, v in times.items()}
    last = stamp[0]
    first = last - (args.ticks - 1) * 2_000_000
    summary = interleaved({"movement": lambda: log.movement(first, last)}, args.repeats)["movement"]
    report = json.dumps(dict(log.movement(first, last), motion_id=12, kind="movement", first_stamp_ns=first,
                             last_stamp_ns=last, timing="realtime"))
    out = {
        "machine": machine(), "command": "benchmarks/bench_health.py " + " ".join(argv or sys.argv[1:]),
        "computed_torque_us_per_tick": round(tick_us["torque"], 2),
        "health_log_us_per_tick": round(tick_us["health"], 2),
        "health_over_torque": round(tick_us["health"] / tick_us["torque"], 3),
        "movement_summary_ms": round(median(summary) * 1e3, 2),
        "movement_ticks": args.ticks, "ring_ticks": log.capacity,
        "health_message_bytes": len(report.encode()),
    }
    if args.graphs:
        out["graphs"] = {name: graph_run(name, *spec) for name, spec in GRAPHS.items()}
    (ROOT / "docs" / "health.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0


#: name -> (robot: "arm" at its rate | "sim" hardware mode, rate Hz, busy processes)
GRAPHS = {"independent arm 250 Hz, idle": ("arm", 250, 0),
          "independent arm 500 Hz, 2 busy processes": ("arm", 500, 2),
          "hardware-like sim 500 Hz, idle": ("sim", 500, 0)}


def graph_run(name: str, robot: str, rate: int, hogs: int) -> dict:
    """The learner's 2 episodes on a real-time graph of separate processes; what it reported."""
    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.robot.description import robot_description
    from ballcup_ros.ros.dds import apply_dds_defaults
    apply_dds_defaults(private_domain=True)
    env = dict(os.environ)
    py = [sys.executable, "-m", "ballcup_ros"]
    out = Path(tempfile.mkdtemp(prefix="bench_health_"))
    if robot == "arm":
        driver = [sys.executable, str(ROOT / "test" / "independent_arm.py"), "--urdf",
                  str(robot_description().urdf_path), "--rate", str(rate), "--niceness", "-10"]
    else:
        driver = [*py, "sim", "--ros-args", "-p", "mode:=hardware"]
    commands = {"robot": driver, "torque": [*py, "torque", "--ros-args", "-p", "timing:=realtime"],
                "dmp": [*py, "dmp", "--ros-args", "-p", "max_stamp_step:=0.5"]}
    procs, busy = {}, []
    try:
        for key, argv in commands.items():
            procs[key] = subprocess.Popen(argv, env=env, stdout=open(out / f"{key}.log", "w"), stderr=subprocess.STDOUT)
        time.sleep(6)
        code = "import time\nend = time.monotonic() + 240\nwhile time.monotonic() < end:\n    pass\n"
        busy = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(hogs)]
        learner = subprocess.run([*py, "learner", "--ros-args", "-p", "use_sim:=false", "-p", "episodes:=2",
                                  "-p", "evaluate_final:=false", "-p", "unattended:=true", "-p", "unattended_wait:=0.5",
                                  "-p", "robot_timeout:=20.0", "-p", f"host_check.duration:={0 if hogs else 3}",
                                  "-p", f"output_dir:={out / 'runs'}"], env=env, capture_output=True, text=True,
                                 stdin=subprocess.DEVNULL, timeout=400)
    finally:
        for p in busy:
            p.kill()
        for p in procs.values():
            p.terminate()
        for p in [*busy, *procs.values()]:
            p.wait(timeout=20)
    bag = BagReader(next((out / "runs").iterdir()) / "episodes")
    told = [{k: json.loads(v) for k, v in m.items()} for _, m in bag.metadata("episode")]
    aborted = [{k: json.loads(v) for k, v in m.items()} for _, m in bag.metadata("aborted")]
    faults = [a for a in aborted if a.get("tracking_fault")]
    lines = [ln for ln in (learner.stdout + learner.stderr).splitlines() if ln.strip()]
    return {
        "exit": learner.returncode,
        "host_check": next((ln for ln in lines if "host check" in ln), None),
        "told": len(told), "aborted_tracking_faults": len(faults), "aborted_other": len(aborted) - len(faults),
        "safety_stops": sum(len(r["health"]["safety_stops"]) for r in [*told, *faults]),
        "late_stale_share_told": [(e["health"]["late_share"], e["health"]["stale_share"]) for e in told],
        "late_stale_share_aborted": [(a["health"]["late_share"], a["health"]["stale_share"]) for a in faults],
        "operator_saw": next((ln for ln in reversed(lines) if "error" in ln or ln.startswith("episode ")), ""),
    }


if __name__ == "__main__":
    sys.exit(main())
