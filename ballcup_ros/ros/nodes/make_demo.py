"""``make_demo`` - generate a synthetic, human-like demonstration and record it to MCAP like a
teach-in (``ballcup_ros.imitation.demonstration`` plays the person; see docs/imitation.md).

Steps: (1) plan a catch on the planner's *imperfect* model of the toy (string length
``--believed-string-length``, default 0.38 m; the nominal toy has 0.40 m) by CMA-ES, or load
a saved plan (``--plan``); (2) map it to joints by IK on the Pinocchio model and add the
person's smooth variability (seeded); (3) stream that joint path through a private
in-process ROS graph - ``sim`` (lockstep, nominal toy, joint-sensor noise on, seeded) +
``torque`` (computed-torque mode, standing in for the person's hand) + a ``teacher`` node
answering each /joint_states with the next reference point - and record it with the
``teach_in`` recorder. The bag reads like a real teach-in bag (``fit`` takes either).

Graph (private: its own ROS domain id, so it never meets another graph)
  sim      publishes /joint_states, /ball/pose, /cup/pose; subscribes /effort_controller/commands
  torque   subscribes /joint_states, /dmp/reference; publishes /effort_controller/commands
  teacher  subscribes /joint_states (QoS state); publishes /dmp/reference (QoS stream)
  teach_in records /joint_states, /ball/pose, /cup/pose (raw CDR, QoS stream); calls /sim/reset
Bag metadata
  "bag"           tool, synthetic=true, command, seed, believed and nominal string length,
                  noise, sensor noise, generator
  "demonstration" the plan (JSON), the optimiser's facts, checks on the planner's model
  "teach_in"      message counts, start/stop

Options
  --seed N                      seeds the plan search, the variability and the sensor noise (1)
  --believed-string-length M    m, the planner's belief (0.38)
  --output FILE                 bag to write (demonstration.mcap)
  --plan FILE                   use this saved plan (JSON of --save-plan) instead of optimising
  --save-plan FILE              write the plan (and how it was found) as JSON
  --max-evals N --restarts N    CMA-ES budget per restart and restarts (2000, 8)
  --threads N                   mujoco.rollout threads (2; the result does not depend on it)
  --noise-amplitude RAD         RMS of the person's variability per joint (0.002)

The shipped demonstration (data/demonstration.mcap, ~3.5 min on 2 cores):
  ros2 run ballcup_ros make_demo --seed 1 --believed-string-length 0.38 --restarts 8 \\
      --max-evals 2000 --output data/demonstration.mcap --save-plan data/demonstration_plan.json
Re-recording from the saved plan (seconds):
  ros2 run ballcup_ros make_demo --plan data/demonstration_plan.json --output demo.mcap

Exit status: 0 written; 1 no plan of this seed catches on the planner's model (nothing written).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ballcup_ros.common.params import flatten
from ballcup_ros.imitation import demonstration as dm
from ballcup_ros.imitation.demonstration import nominal_recording_config
from ballcup_ros.io.bag import BagReader
from ballcup_ros.robot.description import robot_description
from ballcup_ros.ros.dds import apply_dds_defaults, claim_domain_id, release_domain_id
from ballcup_ros.ros.interfaces import DMP_REFERENCE, JOINT_STATES
from ballcup_ros.ros.nodes import sim_node, torque_node
from ballcup_ros.ros.nodes._ros import qos
from ballcup_ros.ros.nodes.teach_in import DEFAULT_TOPICS, BagRecorder
from ballcup_ros.sim.config import load_sim_config
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.task.reward import quaternion_z_axis, score_episode


class TeacherNode(Node):
    """Node ``teacher``: answers each /joint_states with the next row of ``reference``
    (a :class:`ballcup_ros.imitation.demonstration.JointReference`) on /dmp/reference, stamped like
    the state it answers, until the reference is used up (``active`` starts it)."""

    def __init__(self, reference, **node_kwargs):
        super().__init__("teacher", **node_kwargs)
        self.ref = reference
        self.k = 0
        self.active = False
        self.pub = self.create_publisher(JointTrajectory, DMP_REFERENCE, qos("stream"))
        self.create_subscription(JointState, JOINT_STATES, self._on_state, qos("state"))
        self._msg = JointTrajectory(joint_names=robot_description().joint_names)
        self._pt = JointTrajectoryPoint()
        self._msg.points = [self._pt]

    @property
    def done(self) -> bool:
        return self.k >= len(self.ref) - 1

    def _on_state(self, msg):
        if not self.active or self.done:
            return
        k = self.k
        pt = self._pt
        pt.positions = self.ref.q[k].tolist()
        pt.velocities = self.ref.qd[k].tolist()
        pt.accelerations = self.ref.qdd[k].tolist()
        elapsed = k * 0.002
        pt.time_from_start.sec = int(elapsed)
        pt.time_from_start.nanosec = int(round((elapsed - int(elapsed)) * 1e9))
        self._msg.header.stamp = msg.header.stamp
        self.pub.publish(self._msg)
        self.k = k + 1


def make_teacher_node(reference, **node_kwargs) -> TeacherNode:
    """Create the teacher node (rclpy must be initialised)."""
    return TeacherNode(reference, **node_kwargs)


def record_through_graph(demo, output, seed: int, metadata: dict, log=print,
                         timeout: float = 120.0, records: dict | None = None) -> Path:
    """Stream ``demo.reference`` through sim + torque + teacher and record it to ``output``."""
    apply_dds_defaults(announce=False)
    domain = claim_domain_id()
    ctx = Context()
    rclpy.init(args=["make_demo"], context=ctx, domain_id=domain,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes, executor, recorder = [], None, None
    path = None
    try:
        overrides = [Parameter(k, value=v) for k, v in flatten(nominal_recording_config(seed)).items()]
        nodes.append(sim_node.make_node(context=ctx, parameter_overrides=overrides))
        nodes.append(torque_node.make_node(context=ctx))
        teacher = make_teacher_node(demo.reference, context=ctx)
        nodes.append(teacher)
        rec_node = rclpy.create_node("teach_in", context=ctx)
        nodes.append(rec_node)
        recorder = BagRecorder(rec_node, DEFAULT_TOPICS)
        executor = EventsExecutor(context=ctx)
        for node in nodes:
            executor.add_node(node)
        reset = rec_node.create_client(Trigger, "/sim/reset")
        deadline = time.monotonic() + timeout
        sim = nodes[0]

        def spin_until(cond, what):
            while not cond():
                if time.monotonic() > deadline:
                    raise RuntimeError(f"make_demo: timed out waiting for {what}")
                executor.spin_once(timeout_sec=0.01)
        # every subscriber of the streamed topics matched before the first message
        spin_until(lambda: reset.service_is_ready()
                   and sim.js_pub.get_subscription_count() >= 3
                   and sim.ball_pub.get_subscription_count() >= 1
                   and sim.cup_pub.get_subscription_count() >= 1
                   and teacher.pub.get_subscription_count() >= 1, "the graph to connect")
        recorder.start(output, metadata)
        teacher.active = True
        future = reset.call_async(Trigger.Request())
        spin_until(future.done, "/sim/reset")
        n = len(demo.reference)
        spin_until(lambda: teacher.done and all(c >= n for c in recorder.counts.values()),
                   f"{n} recorded samples")
        status = dict(sim.stats)
        path = recorder.stop({"messages" + t: str(c) for t, c in recorder.counts.items()}
                             | {"sim_steps": str(status["steps"]), "torque_clipped": str(nodes[1].stats["clipped"])},
                             records=records)
        log(f"[make_demo] recorded {n} samples through sim + torque + teacher "
            f"(ROS domain {domain}, torque clipped {nodes[1].stats['clipped']} times) -> {path}")
        return path
    finally:
        if recorder is not None and path is None:
            recorder.stop(keep=False)
        for node in nodes:
            node.destroy_node()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=ctx)
        release_domain_id(domain)


def score_bag(path) -> dict:
    """Rim crossing and catch of the ball in a recorded bag (from /ball/pose, /cup/pose)."""
    r = BagReader(path)
    poses: dict = {"/ball/pose": {}, "/cup/pose": {}}
    for topic, _t, _log, msg in r.messages(list(poses)):
        s = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        p, o = msg.pose.position, msg.pose.orientation
        poses[topic][s] = (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
    stamps = sorted(set(poses["/ball/pose"]) & set(poses["/cup/pose"]))
    ball = np.array([poses["/ball/pose"][s][:3] for s in stamps])
    cup = np.array([poses["/cup/pose"][s] for s in stamps])
    t = (np.array(stamps) - stamps[0]) * 1e-9
    sc = score_episode(t, ball, cup[:, :3], quaternion_z_axis(cup[:, 3:]),
                       robot_description().cup)
    return {"miss_distance": sc.crossing.miss_distance, "t_c": sc.crossing.t_c,
            "reward": sc.reward, "success": sc.success}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="make_demo", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[1:]))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--believed-string-length", type=float, default=None)
    parser.add_argument("--output", default="demonstration.mcap")
    parser.add_argument("--plan", default=None)
    parser.add_argument("--save-plan", default=None)
    parser.add_argument("--max-evals", type=int, default=2000)
    parser.add_argument("--restarts", type=int, default=8)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--noise-amplitude", type=float, default=None)
    return parser


def _plan(args, argv) -> tuple | None:
    """The plan (loaded from ``--plan`` or optimised) and what it was made with:
    ``(plan, seed, believed string length, noise amplitude, optimiser info)``; None when no plan
    of the seed catches on the planner's model."""
    noise = dm.NOISE_AMPLITUDE if args.noise_amplitude is None else args.noise_amplitude
    if args.plan:
        saved = json.loads(Path(args.plan).read_text(encoding="utf-8"))
        believed = saved["believed_string_length"] if args.believed_string_length is None \
            else args.believed_string_length
        seed = saved["seed"] if "--seed" not in argv else args.seed
        noise = saved.get("noise_amplitude", noise) if args.noise_amplitude is None else noise
        print(f"[make_demo] plan from {args.plan} (seed {seed}, believed string {believed} m)")
        return dm.CupPlan.from_dict(saved["plan"]), seed, believed, noise, saved.get("optimiser", {})
    seed = args.seed
    believed = dm.BELIEVED_STRING_LENGTH if args.believed_string_length is None else args.believed_string_length
    print(f"[make_demo] planning a catch on the planner's toy (string {believed} m), seed {seed}, "
          f"budget {args.restarts} x {args.max_evals} evaluations ...", flush=True)
    gen = [0]

    def log(line):
        gen[0] += 1
        if line.startswith("restart") or gen[0] % 25 == 0:
            print("  " + line, flush=True)
    plan, opt_info = dm.optimise_plan(seed, {"string": {"length": believed}}, max_evals=args.max_evals,
                                      restarts=args.restarts, threads=args.threads, log=log)
    print(f"[make_demo] plan found: cost {opt_info['cost']:+.4f} after {opt_info['evaluations']} "
          f"evaluations, {opt_info['seconds']:.0f} s")
    if not opt_info["accepted"]:
        print("[make_demo] error: no plan of this seed catches the ball on the planner's model "
              "(toy and arm); try more --restarts or another --seed. Nothing written.", file=sys.stderr)
        return None
    return plan, seed, believed, noise, opt_info


def _outcome_text(o) -> str:
    miss = "no crossing" if o.miss_distance is None else f"miss {o.miss_distance * 100:.1f} cm"
    return f"{miss}, {'CATCH' if o.success else 'no catch'}"


def _checks(plan, demo, seed: int, beliefs: dict, believed: float, nominal: float) -> dict:
    """The plan on the planner's toy, on the arm with the believed string (no variability) and
    the demonstration on the nominal arm and toy, printed and returned as text."""
    toy = dm.PlannerToy(beliefs).simulate(plan)
    clean = dm.demonstration_from_plan(plan, seed, beliefs, noise_amplitude=0.0)
    arm_belief = dm.track_direct(clean.reference, sim=BallCupSim(beliefs)).outcome
    arm_nominal = dm.track_direct(demo.reference, sim=BallCupSim(dm.nominal_recording_config(seed))).outcome
    checks = {"planner_toy": _outcome_text(toy), "planner_arm": _outcome_text(arm_belief),
              "nominal_arm_direct": _outcome_text(arm_nominal)}
    print(f"[make_demo] planner's toy ({believed} m): {checks['planner_toy']}; planner's arm + toy, no "
          f"variability: {checks['planner_arm']}; nominal arm + toy ({nominal} m) with variability: "
          f"{checks['nominal_arm_direct']}")
    return checks


def _bag_metadata(command: str, seed: int, believed: float, nominal: float, noise: float) -> dict:
    return {
        "tool": "make_demo", "synthetic": "true", "command": command, "seed": str(seed),
        "believed_string_length": repr(float(believed)), "nominal_string_length": repr(nominal),
        "mismatch": f"the plan was made for a {believed} m string; the toy's string is {nominal} m",
        "noise_amplitude": repr(noise), "noise_correlation_time": repr(dm.NOISE_CORRELATION_TIME),
        "sensor_noise": "config/sim.yaml perturbation.joint_position_noise_std / joint_velocity_noise_std",
        "generator": "ballcup_ros.imitation.demonstration", "joint_names": ",".join(robot_description().joint_names),
    }


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in argv:
        argv = argv[: argv.index("--ros-args")]
    args = _parser().parse_args(argv)
    command = "ros2 run ballcup_ros make_demo " + " ".join(argv)
    t0 = time.perf_counter()
    planned = _plan(args, argv)
    if planned is None:
        return 1
    plan, seed, believed, noise, opt_info = planned
    beliefs = {"string": {"length": float(believed)}}
    demo = dm.demonstration_from_plan(plan, seed, beliefs, noise_amplitude=noise, info={"optimiser": opt_info})
    nominal = float(load_sim_config()["string"]["length"])
    checks = _checks(plan, demo, seed, beliefs, believed, nominal)
    if args.save_plan:
        Path(args.save_plan).write_text(json.dumps({
            "seed": seed, "believed_string_length": believed, "nominal_string_length": nominal,
            "noise_amplitude": noise, "plan": plan.to_dict(), "optimiser":
            {k: v for k, v in opt_info.items() if k != "x"} | {"x": opt_info.get("x")},
            "checks": checks, "command": command}, indent=1) + "\n", encoding="utf-8")
        print(f"[make_demo] wrote {args.save_plan}")
    demo_meta = {"plan": json.dumps(plan.to_dict()), "checks": json.dumps(checks),
                 "optimiser": json.dumps({k: v for k, v in opt_info.items() if k != "x"}, default=str),
                 "rest_before": repr(dm.REST_BEFORE), "rest_after": repr(dm.REST_AFTER)}
    path = record_through_graph(demo, args.output, seed, _bag_metadata(command, seed, believed, nominal, noise),
                                records={"demonstration": demo_meta})
    rec = score_bag(path)
    miss = "no crossing" if rec["miss_distance"] is None else f"miss {rec['miss_distance'] * 100:.1f} cm"
    print(f"[make_demo] recorded demonstration on the nominal toy: {miss}, "
          f"{'CATCH' if rec['success'] else 'no catch'}; total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
