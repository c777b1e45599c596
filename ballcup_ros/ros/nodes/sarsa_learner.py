"""``sarsa_learner`` - the value-function route: SARSA swing-up + analytic catch, over topics.

After Nemec et al. (2010): the swing-up is learned by tabular SARSA(lambda) on a discretised
state (cup position and velocity along one direction, ball angle and rate relative to the
cup), choosing one of 5 cup accelerations every ``decision_period``; once the string is slack
and the ball's ballistic apex is above the rim, a fixed catch moves the cup under the
predicted point where the ball comes down through the rim plane. Cartesian cup accelerations
become joint references by differential IK on the Pinocchio model (``ballcup_ros.robot.kinematics``)
and reach the arm through the same ``torque`` node as DMPs. Details: docs/sarsa.md.

With ``use_sim:=true`` (default) it brings up the simulated robot - the ``sim`` and
``torque`` nodes - in its own process (``sim_overrides`` changes the embedded sim, e.g. a
35 cm string, for the sim-to-real step); with ``use_sim:=false`` it works with whatever robot
graph is running (``control_graph``, or a real arm's driver + motion capture + ``torque``).

Per episode: reset the robot (``/sim/reset``), then answer every ``/joint_states`` (with the
``/ball/pose`` and ``/cup/pose`` of its stamp) with one ``/dmp/reference`` of the same stamp
until the episode is over (lockstep, as the ``dmp`` node does), learning online; score the
episode with the rim reward and the success test, record it.

Publishes
  /dmp/reference      trajectory_msgs/JointTrajectory  one point q, qd, qdd per state (QoS stream)
  /learner/episode    std_msgs/String              JSON record of each finished episode (QoS state)
Subscribes
  /joint_states, /ball/pose, /cup/pose (see sarsa_robot.py); for the bag also
  /effort_controller/commands
Calls
  /sim/reset (when it exists), /dmp/goto_start (otherwise)
Parameters (config/sarsa.yaml)
  episodes, seed, output_dir, use_sim, sim_overrides (JSON), record, robot_timeout,
  evaluate_final, q_table_in, q_table_out, alpha, gamma, epsilon, epsilon_decay, epsilon_min,
  lam, traces, q_init, decision_period, accelerations, direction, x_limit, swing_timeout,
  bins.{x,xd,phi,phid}, reward.*, catch.*
Output (a new folder ``<output_dir>/<date-time>-seed<seed>/``)
  episodes.mcap        every topic of every episode (ros2 profile, cdr), an MCAP metadata
                       record ``episode`` per episode and one ``run`` record
  q_table.npz          the learned table with its bins (or at q_table_out)
  learning_curve.png, best_episode.png, summary.txt, history.json

Exit status: 0 when the run ends or is stopped by SIGINT/SIGTERM (bag, table and plots are
written), 1 when the robot is absent or lost, 2 for a bad parameter.

usage: ros2 run ballcup_ros sarsa_learner [--ros-args -p episodes:=300 -p seed:=0 ...]
"""
from __future__ import annotations

import datetime as _dt
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from ballcup_ros.common.params import ParameterError, flatten
from ballcup_ros.io.bag import BagWriter
from ballcup_ros.io.reporting import Progress, plot_episode_paths, plot_learning_curve, summary_text
from ballcup_ros.learning.loop import LearningLoop
from ballcup_ros.learning.swingup import (
    SARSA_SCHEMA, TASK_KEYS, SarsaSwingUp, build_episode, load_sarsa_config, sarsa_defaults)
from ballcup_ros.robot.description import robot_description
from ballcup_ros.ros.clients.dmp_episode_client import Interrupted, RobotError, RobotTimeout
from ballcup_ros.ros.clients.sarsa_episode_client import SarsaRosRobot
from ballcup_ros.ros.dds import apply_dds_defaults
from ballcup_ros.ros.learner_support import confirm_on_console, drain, episode_summary, publish_record
from ballcup_ros.ros.learner_support import run_dir as make_run_dir
from ballcup_ros.ros.learner_support import start_recording, take_episode_tail
from ballcup_ros.ros.nodes import sim_node, torque_node
from ballcup_ros.ros.nodes._ros import _wants_help, declare_and_validate, qos, teardown
from ballcup_ros.sim.config import load_sim_config

SCHEMA = SARSA_SCHEMA




class _RetryingRobot:
    """The SARSA episode client as the learning loop drives it: a lost robot is waited for and
    the episode tried again (three tries); an episode whose data has gaps is tried again too."""

    TRIES = 3

    def __init__(self, robot, log, timeout: float):
        self.robot, self.log, self.timeout = robot, log, timeout

    def run(self, episode):
        for attempt in range(1, self.TRIES + 1):
            try:
                record = self.robot.run(episode)
            except (RobotTimeout, RobotError) as exc:
                if attempt == self.TRIES:
                    raise RobotTimeout(str(exc)) from None
                self.log.warn(f"episode aborted (try {attempt}): {exc}; waiting for the robot")
                self.robot.wait_for_robot(self.timeout)
                continue
            if not any(record.info.get("gaps", {}).values()):
                return record
            self.log.warn(f"episode data has gaps {record.info['gaps']} (try {attempt})")
        return record


def _sim_parameters(overrides: dict):
    """rclpy Parameters for the embedded sim from the JSON overrides (validated as sim.yaml)."""

    try:
        load_sim_config(overrides)
    except ParameterError as exc:
        raise ParameterError("sim_overrides", json.dumps(overrides), f"valid config/sim.yaml values ({exc})") from None
    return [Parameter(k, value=v) for k, v in flatten(overrides).items()]


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if _wants_help(argv):
        print(__doc__)
        return 0
    apply_dds_defaults()


    stop = {"flag": False}

    def on_signal(signum, _frame):
        if not stop["flag"]:
            print(f"\n[sarsa_learner] {signal.Signals(signum).name}: finishing up (bag, table, plots) ...",
                  file=sys.stderr)
        stop["flag"] = True
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    rclpy.init(args=["sarsa_learner", *argv], signal_handler_options=SignalHandlerOptions.NO)
    nodes, executor, writer = [], None, None
    status = 0
    try:
        node = rclpy.create_node("sarsa_learner")
        nodes.append(node)
        try:
            params = declare_and_validate(node, SCHEMA, "sarsa", defaults=sarsa_defaults(),
                                          extra_checks=lambda flat: load_sarsa_config(flat))
            sim_overrides = json.loads(params["sim_overrides"])
            if params["use_sim"]:
                own = {"use_global_arguments": False}
                nodes += [sim_node.make_node(**own, parameter_overrides=_sim_parameters(sim_overrides)),
                          torque_node.make_node(**own)]
            seed = params["seed"]
            episode, cup = build_episode(params, np.random.default_rng(seed))
            if params["q_table_in"]:
                try:
                    episode.agent.load(params["q_table_in"], episode.disc)
                except ValueError as exc:
                    raise ParameterError("q_table_in", params["q_table_in"],
                                         f"a Q-table of these bins and actions ({exc})") from None
        except ParameterError as exc:
            print(f"[sarsa_learner] error: {exc}", file=sys.stderr)
            return 2
        log = node.get_logger()
        executor = EventsExecutor()
        for n in nodes:
            executor.add_node(n)
        cfg = load_sim_config()
        robot = SarsaRosRobot(node, executor, robot_description().joint_names, cfg["control_period"],
                              confirm_reset=confirm_on_console)
        robot.should_stop = lambda: stop["flag"]
        try:
            robot.wait_for_robot(params["robot_timeout"])
        except RobotTimeout as exc:
            print(f"[sarsa_learner] error: no robot: {exc} (is the sim or the arm's driver running, on "
                  f"this ROS_DOMAIN_ID?)", file=sys.stderr)
            return 1

        run_dir = make_run_dir(params["output_dir"], seed)
        q_out = Path(params["q_table_out"]) if params["q_table_out"] else run_dir / "q_table.npz"
        options = {k: params[k] for k in TASK_KEYS}
        if params["record"]:
            writer = BagWriter(run_dir / "episodes.mcap", metadata={
                "seed": str(seed), "algorithm": "sarsa", "options": json.dumps(options),
                "episodes": str(params["episodes"]), "use_sim": str(params["use_sim"]),
                "sim_overrides": params["sim_overrides"], "q_table_in": params["q_table_in"],
                "argv": json.dumps(argv), "started": _dt.datetime.now().isoformat(timespec="seconds")})
            recorder = start_recording(node, writer, lambda: robot.latest_js_ns, robot.robot.spin_until,
                                       params["robot_timeout"], log)
        episode_pub = node.create_publisher(String, "/learner/episode", qos("state"))

        progress = Progress(params["episodes"])
        best = {}

        def on_episode(ep, record):
            take_episode_tail(executor)
            publish_record(episode_pub, writer, "episode", episode_summary(ep, record, seed, "sarsa"),
                           robot.latest_js_ns or 0)
            if ep.kind == "explore":
                print(progress.line(ep.index, ep.reward, ep.success, ep.miss_distance)
                      + f"  {ep.details['outcome']}", flush=True)
                if "ep" not in best or ep.reward > best["ep"].reward:
                    best.update(ep=ep, record=record)

        loop = LearningLoop(_RetryingRobot(robot, log, params["robot_timeout"]), None,
                            SarsaSwingUp(params, episode), cup, on_episode=on_episode, max_attempts=1)
        t0 = time.monotonic()
        print(f"[sarsa_learner] {params['episodes']} episodes of sarsa (alpha {params['alpha']}, gamma "
              f"{params['gamma']}, epsilon {params['epsilon']}, lambda {params['lam']}, "
              f"{episode.disc.n_states} states x 5 actions), seed {seed}; output {run_dir}", flush=True)
        evaluation = None
        try:
            for _ in range(params["episodes"]):
                if stop["flag"]:
                    break
                loop.step()
            if params["evaluate_final"] and not stop["flag"]:
                evaluation = loop.evaluate_mean()
        except Interrupted:
            pass
        except RobotTimeout as exc:
            print(f"[sarsa_learner] error: the robot did not come back: {exc}", file=sys.stderr)
            status = 1
        history = loop.history(evaluation, seed, "sarsa", options)
        episode.agent.save(q_out, episode.disc, extra={"seed": seed, "episodes": len(history.returns),
                                                        "sim_overrides": sim_overrides,
                                                        "q_table_in": params["q_table_in"]})
        drain(executor)
        _write_outputs(run_dir, history, best, time.monotonic() - t0, writer, q_out)
        writer = None
    finally:
        if writer is not None:
            writer.close()
        teardown(nodes, executor, previous)
    return status


def _write_outputs(run_dir: Path, history, best, wall_time: float, writer, q_out: Path) -> None:
    """Close the bag, write the plots, the summary and history.json."""
    if writer is not None:
        writer.write_metadata("run", {"episodes": str(len(history.returns)),
                                      "first_catch": json.dumps(history.first_catch),
                                      "regular_success": json.dumps(history.regular_success),
                                      "q_table": str(q_out)})
        writer.close()
    plot_learning_curve(history.returns, history.successes, run_dir / "learning_curve.png",
                        first_catch=history.first_catch, regular=history.regular_success)
    if "ep" in best:
        ep = best["ep"]
        plot_episode_paths(best["record"], run_dir / "best_episode.png",
                           title=f"best episode ({ep.index + 1}): return {ep.reward:.3f}, {ep.details['outcome']}",
                           crossing=ep.result.score.crossing)
    text = summary_text(history.returns, history.successes, history.first_catch,
                        history.regular_success, history.evaluation, history.seed, wall_time, run_dir)
    text += f"\nQ-table: {q_out}"
    (run_dir / "summary.txt").write_text(text + "\n")
    (run_dir / "history.json").write_text(json.dumps({
        "seed": history.seed, "algorithm": "sarsa", "options": history.options,
        "returns": history.returns.tolist(), "successes": history.successes.tolist(),
        "shaped_returns": history.shaped_returns.tolist(), "outcomes": history.outcomes,
        "first_catch": history.first_catch, "regular_success": history.regular_success,
        "q_table": str(q_out),
        "evaluation": None if history.evaluation is None else {
            "return": history.evaluation.reward, "success": history.evaluation.success,
            "outcome": history.evaluation.details["outcome"],
            "miss_distance": history.evaluation.miss_distance}},
        indent=1))
    print("\n" + text, flush=True)
