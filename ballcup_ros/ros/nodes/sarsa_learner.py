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
  episodes/            a rosbag2 bag folder (metadata.yaml + episodes_0.mcap): every topic of
                       every episode (ros2 profile, cdr, each topic's QoS), an MCAP metadata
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
from ballcup_ros.ros.logic.tick_health import is_tracking_fault
from ballcup_ros.ros.clients.sarsa_episode_client import SarsaRosRobot
from ballcup_ros.ros.dds import apply_dds_defaults, argv_parameter
from ballcup_ros.ros.interfaces import LEARNER_EPISODE
from ballcup_ros.ros.learner_support import drain, episode_summary, operator_confirmation, publish_record
from ballcup_ros.ros.learner_support import run_dir as make_run_dir
from ballcup_ros.ros.learner_support import start_recording, take_episode_tail
from ballcup_ros.ros.logic.operator import OperatorAbsent
from ballcup_ros.ros.nodes import sim_node, torque_node
from ballcup_ros.ros.nodes._ros import _wants_help, declare_and_validate, qos, stray_arguments, teardown
from ballcup_ros.sim.config import load_sim_config

SCHEMA = SARSA_SCHEMA




#: a realtime episode with more of its ticks late or stale (or a safety stop) is tried again
#: (the learner's health.max_late_share; SARSA over topics runs in lockstep, never judged)
MAX_LATE_SHARE = 0.05


class _RetryingRobot:
    """The SARSA episode client as the learning loop drives it: a lost robot is waited for and
    the episode tried again (three tries); an episode whose data has gaps, or that the arm did
    not track (:func:`ballcup_ros.ros.logic.tick_health.is_tracking_fault`), is tried again too."""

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
            fault = is_tracking_fault(record.info.get("health"), MAX_LATE_SHARE)
            if fault is None and not any(record.info.get("gaps", {}).values()):
                return record
            self.log.warn(f"{fault or 'episode data has gaps ' + str(record.info['gaps'])} (try {attempt})")
        return record


def _sim_parameters(overrides: dict):
    """rclpy Parameters for the embedded sim from the JSON overrides (validated as sim.yaml)."""

    try:
        load_sim_config(overrides)
    except ParameterError as exc:
        raise ParameterError("sim_overrides", json.dumps(overrides), f"valid config/sim.yaml values ({exc})") from None
    return [Parameter(k, value=v) for k, v in flatten(overrides).items()]


def parameters_and_episode(node) -> tuple[dict, list, object, object]:
    """The validated parameters, the embedded robot's nodes (``use_sim``), the SARSA episode
    (with its table, loaded from ``q_table_in`` when given) and the cup; ParameterError naming
    a bad value."""
    params = declare_and_validate(node, SCHEMA, "sarsa", defaults=sarsa_defaults(),
                                  extra_checks=lambda flat: load_sarsa_config(flat))
    nodes = []
    if params["use_sim"]:
        own = {"use_global_arguments": False}
        sim_overrides = json.loads(params["sim_overrides"])
        nodes = [sim_node.make_node(**own, parameter_overrides=_sim_parameters(sim_overrides)),
                 torque_node.make_node(**own)]
    episode, cup = build_episode(params, np.random.default_rng(params["seed"]))
    if params["q_table_in"]:
        try:
            episode.agent.load(params["q_table_in"], episode.disc)
        except ValueError as exc:
            raise ParameterError("q_table_in", params["q_table_in"],
                                 f"a Q-table of these bins and actions ({exc})") from None
    return params, nodes, episode, cup


class SarsaLearnerRun:
    """One SARSA run of the ``sarsa_learner`` executable on the live graph: the episode client,
    the bag, progress lines, the learning loop, the saved table and the outputs."""

    def __init__(self, node, executor, params: dict, episode, cup, argv, stop):
        self.node, self.executor, self.params, self.episode, self.cup = node, executor, params, episode, cup
        self.argv, self.stop, self.seed = argv, stop, params["seed"]
        self.log = node.get_logger()
        self.client = SarsaRosRobot(node, executor, robot_description().joint_names,
                                    load_sim_config()["control_period"], confirm_reset=operator_confirmation())
        self.client.should_stop = lambda: stop["flag"]
        self.options = {k: params[k] for k in TASK_KEYS}
        self.writer, self.best, self.recorder = None, {}, None
        self.episode_pub = node.create_publisher(String, LEARNER_EPISODE, qos("state"))

    def run(self) -> int:
        """Wait for the robot, learn, save the table, write the outputs; the exit status."""
        params = self.params
        try:
            self.client.wait_for_robot(params["robot_timeout"])
        except RobotTimeout as exc:
            print(f"[sarsa_learner] error: no robot: {exc} (is the sim or the arm's driver running, on "
                  f"this ROS_DOMAIN_ID?)", file=sys.stderr)
            return 1
        run_dir = make_run_dir(params["output_dir"], self.seed)
        q_out = Path(params["q_table_out"]) if params["q_table_out"] else run_dir / "q_table.npz"
        if params["record"]:
            self._open_bag(run_dir)
        self.progress = Progress(params["episodes"])
        loop = LearningLoop(_RetryingRobot(self.client, self.log, params["robot_timeout"]), None,
                            SarsaSwingUp(params, self.episode), self.cup, on_episode=self._on_episode,
                            max_attempts=1)
        t0 = time.monotonic()
        print(f"[sarsa_learner] {params['episodes']} episodes of sarsa (alpha {params['alpha']}, gamma "
              f"{params['gamma']}, epsilon {params['epsilon']}, lambda {params['lam']}, "
              f"{self.episode.disc.n_states} states x 5 actions), seed {self.seed}; output {run_dir}", flush=True)
        status, evaluation = self._learn(loop)
        history = loop.history(evaluation, self.seed, "sarsa", self.options)
        self.episode.agent.save(q_out, self.episode.disc, extra={
            "seed": self.seed, "episodes": len(history.returns),
            "sim_overrides": json.loads(params["sim_overrides"]), "q_table_in": params["q_table_in"]})
        drain(self.executor, self.client.robot)
        writer, self.writer = self.writer, None
        if self.recorder is not None:
            self.recorder.writer = None      # the outputs close the bag
        _write_outputs(run_dir, history, self.best, time.monotonic() - t0, writer, q_out)
        return status

    def _learn(self, loop) -> tuple[int, object]:
        evaluation = None
        try:
            for _ in range(self.params["episodes"]):
                if self.stop["flag"]:
                    break
                loop.step()
            if self.params["evaluate_final"] and not self.stop["flag"]:
                evaluation = loop.evaluate_mean()
        except Interrupted:
            pass
        except OperatorAbsent as exc:
            print(f"[sarsa_learner] error: {exc}", file=sys.stderr)
            return 1, evaluation
        except RobotTimeout as exc:
            print(f"[sarsa_learner] error: the robot did not come back: {exc}", file=sys.stderr)
            return 1, evaluation
        return 0, evaluation

    def _open_bag(self, run_dir: Path) -> None:
        p = self.params
        self.writer = BagWriter(run_dir / "episodes", metadata={   # a rosbag2 bag folder
            "seed": str(self.seed), "algorithm": "sarsa", "options": json.dumps(self.options),
            "episodes": str(p["episodes"]), "use_sim": str(p["use_sim"]),
            "sim_overrides": p["sim_overrides"], "q_table_in": p["q_table_in"],
            "argv": json.dumps(self.argv), "started": _dt.datetime.now().isoformat(timespec="seconds")})
        self.recorder = start_recording(self.client.robot, self.writer, p["robot_timeout"], self.log)

    def _on_episode(self, ep, record) -> None:
        take_episode_tail(self.executor, self.client.robot)
        publish_record(self.episode_pub, self.writer, "episode", episode_summary(ep, record, self.seed, "sarsa"),
                       self.client.latest_js_ns or 0)
        if ep.kind == "explore":
            print(self.progress.line(ep.index, ep.reward, ep.success, ep.miss_distance)
                  + f"  {ep.details['outcome']}", flush=True)
            if "ep" not in self.best or ep.reward > self.best["ep"].reward:
                self.best.update(ep=ep, record=record)

    def close(self) -> None:
        """Close the bag if the run did not get to write its outputs."""
        if self.writer is not None:
            try:
                self.client.robot.flush_recording()      # what the last (interrupted) episode took
            except Exception as exc:  # noqa: BLE001 - closing the bag matters more
                print(f"[learner] could not write the last messages: {exc}", file=sys.stderr)
            self.writer.close()
            self.writer = None


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if _wants_help(argv):
        print(__doc__)
        return 0
    stray = stray_arguments("sarsa_learner", argv)
    if stray:
        print(stray, file=sys.stderr)
        return 2
    # with the embedded sim the run is self-contained: a domain of its own; else the graph's
    use_sim = argv_parameter(argv, "use_sim", sarsa_defaults()["use_sim"], node_name="sarsa_learner")
    apply_dds_defaults(private_domain=bool(use_sim))
    stop = {"flag": False}

    def on_signal(signum, _frame):
        if not stop["flag"]:
            print(f"\n[sarsa_learner] {signal.Signals(signum).name}: finishing up (bag, table, plots) ...",
                  file=sys.stderr)
        stop["flag"] = True
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    rclpy.init(args=["sarsa_learner", *argv], signal_handler_options=SignalHandlerOptions.NO)
    nodes, executor, run = [], None, None
    try:
        node = rclpy.create_node("sarsa_learner")
        nodes.append(node)
        try:
            params, robot_nodes, episode, cup = parameters_and_episode(node)
        except ParameterError as exc:
            print(f"[sarsa_learner] error: {exc}", file=sys.stderr)
            return 2
        nodes += robot_nodes
        executor = EventsExecutor()
        for n in nodes:
            executor.add_node(n)
        run = SarsaLearnerRun(node, executor, params, episode, cup, argv, stop)
        return run.run()
    finally:
        if run is not None:
            run.close()
        teardown(nodes, executor, previous)


def _write_outputs(run_dir: Path, history, best, wall_time: float, writer, q_out: Path) -> None:
    """Close the bag, write the plots, the summary and history.json."""
    if writer is not None:
        writer.write_metadata("run", {"episodes": str(len(history.returns)),
                                      "first_catch": json.dumps(history.first_catch),
                                      "regular_success": json.dumps(history.regular_success),
                                      "q_table": str(q_out)})
        writer.close()
    plot_learning_curve(history.returns, history.successes, run_dir / "learning_curve.png",
                        algorithm="sarsa", seed=history.seed,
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
