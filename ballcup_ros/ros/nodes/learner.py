"""``learner`` - learns ball-in-a-cup: PoWER episodes over topics, recorded to MCAP.

With ``use_sim:=true`` (default) it brings up the simulated robot - the ``sim``, ``torque``
and ``dmp`` nodes - in its own process (one EventsExecutor), so one command does
everything; with ``use_sim:=false`` it works with whatever robot graph is running (a real
arm's driver + motion capture + ``torque`` + ``dmp``).

Per episode: reset the robot (``/sim/reset``; on a real arm ``/dmp/goto_start`` and the
operator's confirmation on the console), ask the optimizer for explored DMP weights, publish
them on ``/dmp/weights``, call ``/dmp/start`` and check that its reply names those weights,
collect ``/joint_states``, ``/ball/pose``, ``/cup/pose`` until ``/dmp/done`` (movement + settle
time), score the rim reward and success, tell the optimizer. At the end the mean policy runs
once without exploration.

Faults: a robot that stops publishing /joint_states during an episode (data_timeout), a
movement the dmp node aborts, a service that does not answer, or data whose longest gap
exceeds gap_limit make the episode *aborted*: recorded as such (bag metadata ``aborted``,
/learner/episode with kind "aborted"), never fed to the optimizer; the learner waits up to
robot_timeout for the robot to come back and retries the same weights. Shorter gaps are
flagged in the episode record (``gaps``, ``max_gap``). A movement the dmp node refuses for a
limit is *rejected*: recorded with ``rejected`` (the reason), return 0, and fed to the
optimizer - it is the deterministic outcome of the explored weights, not a fault. Samples
with non-finite numbers are kept out of the episode and the bag (counted in
``rejected_samples``).

The arm's health: the torque node reports each movement on /torque/health (late and stale
ticks, safety stops, guard interventions; ballcup_ros.ros.logic.tick_health); each episode
record holds it (``health``) and the progress line shows a realtime movement's late share. On a
realtime graph a movement whose references were within the limits but which met a safety stop,
or had more than health.max_late_share of its ticks late or stale, is a *tracking fault*: the
host's or the controller's, not the policy's - aborted (``aborted`` record with
``tracking_fault`` and the health), retried, never fed to the optimizer; health.max_faults in a
row stop the run (exit 1) saying what to check. Before the first episode of a realtime graph the
arm holds its start posture for host_check.duration s and the run is refused (exit 1) when that
hold is a tracking fault. Lockstep runs record the health and are never judged.

Publishes
  /dmp/weights        std_msgs/Float64MultiArray   explored weights, joints x basis (QoS latched)
  /learner/episode    std_msgs/String              JSON record of each finished episode (QoS state)
Subscribes
  /joint_states, /ball/pose, /cup/pose, /dmp/reference, /dmp/done, /torque/health (see
  dmp_episode_client.py) and, for the bag, /effort_controller/commands
Calls
  /sim/reset (when it exists), /dmp/goto_start (otherwise, and for the start-up check),
  /dmp/start, /dmp/stop (when an episode is aborted), /torque/status (the torque node's timing)
Parameters (config/learner.yaml)
  episodes, seed, output_dir, use_sim, dmp_file, algorithm (power, reinforce, enac, erwr, fd,
  cmaes), sigma, sigma_scaling (phase | uniform), power.n_best, power.exploration, power.credit, power.decay,
  coupling.enabled / .n_basis / .sigma (learn a perceptually coupled DMP: see below), options (JSON), crossing_offset, evaluate_final, robot_timeout, data_timeout (s without
  /joint_states during an episode -> aborted), gap_limit (s: longest data gap of any stream an
  episode may have and still count), max_sample_age.ball / .cup (s: a tick whose pose is
  further than this from any sample is stale: counted in the record, the episode aborted),
  max_clock_skew (s: poses stamped further than this from the joint states' clock - median
  arrival minus stamp - abort the episode), health.max_late_share, health.max_faults,
  host_check.duration (the arm's health, below), qos.joint_states / .ball / .cup (reliable,
  best_effort or auto: the publishers' QoS found at start-up), cup_source (mocap, kinematics:
  the cup from the measured joints, auto: mocap when /cup/pose has a publisher), unattended
  and unattended_wait (a real arm without an operator), batch (see below), record, resume_from (a bag of an
  earlier run: continue it; see below), live_view, live_view.port, live_view.host (a Foxglove
  WebSocket server of the run: ballcup_ros.ros.live_view); catch.* (config/catch.yaml, below)

Catch (``catch.mode``: model, the default, or none): the policy learned is the DMP's swing-up
followed by the dmp node's model-based catch of the ball in flight (ballcup_ros.task.catch,
docs/catch.md); PoWER learns the weights with the catch in the loop, the reward unchanged. The
embedded dmp node runs the learner's catch.* parameters; a running graph's dmp node must run the
same (its /dmp/start names them by a hash: another catch ends the run, saying so). The bag holds
a ``catch`` record of the settings and each episode record the catch's facts. A resumed run keeps
the catch it was learned with (a bag without one: none); a different one given is refused. With
coupling.enabled the catch is none unless given (then refused: the two are not combined).

Time: an episode is assembled by stamps (ballcup_ros.task.timeline): the joint
states' stamps are its time line, whatever clock the driver uses; ball and cup poses, at
their own rate, are interpolated onto it. Stamps running backwards within a stream, a stream
stopping for longer than gap_limit and a clock jump abort the episode (retried).

Real arm (no /sim/reset): after /dmp/goto_start the operator confirms on stdin (a terminal
or a pipe) that the ball hangs still; with stdin closed or at its end the learner stops
(exit 1) unless unattended:=true. Every explored trajectory is checked against the limits
(position_margin, velocity_margin, torques of config/dmp.yaml) before /dmp/start.
Coupling (coupling.enabled:=true): the weights and the gains of a perceptually coupled DMP
(ballcup_ros.task.coupled) are learned together; first one episode of the initial DMP on this
robot gives the expected perception (the ball relative to the rim per tick), sent on
/dmp/expected_perception and written to the bag's ``coupling`` record, which a resumed run
reads. The dmp node closes the loop over /ball/pose and /cup/pose (its coupling.sync:
same_stamp on the lockstep sim, latest on a real arm's motion capture).

Batch (``batch:=K``, K > 1, with use_sim): K simulated robots in this process, robot i's nodes
and its episode client pushed into ``/robot_<i>`` (every topic and service: /robot_0/joint_states,
/robot_0/dmp/start, ...; tf frames prefixed ``robot_<i>/``; ballcup_ros.ros.namespacing), each on an
executor and a thread of its own. Per update K explored samples are asked from the same policy, run
at once (sample i on robot i), then told in order (LearningLoop.step_batch); the bag holds every
robot's topics under its namespace (/tf and /tf_static once, shared) and each ``episode`` record
names its ``robot``; a ``state`` record follows each tell, so the bag resumes (with batch 1).
The final evaluation runs on /robot_0, and so does the retry of an aborted try. Only for an
optimizer that takes several samples of one policy per update (power); not with coupling or
resume_from yet.

Output (a new folder ``<output_dir>/<date-time>-seed<seed>/``)
  episodes/            a rosbag2 bag folder (metadata.yaml + episodes_0.mcap): every topic of
                       every episode (ros2 profile, cdr, each topic's QoS), an MCAP metadata
                       record ``episode`` per episode and one ``run`` record
  learning_curve.png   return and catches against episode
  best_episode.png     ball and rim paths of the best episode
  summary.txt, history.json
  After each learning episode a metadata record ``state`` holds the optimizer's state
  (ballcup_ros.learning.resume).

Resume: ``resume_from:=runs/.../episodes`` (the folder or its .mcap) rebuilds the optimizer (mean, memory of best
rollouts, the Generator's state, the episode count k) from the bag's last ``state`` record and
runs episodes k+1..``episodes`` (the total) into a new run folder whose bag names its parent;
seed, algorithm and options are taken from the parent (the command line's are ignored), the
DMP file too when ``dmp_file`` is ''. The history covers all episodes.

Exit status: 0 when the run ends or is stopped by SIGINT/SIGTERM (the bag and plots are
written), 1 when the robot is absent at start-up or lost for longer than robot_timeout, the
start-up check refuses the host, one episode was aborted 5 times or health.max_faults movements
in a row were tracking faults (the bag and plots are still written), 2 for a bad parameter.

usage: ros2 run ballcup_ros learner [--ros-args -p episodes:=100 -p seed:=0 ...]
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import NamedTuple

import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ballcup_ros.common.gc_pause import freeze_startup
from ballcup_ros.common.params import (
    Param, ParameterError, in_range, json_object, load_defaults, non_negative, one_of, positive)
from ballcup_ros.io.bag import BagError, BagWriter
from ballcup_ros.io.reporting import Progress, plot_episode_paths, plot_learning_curve, summary_text
from ballcup_ros.learning.loop import EpisodeAborted, LearningLoop, TrackingFault
from ballcup_ros.learning.policy_search import episodic_optimizers, optimizer_class
from ballcup_ros.learning.resume import (
    CATCH_RECORD, COUPLING_RECORD, RESUMED_RECORD, ResumeError, catch_record, coupling_record,
    load_resume_point, resume_optimizer, resumed_record, state_record)
from ballcup_ros.motion.coupling import CouplingGains
from ballcup_ros.robot.description import ROBOT_CONFIG, robot_from_file
from ballcup_ros.robot.kinematics import CupKinematics
from ballcup_ros.robot.safety import LimitCheck, SafetyLimits, TrajectoryRejected, check_dmp
from ballcup_ros.ros.clients.dmp_episode_client import Interrupted, RobotError, RobotTimeout, RosRobot, StartRefused
from ballcup_ros.ros.dds import apply_dds_defaults, argv_parameter
from ballcup_ros.ros.interfaces import (
    BALL_POSE, CUP_POSE, JOINT_STATES, LEARNER_EPISODE, RECORDED, STREAMED, TF, TF_STATIC, TORQUE_HEALTH, policy_hash,
    weights_hash)
from ballcup_ros.ros.learner_support import drain, episode_summary, operator_confirmation, publish_record
from ballcup_ros.ros.learner_support import run_dir as make_run_dir
from ballcup_ros.ros.learner_support import SharedWriter, start_recording, take_episode_tail
from ballcup_ros.ros.clients.robot_batch import RobotBatch
from ballcup_ros.ros.live_view import PARAMETERS as live_view_parameters
from ballcup_ros.ros.logic.operator import OperatorAbsent
from ballcup_ros.ros.logic.tick_health import combined, is_tracking_fault
from ballcup_ros.ros.namespacing import frame_prefix, remap_arguments, robot_namespace
from ballcup_ros.ros.nodes import dmp_node, sim_node, torque_node
from ballcup_ros.task.catch.policy import CatchingPolicy
from ballcup_ros.task.catch.settings import CATCH_SCHEMA, catch_defaults, catch_settings
from ballcup_ros.task.coupled import N_FEATURES, CoupledPolicy, expected_perception
from ballcup_ros.ros.nodes._ros import (
    QOS_CHOICES, SignalWatch, _wants_help, declare_and_validate, init_rclpy, qos, stray_arguments, teardown)

SCHEMA = [
    Param("episodes", int, "learning episodes", in_range(1, 100000)),
    Param("seed", int, "seed of the run's Generator", non_negative),
    Param("output_dir", str, "folder for the run's folders"),
    Param("use_sim", bool, "bring up the simulated robot in this process"),
    Param("dmp_file", str, "initial DMP file, '' = shipped"),
    ROBOT_CONFIG,
    Param("algorithm", str, "a registered episodic optimizer (SARSA runs as sarsa_learner)",
          one_of(*episodic_optimizers())),
    Param("sigma", float, "exploration std per DMP weight (before sigma_scaling)", positive),
    Param("sigma_scaling", str, "phase or uniform", one_of("phase", "uniform")),
    Param("power.n_best", int, "rollouts reused", in_range(1, 1000)),
    Param("power.exploration", str, "fixed, adaptive or decay", one_of("fixed", "adaptive", "decay")),
    Param("power.credit", str, "episode or time (return-to-go per basis)", one_of("episode", "time")),
    Param("power.decay", float, "per-episode factor of sigma with exploration decay",
          in_range(0.0, 1.0, lo_open=True)),
    Param("coupling.enabled", bool, "learn a perceptually coupled DMP (weights and coupling gains)"),
    Param("coupling.n_basis", int, "phase basis functions of the coupling gains", in_range(1, 100)),
    Param("coupling.sigma", float, "exploration std of the coupling gains", positive),
    Param("options", str, "JSON object of further options of the algorithm", json_object('{"alpha": 0.3}')),
    Param("crossing_offset", float, "m, the reward's crossing plane above the rim plane", non_negative),
    Param("evaluate_final", bool, "run the mean policy at the end"),
    Param("robot_timeout", float, "s", positive),
    Param("data_timeout", float, "s without /joint_states during an episode -> aborted", positive),
    Param("gap_limit", float, "s: an episode whose longest data gap is longer is aborted",
          positive),
    Param("max_sample_age.ball", float, "s: a ball pose further than this from a tick is counted stale",
          in_range(0.001, 1.0)),
    Param("max_sample_age.cup", float, "s: a cup pose further than this from a tick is counted stale",
          in_range(0.001, 1.0)),
    Param("max_clock_skew", float, "s: pose stamps further than this from the joint states' clock abort "
          "the episode (streams not on one time base)", in_range(0.001, 10.0)),
    Param("health.max_late_share", float, "share of a realtime movement's ticks late or stale (the torque "
          "node's /torque/health) beyond which it is a tracking fault: aborted, retried, never learned from; "
          "also the start-up check's limit", in_range(0.0, 1.0)),
    Param("health.max_faults", int, "tracking faults in a row that stop the run", in_range(1, 1000)),
    Param("host_check.duration", float, "s the arm holds its start posture before the first episode of a "
          "realtime run while the late share is measured; 0 = no check", in_range(0.0, 60.0)),
    Param("qos.joint_states", str, "subscription reliability of /joint_states", one_of(*QOS_CHOICES)),
    Param("qos.ball", str, "subscription reliability of /ball/pose", one_of(*QOS_CHOICES)),
    Param("qos.cup", str, "subscription reliability of /cup/pose", one_of(*QOS_CHOICES)),
    Param("cup_source", str, "mocap (/cup/pose), kinematics (forward kinematics of the measured joints) "
          "or auto (mocap when /cup/pose has a publisher at start-up)", one_of("auto", "mocap", "kinematics")),
    Param("unattended", bool, "real arm, no operator: wait unattended_wait s after goto_start instead "
          "of asking on stdin"),
    Param("unattended_wait", float, "s to let the ball settle by itself in an unattended run",
          in_range(0.0, 600.0)),
    Param("batch", int, "explored samples per update, run at once on as many simulated robots "
          "(/robot_0, /robot_1, ...; use_sim only); 1 = one robot, episode by episode", in_range(1, 64)),
    Param("record", bool, "write the MCAP bag"),
    Param("resume_from", str, "bag of an earlier run to continue, '' = a new run"),
    *live_view_parameters,
]

#: the catch's parameters (config/catch.yaml) are the learner's too: its embedded dmp node runs them,
#: a real arm's dmp node must run the same (checked at every /dmp/start)
NODE_SCHEMA = SCHEMA + CATCH_SCHEMA

def optimizer_options(params: dict) -> dict:
    """The optimizer's options from the flat validated parameters: ``sigma``,
    ``sigma_scaling``, the ``<algorithm>.*`` parameters (prefix stripped) and the JSON
    ``options`` (the optimizer's ``for_learning`` resolves them for a DMP)."""
    prefix = params["algorithm"] + "."
    opts = {"sigma": params["sigma"], "sigma_scaling": params["sigma_scaling"]}
    opts.update({k[len(prefix):]: v for k, v in params.items() if k.startswith(prefix)})
    opts.update(json.loads(params["options"]))
    if params["coupling.enabled"]:
        opts["coupling_sigma"] = params["coupling.sigma"]
    return opts




class _StopFlag:
    """``stop["flag"]``: whether SIGINT/SIGTERM arrived (read from the SignalWatch)."""

    def __init__(self, watch):
        self.watch = watch

    def __getitem__(self, _key) -> bool:
        return self.watch.stop


class TrackingFaults(RuntimeError):
    """Movements in a row that the arm did not track (:class:`TrackingFault`): the run stops."""


class _Robot:
    """RosRobot as the learning loop needs it: every explored trajectory checked against the
    limits before ``/dmp/start`` (``check(weights)`` raises TrajectoryRejected); gaps and lost
    robots become EpisodeAborted after waiting for the robot to come back (RobotTimeout, fatal,
    when it does not); a movement the arm did not track (its /torque/health: a safety stop, more
    than ``max_late_share`` of its ticks late or stale) a TrackingFault, and ``max_faults`` of
    them in a row TrackingFaults."""

    def __init__(self, robot, timeout: float, log, gap_limit: float = float("inf"), check=None,
                 max_late_share: float = 1.0, max_faults: int = 1 << 30):
        self.robot, self.timeout, self.log, self.gap_limit, self.check = robot, timeout, log, gap_limit, check
        self.max_late_share, self.max_faults = max_late_share, max_faults
        self.faults_in_a_row, self.last_fault = 0, None

    def run(self, weights):
        if self.faults_in_a_row >= self.max_faults:    # each of them recorded as an aborted try
            raise TrackingFaults(
                f"{self.faults_in_a_row} movements in a row were tracking faults, the last: {self.last_fault}. "
                "The references were within the limits: check the host's load (a compile, a second "
                "experiment: the control loop needs its CPU), the torque node's gains and the limits; "
                "resume_from:=<this run's bag> continues the run")
        if self.check is not None:
            self.check(weights)
        try:
            record = self.robot.run(weights)
        except (RobotTimeout, RobotError) as exc:
            self.log(f"episode aborted: {exc}; waiting up to {self.timeout:.0f} s for the robot")
            self.robot.wait_for_robot(self.timeout)
            raise EpisodeAborted(str(exc)) from None
        health = record.info.get("health")
        fault = is_tracking_fault(health, self.max_late_share)
        if fault is not None:
            self.faults_in_a_row, self.last_fault = self.faults_in_a_row + 1, fault
            raise TrackingFault(fault, health)
        self.faults_in_a_row, self.last_fault = 0, None
        longest = record.info.get("longest_gap") or {}
        over = {k: round(v, 4) for k, v in longest.items() if v > self.gap_limit}
        if over:
            raise EpisodeAborted(f"data gap of {max(over.values()):.3f} s > gap_limit {self.gap_limit} s "
                                 f"(longest gap per stream, s: {over}; missing samples "
                                 f"{record.info.get('gaps')})")
        stale = {k: n for k, n in (record.info.get("stale_samples") or {}).items() if n}
        if stale:
            # a pose held from further away than max_sample_age (a stream stopping near the
            # episode's end) would be scored as if it were measured
            raise EpisodeAborted(f"stale poses: {stale} ticks further than max_sample_age from any "
                                 f"sample (ages up to {record.info.get('max_sample_age')} s)")
        return record


def _gappy(info: dict) -> dict:
    """``{stream: longest gap (s)}`` of the streams whose longest gap is more than 3 of their
    sample periods and 10 ms (mocap at its own rate is not a gap, nor is a timer tick a few ms
    late; lost samples are)."""
    rates, longest = info.get("rates_hz") or {}, info.get("longest_gap") or {}
    return {k: g for k, g in longest.items() if rates.get(k) and g > max(3.0 / rates[k], 0.01)}


def _resume_point(params: dict):
    """The run to continue (``resume_from``), its seed, algorithm, options and DMP file
    written into ``params``; None for a new run. ParameterError when it cannot be resumed."""
    path = params["resume_from"]
    if not path:
        return None
    try:
        point = load_resume_point(path)
    except FileNotFoundError:
        raise ParameterError("resume_from", path, "an existing bag of a learner run") from None
    except BagError as exc:
        raise ParameterError("resume_from", path, f"a bag with the optimizer's state ({exc})") from None
    meta = point.bag_metadata
    params["algorithm"] = point.algorithm
    if point.seed is not None:
        params["seed"] = point.seed
    if meta.get("options"):
        options = json.loads(meta["options"])
        params["sigma"] = float(options.pop("sigma", params["sigma"]))
        params["sigma_scaling"] = options.pop("sigma_scaling", params["sigma_scaling"])
        params["coupling.sigma"] = float(options.pop("coupling_sigma", params["coupling.sigma"]))
        params["options"] = json.dumps(options)
        for k in [k for k in params if k.startswith(params["algorithm"] + ".")]:
            del params[k]
    params["coupling.enabled"] = point.coupling is not None
    if point.coupling is not None:
        params["coupling.n_basis"] = point.coupling["n_basis"]
    if not params["dmp_file"] and meta.get("dmp_file") and Path(meta["dmp_file"]).is_file():
        params["dmp_file"] = meta["dmp_file"]
    if point.n_episodes > params["episodes"]:
        raise ParameterError("resume_from", path, f"a run of at most episodes = {params['episodes']} "
                             f"episodes (it holds {point.n_episodes}; episodes is the total count)")
    return point


def validate_parameters(node):
    """The learner's parameters declared on ``node`` and validated, with the run to continue
    and the initial DMP: ``(params, point, dmp, dmp_path)`` (``point`` None for a new run, see
    :func:`_resume_point`); ParameterError for a bad value, an unusable ``dmp_file`` (missing,
    unreadable, not one row per joint of the robot, beyond the joint limits), an unusable
    ``resume_from`` or an ``output_dir`` that cannot be written."""
    params = declare_and_validate(node, NODE_SCHEMA, "learner", defaults={**load_defaults("learner"), **catch_defaults()})
    point = _resume_point(params)
    if point is not None:
        # a resumed run keeps its catch (a bag without one: catch none); one set on the command line must agree
        given = {k for k in (getattr(node, "_parameter_overrides", None) or {}) if k.startswith("catch.")}
        recorded = point.catch.as_parameters()
        differ = [k for k in sorted(given) if params[k] != recorded[k]]
        if differ:
            raise ParameterError(differ[0], params[differ[0]], f"{recorded[differ[0]]!r}, the catch of the run "
                                 f"resumed from {params['resume_from']} (a run resumes with its own catch)")
        params.update(recorded)
    elif params["coupling.enabled"] and "catch.mode" not in (getattr(node, "_parameter_overrides", None) or {}):
        params["catch.mode"] = "none"        # learned coupling gains close the loop their own way
    catch = catch_settings({k: v for k, v in params.items() if k.startswith("catch.")})
    if catch.active and params["coupling.enabled"]:
        raise ParameterError("catch.mode", catch.mode, "none with coupling.enabled:=true (learned coupling gains "
                             "and the model-based catch are refused together)")
    credit = params.get("power.credit", json.loads(params["options"]).get("credit"))   # resumed: in options
    if params["coupling.enabled"] and params["algorithm"] == "power" and credit == "time":
        raise ParameterError("coupling.enabled", True, "false with power.credit time (the gains have no "
                             "time credit)")
    if params["batch"] > 1:
        for name, bad, why in (("use_sim", not params["use_sim"], "true (the batch's robots are simulated "
                                "in this process)"),
                               ("coupling.enabled", params["coupling.enabled"], "false (not with batch > 1 yet)"),
                               ("resume_from", bool(params["resume_from"]), "'' (a batch run does not resume "
                                "yet; its bag resumes with batch 1)"),
                               ("algorithm", not optimizer_class(params["algorithm"]).batchable,
                                "one that takes several samples of one policy per update (power)")):
            if bad:
                raise ParameterError(name, params[name], f"{why} with batch = {params['batch']}")
    robot = robot_from_file(params["robot_config"])
    dmp, dmp_path = dmp_node.load_dmp_file(params["dmp_file"], robot.n_joints)
    _check_dmp_limits(dmp, dmp_path, robot)
    _check_output_dir(params["output_dir"])
    return params, point, dmp, dmp_path


def _check_output_dir(path: str) -> None:
    """ParameterError unless ``path`` is (or can be made) a writable directory."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError("output_dir", path, f"a writable directory ({exc.strerror})") from None
    if not p.is_dir() or not os.access(p, os.W_OK | os.X_OK):
        raise ParameterError("output_dir", path, "a writable directory")


def _check_dmp_limits(dmp, path: str, robot) -> None:
    """ParameterError when the initial DMP itself would break the robot's safety limits."""
    defaults = load_defaults("dmp")
    try:
        check_dmp(dmp, SafetyLimits.from_urdf(robot.urdf_path, margin=float(defaults["position_margin"]),
                                              velocity_fraction=float(defaults["velocity_margin"])))
    except TrajectoryRejected as exc:
        raise ParameterError("dmp_file", path, f"a DMP within the joint limits ({exc})") from None


def embedded_robot(params: dict, dmp_path: str, namespace: str = "") -> list:
    """The simulated robot's nodes (sim, torque, dmp) for ``use_sim:=true``, on the shipped
    parameters (the command line's -p are the learner's) and the learner's robot and DMP files;
    for other robot parameters run control_graph and use_sim:=false. [] without use_sim.
    ``namespace`` (e.g. ``/robot_1``): every name of the robot pushed into it, its tf frames prefixed
    (:mod:`ballcup_ros.ros.namespacing`)."""
    if not params["use_sim"]:
        return []
    own = {"use_global_arguments": False, "cli_args": remap_arguments(namespace)}
    robot_config = [Parameter("robot_config", value=params["robot_config"])]
    catch = [Parameter(k, value=v) for k, v in params.items() if k.startswith("catch.")]
    # a run without coupling or catch: the dmp node takes no poses, two takes per control tick
    # fewer (~10 % of an episode)
    needs_poses = bool(params["coupling.enabled"]) or params["catch.mode"] != "none"
    perception = Parameter("coupling.perception", value=needs_poses)
    frames = [Parameter("scene.frame_prefix", value=frame_prefix(namespace))] if namespace else []
    return [sim_node.make_node(**own, parameter_overrides=[*robot_config, *frames]),
            torque_node.make_node(**own, parameter_overrides=robot_config),
            dmp_node.make_node(**own, parameter_overrides=[*robot_config, Parameter("dmp_file", value=dmp_path),
                                                          perception, *catch])]


class RobotSlot(NamedTuple):
    """One simulated robot of a batch: its namespace, its nodes (sim, torque, dmp and the
    learner's client node, all pushed into the namespace), the client node and their executor."""
    namespace: str
    nodes: list
    node: object
    executor: object


def robot_slot(params: dict, dmp_path: str, namespace: str) -> RobotSlot:
    """Robot ``namespace`` of a batch: its embedded nodes and a client node of the learner in
    it, on an executor of their own (its episodes run in a thread of their own)."""
    client = rclpy.create_node("learner", cli_args=remap_arguments(namespace), use_global_arguments=False)
    nodes = [*embedded_robot(params, dmp_path, namespace), client]
    executor = EventsExecutor()
    for n in nodes:
        executor.add_node(n)
    return RobotSlot(namespace, nodes, client, executor)


class LearnerRun:
    """One learning run of the ``learner`` executable on the live graph: the episode client,
    the optimizer (new or resumed), the bag, progress lines, the learning loop and the outputs.

    Parameters
    ----------
    node, executor :
        The learner's rclpy node and the executor that spins it (and the embedded robot).
    params : dict
        The validated parameters; ``point`` the run to continue (or None), ``dmp`` and
        ``dmp_path`` the initial policy (:func:`validate_parameters`).
    argv : list of str
        Recorded in the bag.
    stop : mapping
        ``stop["flag"]`` is True once SIGINT/SIGTERM arrived.
    slots : list of RobotSlot, optional
        The robots of a batch (``batch`` > 1), each with its client node and executor.
    """

    def __init__(self, node, executor, params: dict, point, dmp, dmp_path: str, argv, stop, live_view=None,
                 slots=None):
        self.node, self.executor, self.params, self.point = node, executor, params, point
        self.live_view = live_view          # ballcup_ros.ros.live_view.LiveView or None
        self.dmp, self.dmp_path, self.argv, self.stop = dmp, dmp_path, argv, stop
        self.log = node.get_logger()
        self.seed, self.algorithm = params["seed"], params["algorithm"]
        self.options = optimizer_options(params)
        self.catch = catch_settings({k: v for k, v in params.items() if k.startswith("catch.")})
        self.done = 0 if point is None else point.n_episodes
        self.robot_model = robot_from_file(params["robot_config"])
        self.confirm = operator_confirmation(params["unattended"], params["unattended_wait"],
                                             should_stop=lambda: stop["flag"])
        # one episode client per robot: the embedded robot (or the running graph's), or each of a
        # batch's robots on its own node and executor
        self.slots = list(slots or [])
        self.clients = [RosRobot(
            n, ex, self.robot_model.joint_names, dmp.n_basis, dmp.dt, confirm_reset=self.confirm,
            data_timeout=params["data_timeout"],
            qos_choice={JOINT_STATES: params["qos.joint_states"], BALL_POSE: params["qos.ball"],
                        CUP_POSE: params["qos.cup"]},
            max_sample_age={"ball": params["max_sample_age.ball"], "cup": params["max_sample_age.cup"]},
            cup_source=params["cup_source"], cup_from_q=CupKinematics(robot=self.robot_model).rim_path,  # one each: threads
            max_clock_skew=params["max_clock_skew"])
            for n, ex in ([(s.node, s.executor) for s in self.slots] or [(node, executor)])]
        for client in self.clients:
            client.should_stop = lambda: stop["flag"]
            client.expected_catch = self.catch
        #: {namespace: (executor, episode client)} of every robot (None: the one robot of batch 1)
        self.robots = ({s.namespace: (s.executor, c) for s, c in zip(self.slots, self.clients)}
                       or {None: (executor, self.clients[0])})
        self.client = self.clients[0]        # the final evaluation's robot
        self.writer, self.records, self.loop, self.recorders = None, {}, None, []
        self.episode_pub = node.create_publisher(String, LEARNER_EPISODE, qos("state"))

    # -- the run ----------------------------------------------------------------------------
    def run(self) -> int:
        """Wait for the robot, learn, write the outputs; the exit status (0, 1, 2)."""
        try:
            for client in self.clients:
                client.wait_for_robot(self.params["robot_timeout"])
        except RobotTimeout as exc:
            print(f"[learner] error: no robot: {exc} (is the sim or the arm's driver running, on "
                  f"this ROS_DOMAIN_ID?)", file=sys.stderr)
            return 1
        for client in self.clients:
            for topic, why in client.sensor_qos_names().items():
                self.log.info(f"{client.node.resolve_topic_name(topic)}: {why}")
        freeze_startup()                    # the start-up objects are never scanned again
        try:
            refused = self._check_host()
        except (RobotTimeout, RobotError) as exc:
            print(f"[learner] error: the start-up check of the host could not run: {exc}", file=sys.stderr)
            return 1
        if refused is not None:
            print(f"[learner] error: {refused}", file=sys.stderr)
            return 1
        self.log.info(f"cup pose from {self.client.cup_source}")
        if self.params["coupling.enabled"]:
            try:
                self.dmp = self._coupled_policy()
            except (RobotTimeout, RobotError, TrajectoryRejected, ValueError) as exc:
                print(f"[learner] error: the episode of the initial DMP for the coupling's expected "
                      f"perception failed: {exc}", file=sys.stderr)
                return 1
        optimizer, _ = optimizer_class(self.algorithm).for_learning(
            dmp=self.dmp, rng=np.random.default_rng(self.seed), **self.options)
        if self.catch.active:               # the policy: the DMP's swing-up and the dmp node's catch
            self.dmp = CatchingPolicy(self.dmp, self.catch)
        if self.point is not None:
            try:
                resume_optimizer(optimizer, self.point)
            except ResumeError as exc:
                print(f"[learner] error: parameter 'resume_from': {exc}", file=sys.stderr)
                return 2
        self.run_dir = make_run_dir(self.params["output_dir"], self.seed)
        if self.params["record"]:
            self._open_bag()
        self.progress = Progress(self.params["episodes"])
        checked = [_Robot(c, self.params["robot_timeout"], self.log.error, self.params["gap_limit"],
                          check=LimitCheck(getattr(self.dmp, "dmp", self.dmp), self.robot_model),
                          max_late_share=self.params["health.max_late_share"],
                          max_faults=self.params["health.max_faults"]) for c in self.clients]
        self.robot_batch = RobotBatch(checked, [s.namespace for s in self.slots]) if self.slots else None
        self.loop = LearningLoop(checked[0], self.dmp, optimizer, self.robot_model.cup,
                                 on_episode=self._on_episode, on_abort=self._on_abort, weights_only=True,
                                 crossing_offset=self.params["crossing_offset"], first_index=self.done)
        t0 = time.monotonic()
        print(f"[learner] {self.params['episodes']} episodes of {self.algorithm} {self.options}, seed "
              f"{self.seed}; output {self.run_dir}" + (f"; resumed from {self.point.bag} after episode "
                                                      f"{self.done}" if self.point is not None else ""),
              flush=True)
        status, evaluation = self._learn()
        history = self.loop.history(evaluation, self.seed, self.algorithm, self.options)
        if self.point is not None:
            history = self.point.merged(history)
        for executor, client in self.robots.values():
            drain(executor, client)
        writer, self.writer = self.writer, None
        for recorder in self.recorders:
            recorder.writer = None           # the outputs close the bag
        _write_outputs(self.run_dir, history, self.records.get("best"), time.monotonic() - t0, writer)
        return status

    def _check_host(self):
        """Before the first episode of a realtime graph: hold the start posture for
        host_check.duration s and measure the loop; why the run must not start, or None."""
        seconds, limit = self.params["host_check.duration"], self.params["health.max_late_share"]
        if seconds <= 0:
            return None
        for client in self.clients:
            name = client.node.resolve_topic_name(TORQUE_HEALTH)
            timing = client.torque_timing()
            if timing != "realtime":
                if timing is None:
                    self.log.warn(f"no torque node answers /torque/status: no start-up check, no {name}")
                continue
            health = combined(client.hold_start(seconds))
            if health is None:
                self.log.warn(f"no {name}: the start-up check could not measure the control loop")
                continue
            fault = is_tracking_fault(health, limit)
            print(f"[learner] host check: the start posture held {health['ticks']} ticks at "
                  f"{health['period_ms']:g} ms, {health['late_share']:.1%} late, {health['stale_share']:.1%} "
                  f"stale, {len(health['safety_stops'])} safety stops", flush=True)
            if fault is not None:
                return (f"the host cannot keep the control loop's rate: holding the start posture was a "
                        f"{fault}. Check the host's load (a compile, a second experiment) and run again; "
                        "host_check.duration:=0 skips the check")
        return None

    def _coupled_policy(self) -> CoupledPolicy:
        """The coupled policy to learn from: the initial DMP, gains 0, and the expected
        perception of a resumed run's bag, or else measured now: one episode of the initial DMP
        on this robot (not learned from, not recorded in the bag but as the ``coupling``
        record), its ball relative to the rim at every tick of the movement."""
        n_basis = self.params["coupling.n_basis"]
        if self.point is not None and self.point.coupling is not None:
            expected = self.point.coupling["expected"]
        else:
            print("[learner] coupling: one episode of the initial DMP for the expected perception", flush=True)
            robot = _Robot(self.client, self.params["robot_timeout"], self.log.error, self.params["gap_limit"])
            for attempt in range(1, 4):     # its data checked as a learning episode's, retried alike
                try:
                    record = robot.run(self.dmp.weights)
                    break
                except EpisodeAborted as exc:
                    self.log.warn(f"the expected perception's episode aborted (try {attempt}): {exc}")
                    if attempt == 3:
                        raise RobotError(f"3 aborted tries: {exc}") from None
            expected = expected_perception(record, self.dmp.n_steps + 1, self.dmp.dt)
        self.client.send_expected_perception(expected)
        return CoupledPolicy(self.dmp.copy(), CouplingGains(self.dmp.n_joints, N_FEATURES, n_basis), expected)

    def _learn(self) -> tuple[int, object]:
        """The episodes (and the final evaluation); a fault ends them with status 1, keeping
        what was learned."""
        evaluation = None
        try:
            left = lambda: self.params["episodes"] - self.done - len(self.loop.logs)  # noqa: E731
            while left() > 0 and not self.stop["flag"]:
                if self.robot_batch is not None:   # K samples at once on the K robots, then K tells
                    self.loop.step_batch(min(len(self.slots), left()), self.robot_batch, on_told=self._record_state)
                else:
                    self._record_state(self.loop.step())
            if self.params["evaluate_final"] and not self.stop["flag"]:
                evaluation = self.loop.evaluate_mean()
        except Interrupted:
            pass
        except OperatorAbsent as exc:
            print(f"[learner] error: {exc}", file=sys.stderr)
            return 1, evaluation
        except RobotTimeout as exc:
            print(f"[learner] error: the robot did not come back: {exc}", file=sys.stderr)
            return 1, evaluation
        except StartRefused as exc:           # the robot graph's configuration: retrying cannot help
            print(f"[learner] error: {exc}", file=sys.stderr)
            return 1, evaluation
        except EpisodeAborted as exc:
            print(f"[learner] error: giving up after {self.loop.max_attempts} aborted tries of one "
                  f"episode: {exc}", file=sys.stderr)
            return 1, evaluation
        except TrackingFaults as exc:
            print(f"[learner] error: {exc}", file=sys.stderr)
            return 1, evaluation
        except Exception as exc:  # noqa: BLE001 - finish the bag and outputs, then report
            traceback.print_exc()
            print(f"[learner] error: {type(exc).__name__}: {exc}; writing what was learned", file=sys.stderr)
            return 1, evaluation
        return 0, evaluation

    def _record_state(self, ep) -> None:
        """The optimizer's state after the tell of ``ep`` into the bag (a run resumes from it)."""
        if self.writer is not None:
            self.writer.write_metadata("state", state_record(ep, self.loop.optimizer))

    def _open_bag(self) -> None:
        point = self.point
        meta = {"seed": str(self.seed), "algorithm": self.algorithm, "options": json.dumps(self.options),
                "episodes": str(self.params["episodes"]), "dmp_file": self.dmp_path,
                "crossing_offset": str(self.params["crossing_offset"]), "use_sim": str(self.params["use_sim"]),
                "argv": json.dumps(self.argv), "started": _dt.datetime.now().isoformat(timespec="seconds")}
        if point is not None:
            meta.update(parent=str(point.bag), resumed_at=str(self.done))
        self.writer = BagWriter(self.run_dir / "episodes", metadata=meta)   # a rosbag2 bag folder
        if isinstance(self.dmp, CoupledPolicy):
            self.writer.write_metadata(COUPLING_RECORD, coupling_record(self.dmp))
        if self.catch.active:
            self.writer.write_metadata(CATCH_RECORD, catch_record(self.catch))
        if point is not None:
            self.writer.write_metadata(RESUMED_RECORD, resumed_record(point))
        wait_for = [t for t in STREAMED if not (t == CUP_POSE and self.client.cup_source == "kinematics")]
        # a batch's robots flush their episodes from their own threads: one lock for the bag
        if not self.slots:
            self.recorders = [start_recording(self.client, self.writer, self.params["robot_timeout"], self.log,
                                              wait_for=wait_for)]
        else:                               # /tf and /tf_static are shared: robot 0's recorder takes them
            writer, shared = SharedWriter(self.writer), (TF, TF_STATIC)
            self.recorders = [start_recording(c, writer, self.params["robot_timeout"], self.log, wait_for=wait_for,
                                              topics=[t for t in RECORDED if i == 0 or t not in shared],
                                              namespaced=True)
                              for i, c in enumerate(self.clients)]

    def close(self) -> None:
        """Close the bag if the run did not get to write its outputs."""
        if self.writer is not None:
            for client in self.clients:
                try:
                    client.flush_recording()      # what the last (interrupted) episode took
                except Exception as exc:  # noqa: BLE001 - closing the bag matters more
                    print(f"[learner] could not write the last messages: {exc}", file=sys.stderr)
            self.writer.close()
            self.writer = None

    # -- per episode ------------------------------------------------------------------------
    def _on_episode(self, ep, record) -> None:
        # the robot that ran it (a refused movement ran nowhere: the first robot's tail is taken)
        robot = record.info.get("robot") if record is not None else None
        executor, client = self.robots.get(robot) or next(iter(self.robots.values()))
        take_episode_tail(executor, client)
        publish_record(self.episode_pub, self.writer, "episode",
                       episode_summary(ep, record, self.seed, self.algorithm), client.latest_js_ns or 0)
        if self.live_view is not None:      # copies the record for its own thread, returns at once
            self.live_view.episode(ep, record)
        if ep.kind != "explore":
            if ep.rejected:
                self.log.error(f"the final mean policy was rejected: {ep.rejected}")
            return
        line = self.progress.line(ep.index, ep.reward, ep.success, ep.miss_distance, ep.attempts)
        if ep.rejected:
            line += "  REJECTED (limits: not run)"
        elif _gappy(record.info):
            line += "  (data gaps: " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in _gappy(record.info).items()) + ")"
        health = record.info.get("health") if record is not None else None
        if health and health.get("timing") == "realtime":
            line += f"  late {health['late_share']:.1%}"
        print(line, flush=True)
        best = self.records.get("best")
        if record is not None and (best is None or ep.reward > best[0].reward):
            self.records["best"] = (ep, record)

    def _on_abort(self, params_, exc, attempt) -> None:
        self.log.warn(f"episode aborted (try {attempt}): {exc}; retrying with the same weights")
        policy = self.dmp.copy()
        policy.params_flat = np.asarray(params_, dtype=float)
        if isinstance(policy, CoupledPolicy) and policy.gains.active:
            digest = policy_hash(policy.rows, self.client.expected_perception)
        else:
            digest = weights_hash(policy.weights)
        data = {"index": len(self.loop.logs), "kind": "aborted", "attempt": attempt, "reason": str(exc),
                "weights_hash": digest, "seed": self.seed, "algorithm": self.algorithm}
        if isinstance(exc, TrackingFault):
            data["tracking_fault"], data["health"] = True, exc.health
        publish_record(self.episode_pub, self.writer, "aborted", data, self.client.latest_js_ns or 0)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if _wants_help(argv):
        print(__doc__)
        return 0
    stray = stray_arguments("learner", argv)
    if stray:
        print(stray, file=sys.stderr)
        return 2
    # with the embedded sim the run is self-contained: a domain of its own; else the graph's
    use_sim = argv_parameter(argv, "use_sim", load_defaults("learner")["use_sim"], node_name="learner")
    apply_dds_defaults(private_domain=bool(use_sim))

    def on_signal(signum):
        print(f"\n[learner] {signal.Signals(signum).name}: finishing up (bag, plots) ...", file=sys.stderr)
    # the bag is flushed after every episode, so a hung shutdown loses nothing: after 20 s
    # (plots included) the watch ends the process; a second signal after 10 s ends it at once
    watch = SignalWatch("learner", grace=20.0, status=0, on_stop=on_signal).__enter__()
    try:
        init_rclpy("learner", argv)
    except ParameterError as exc:
        watch.__exit__(None, None, None)
        print(f"[learner] error: {exc}", file=sys.stderr)
        return 2
    nodes, executor, run, live, slots = [], None, None, None, []
    try:
        node = rclpy.create_node("learner")
        nodes.append(node)
        try:
            params, point, dmp, dmp_path = validate_parameters(node)
            live = _live_view(params, point, node.get_logger())
            if params["batch"] == 1:
                nodes += embedded_robot(params, dmp_path)
            else:
                slots = [robot_slot(params, dmp_path, robot_namespace(i)) for i in range(params["batch"])]
        except ParameterError as exc:
            print(f"[learner] error: {exc}", file=sys.stderr)
            return 2
        executor = EventsExecutor()
        for n in nodes:
            executor.add_node(n)
        run = LearnerRun(node, executor, params, point, dmp, dmp_path, argv, _StopFlag(watch), live_view=live,
                         slots=slots)
        return run.run()
    finally:
        try:
            if run is not None:
                run.close()
            if live is not None:
                live.close()
            for slot in slots:
                slot.executor.shutdown(timeout_sec=1.0)
            teardown(nodes + [n for slot in slots for n in slot.nodes], executor, {})
        finally:
            watch.__exit__(None, None, None)


def _live_view(params: dict, point, log):
    """The Foxglove live view of ``live_view:=true`` (None when off), its learning curve
    starting from a resumed run's; ParameterError for a port in use or an address it cannot bind."""
    if not params["live_view"]:
        return None
    from ballcup_ros.ros.live_view import from_parameters
    curve = {} if point is None else {"returns": point.returns, "successes": point.successes}
    return from_parameters(params, robot=robot_from_file(params["robot_config"]),
                           run={"seed": params["seed"], "algorithm": params["algorithm"]},
                           info=lambda m: print(f"[learner] {m}", flush=True), warn=log.warn, **curve)


def _write_outputs(run_dir: Path, history, best, wall_time: float, writer) -> None:
    """Close the bag, write the plots, the summary and history.json."""
    coupling = getattr(getattr(history, "policy", None), "gains", None)
    gains = None if coupling is None else coupling.gains
    if writer is not None:
        writer.write_metadata("run", {"episodes": str(len(history.returns)),
                                      "first_catch": json.dumps(history.first_catch),
                                      "regular_success": json.dumps(history.regular_success),
                                      "final_weights": json.dumps(history.weights.ravel().tolist()),
                                      **({"final_gains": json.dumps(gains.ravel().tolist())} if gains is not None else {})})
        writer.close()
    plot_learning_curve(history.returns, history.successes, run_dir / "learning_curve.png",
                        algorithm=history.algorithm, seed=history.seed,
                        first_catch=history.first_catch, regular=history.regular_success)
    if best is not None:
        ep, record = best
        plot_episode_paths(record, run_dir / "best_episode.png",
                           title=f"best episode ({ep.index + 1}): return {ep.reward:.3f}",
                           crossing=ep.result.score.crossing)
    text = summary_text(history.returns, history.successes, history.first_catch,
                        history.regular_success, history.evaluation, history.seed, wall_time, run_dir)
    (run_dir / "summary.txt").write_text(text + "\n")
    (run_dir / "history.json").write_text(json.dumps({
        "seed": history.seed, "algorithm": history.algorithm, "options": history.options,
        "crossing_offset": history.crossing_offset,
        "returns": history.returns.tolist(), "successes": history.successes.tolist(),
        "first_catch": history.first_catch, "regular_success": history.regular_success,
        "final_weights": history.weights.tolist(),
        **({"final_gains": gains.tolist()} if gains is not None else {}),
        "evaluation": None if history.evaluation is None else {
            "return": history.evaluation.reward, "success": history.evaluation.success,
            "miss_distance": history.evaluation.miss_distance}}, indent=1))
    print("\n" + text, flush=True)
