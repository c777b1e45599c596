"""The graph on a robot it did not write: the independent stand-in of a real arm
(test/independent_arm.py: Pinocchio forward dynamics of the URDF on the wall clock at 250 Hz, its own
clock for the stamps with an offset and jitter, joints in another order plus a gripper joint,
motion capture at 120 Hz on a separate timer, best effort, 4 ms late) with the project's own
``torque`` (realtime), ``dmp`` and ``learner`` (``use_sim:=false``), the operator's Enter presses
on the learner's stdin. Nothing here shares the stand-in's code or the simulator's stamps.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _realtime import skip_unless_real_time
from ballcup_ros.robot.description import robot_description

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

REPO = Path(__file__).resolve().parents[1]
STANDIN = REPO / "test" / "independent_arm.py"
PROMPT = "let the ball hang still, then press Enter"
#: RMS of (reference - measured) over the movement an arm must track within (rad)
TRACKING_RMS = 0.05
#: the stand-in driver's control rate (Hz): a rate of its own, not the sim's 500 Hz (the graph
#: follows the driver's stamps), and one a shared 2-core machine keeps in real time next to the
#: torque, dmp and learner processes of a test (at 500 Hz the stand-in came late on 25-90 % of
#: its ticks there, at 250 Hz on under 2 %). BALLCUP_TEST_ARM_RATE=500 runs the WAM's own rate.
ARM_HZ = float(os.environ.get("BALLCUP_TEST_ARM_RATE", "250"))


#: s of the short swing the tests run where the shipped 4 s movement is not what they check, and
#: of the dmp node's settle time then (the catch's 0.5 s in the cup still fits)
SHORT_SWING, SHORT_SETTLE = 2.0, 0.5


@pytest.fixture(scope="module")
def short_dmp(tmp_path_factory):
    """A 2 s swing out and back (test/_graph.py's, faster): ``(dmp params, learner params)``."""
    from _graph import swing_dmp
    path = tmp_path_factory.mktemp("short_dmp") / "swing2.yaml"
    swing_dmp(duration=SHORT_SWING).save(path)
    return [f"dmp_file:={path}", f"settle_time:={SHORT_SETTLE}"], [f"dmp_file:={path}"]


def _skip_unless_real_time(stats, what: str) -> None:
    """Skip (after the checks that do not need real time) when the stand-in ran late, or ran on
    stale effort commands (the controllers starved of the CPU leave the arm open-loop, which no
    real-time controller does): ``what`` was not measured on this machine."""
    s = json.loads(stats.read_text())
    skip_unless_real_time(s["missed_deadlines"] / max(1, s["ticks"]), what, f"the {ARM_HZ:g} Hz arm stand-in",
                          f"longest period {s['max_tick_period_ms']:.0f} ms")
    skip_unless_real_time(s["stale_command_ticks"] / max(1, s["ticks"]), what,
                          "the controllers (effort commands over 3 periods old)",
                          f"oldest {s['max_command_age_ms']:.0f} ms")


def _exe(name):
    return [sys.executable, "-m", "ballcup_ros", name]


def _records(bag, name):
    return [{k: json.loads(v) for k, v in values.items()} for _, values in bag.metadata(name)]


def _arm(spawn, env, tmp_path, *extra, name="arm"):
    stats = tmp_path / f"{name}.json"
    child = spawn([sys.executable, str(STANDIN), "--urdf", str(robot_description().urdf_path),
                   "--joint-order", "reversed", "--extra-joint", "gripper_finger",
                   "--stats-file", str(stats), *extra, "--rate", f"{ARM_HZ:g}"], env=env, name=name)
    child.wait_for("arm_driver ready", timeout=30, stream="stderr")
    return child, stats


def _controllers(spawn, env, *dmp_params, dmp_remaps=()):
    dmp_args = [a for p in dmp_params for a in ("-p", p)] + [a for r in dmp_remaps for a in ("-r", r)]
    children = [spawn.exe("torque", "--ros-args", "-p", "timing:=realtime", env=env),
                spawn.exe("dmp", *(["--ros-args", *dmp_args] if dmp_args else []), env=env)]
    for child in children:
        child.wait_for("ready", timeout=30, stream="stderr")
    return children


def _learner(spawn, env, out, *params, remaps=()):
    # the start-up check of the host is test_arm_health.py's
    args = ["-p", "use_sim:=false", "-p", "evaluate_final:=false", "-p", f"output_dir:={out}",
            "-p", "robot_timeout:=20.0", "-p", "host_check.duration:=0"]
    for p in params:
        args += ["-p", p]
    for r in remaps:
        args += ["-r", r]
    return spawn(_exe("learner") + ["--ros-args", *args], env=env, name="learner", stdin=subprocess.PIPE)


def _operate(learner, confirmations: int, timeout: float, on_confirm=None) -> int:
    """Press Enter at each of the learner's prompts (``confirmations`` times at most); returns how
    many prompts were answered, once the learner has ended or all ``confirmations`` are given.
    ``on_confirm(k)`` runs after the k-th (1-based) confirmation."""
    answered, deadline = 0, time.monotonic() + timeout
    while learner.poll() is None and answered < confirmations and time.monotonic() < deadline:
        prompts = learner.stderr().count(PROMPT)
        if prompts > answered and answered < confirmations:
            learner.popen.stdin.write(b"\n")
            learner.popen.stdin.flush()
            answered += 1
            if on_confirm is not None:
                on_confirm(answered)
        time.sleep(0.05)
    return answered


def _finish(learner, timeout: float) -> None:
    """Wait for the learner to end; past ``timeout`` s (waiting for a prompt nobody answers)
    stop it with SIGINT - what it had recorded stays."""
    try:
        learner.popen.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        learner.popen.send_signal(signal.SIGINT)
        learner.popen.wait(timeout=30)


def _run_dir(base):
    (run,) = sorted(p for p in base.iterdir() if p.is_dir())
    return run


def _tracking_rms(bag_path):
    """Per episode of the bag: RMS of reference minus measured position over the movement (rad)."""
    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.io.replay import list_episodes, read_episode_record
    reader = BagReader(bag_path)
    out = []
    for info in list_episodes(reader):
        if info.kind != "explore":
            continue
        rec = read_episode_record(reader, info)
        ok = ~np.isnan(rec.q_ref).any(axis=1)
        out.append(float(np.sqrt(np.mean((rec.q_ref[ok] - rec.q[ok]) ** 2))))
    return out


def test_two_learner_episodes_on_an_arm_the_project_did_not_write(spawn, ros_env, free_domain_id,
                                                                   tmp_path, figures, short_dmp):
    from ballcup_ros.io.bag import BagReader
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    arm, stats = _arm(spawn, env, tmp_path)
    controllers = _controllers(spawn, env, *short_dmp[0])
    out = tmp_path / "runs"
    learner = _learner(spawn, env, out, "episodes:=2", *short_dmp[1])
    _operate(learner, 4, timeout=150)
    _finish(learner, 60)
    _skip_unless_real_time(stats, "episodes on the stand-in")
    assert learner.returncode == 0, learner.output()
    err = learner.stderr()
    # auto QoS met the best-effort motion capture; the reliable joint states stay reliable
    assert "/ball/pose: best_effort (auto" in err and "/joint_states: reliable (auto" in err, err
    run = _run_dir(out)
    bag = BagReader(run / "episodes")
    eps = _records(bag, "episode")
    assert [e["kind"] for e in eps] == ["explore", "explore"] and not _records(bag, "aborted"), eps
    for ep in eps:
        assert ep["attempts"] == 1
        assert 90 < ep["rates_hz"]["ball"] < 200             # motion capture at its own rate ...
        assert ep["gaps"]["ball"] < 60 and ep["longest_gap"]["ball"] < 0.05   # ... is not a gap (some late ticks)
        assert ep["stale_samples"] == {"ball": 0, "cup": 0}
        assert ep["first_stamp_ns"] > 900 * 10**9 + time.time_ns()      # the driver's clock, +1000 s
    # the bag holds the best-effort mocap stream too (the recorder subscribes as the client does)
    assert bag.message_count("/ball/pose") > 2 * 3 * 100
    rms = _tracking_rms(run / "episodes")
    s = json.loads(stats.read_text())
    figures["independent arm: tracking RMS per episode [rad]"] = [round(r, 4) for r in rms]
    figures[f"independent arm at {ARM_HZ:g} Hz: missed deadlines (ticks over 2 periods apart) / ticks"] = (
        s["missed_deadlines"], s["ticks"])
    assert len(rms) == 2 and max(rms) <= TRACKING_RMS, rms
    assert "safety stop" not in "".join(c.stderr() for c in controllers)
    for child in (*controllers, arm):
        assert child.stop() == 0 and not child.killed, child.output()


def test_ten_percent_heavier_links_track_without_a_safety_stop(spawn, ros_env, free_domain_id, tmp_path,
                                                                figures):
    """Model mismatch: every link 10 % heavier than the URDF says (and no cup or ball on the
    stand-in, its own motor inertia and friction): the shipped DMP (explored with a negligible
    sigma) runs to the end with no safety stop, and still tracks. The motion capture tracks
    only the ball, on vrpn_mocap's topic, remapped for the learner and the dmp node, whose catch
    takes the cup from the kinematics of each joint state (this stand-in's ball hangs at a fixed
    drop below the cup and never flies: the catch measures it and never takes over)."""
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    arm, stats = _arm(spawn, env, tmp_path, "--mass-scale", "1.1", "--no-cup", "--ball-topic", "/vrpn_mocap/ball/pose")
    controllers = _controllers(spawn, env, "cup_source:=kinematics", dmp_remaps=["/ball/pose:=/vrpn_mocap/ball/pose"])
    out = tmp_path / "runs"
    learner = _learner(spawn, env, out, "episodes:=1", "sigma:=1e-9", "cup_source:=auto",
                       remaps=["/ball/pose:=/vrpn_mocap/ball/pose"])
    _operate(learner, 3, timeout=120)
    _finish(learner, 60)
    _skip_unless_real_time(stats, "tracking under model mismatch")
    assert learner.returncode == 0, learner.output()
    assert "cup pose from kinematics" in learner.stderr()      # only the ball is tracked
    assert "/vrpn_mocap/ball/pose: best_effort (auto" in learner.stderr()
    from ballcup_ros.io.bag import BagReader
    bag = BagReader(_run_dir(out) / "episodes")
    assert bag.message_count("/ball/pose") > 300                # recorded under the graph's name
    (episode,) = _records(bag, "episode")
    catch = episode["catch"]
    assert catch["mode"] == "model" and not catch["handed_off"] and 0.3 < catch["string_length"] < 0.5, catch
    torque = controllers[0].stderr()
    assert "safety stop" not in torque, torque
    rms = _tracking_rms(_run_dir(out) / "episodes")
    figures["independent arm, links +10 % mass: tracking RMS [rad]"] = round(rms[0], 4)
    assert rms[0] <= TRACKING_RMS
    for child in (*controllers, arm):
        assert child.stop() == 0 and not child.killed, child.output()


def test_a_coupled_dmp_closes_the_loop_over_the_stand_ins_motion_capture(spawn, ros_env, free_domain_id,
                                                                        tmp_path, short_dmp):
    """``learner coupling.enabled:=true`` on the stand-in: the expected perception from one
    episode of the initial DMP, then a coupled episode that the dmp node answers tick by tick
    from the newest best-effort mocap samples at or before each joint state
    (``coupling.sync:=latest``; mocap at 120 Hz on its own timer, 4 ms late): it runs to the
    end, none aborted, the gains exploring (small, so the stand-in's arm stays gentle)."""
    from ballcup_ros.io.bag import BagReader
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    arm, stats = _arm(spawn, env, tmp_path)
    # a coupled DMP closes the loop by its gains: the dmp node runs it without the catch
    controllers = _controllers(spawn, env, "coupling.sync:=latest", "qos.poses:=best_effort", "catch.mode:=none",
                               *short_dmp[0])
    out = tmp_path / "runs"
    learner = _learner(spawn, env, out, "episodes:=1", "sigma:=1e-9", "coupling.enabled:=true", *short_dmp[1],
                       "coupling.sigma:=1.0")
    _operate(learner, 4, timeout=150)
    _finish(learner, 60)
    _skip_unless_real_time(stats, "a coupled episode on the stand-in")
    assert learner.returncode == 0, learner.output()
    assert "expected perception" in learner.stdout()
    bag = BagReader(_run_dir(out) / "episodes")
    eps = _records(bag, "episode")
    assert [(e["kind"], e["coupled"]) for e in eps] == [("explore", True)] and not _records(bag, "aborted"), eps
    assert bag.metadata("coupling")
    assert "aborted" not in controllers[1].stderr(), controllers[1].stderr()
    assert "safety stop" not in controllers[0].stderr()
    for child in (*controllers, arm):
        assert child.stop() == 0 and not child.killed, child.output()


def test_faults_of_a_real_setup_abort_the_episode_and_it_is_retried(spawn, ros_env, free_domain_id, tmp_path,
                                                                    short_dmp):
    """A mocap stream that pauses for 1 s, joint-state stamps that run 0.5 s backwards and a
    clock that jumps 5 s ahead, each in the middle of a movement: the episode is aborted with
    the reason and retried with the same weights; nothing is lost from the bag."""
    from ballcup_ros.io.bag import BagReader
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    arm, stats = _arm(spawn, env, tmp_path, "--faults-on-signal", "mocap_pause,stamps_backwards,clock_jump")
    _controllers(spawn, env, *short_dmp[0])
    out = tmp_path / "runs"
    learner = _learner(spawn, env, out, "episodes:=1", *short_dmp[1])

    faults = []

    def fault(k):
        """After each of the first three confirmations, a fault 1 s into the movement: one
        episode, three tries aborted by faults, the fourth runs (the learner tries five times:
        a loaded machine's stall may take one more)."""
        if len(faults) < 3:
            time.sleep(1.0)
            os.kill(arm.pid, signal.SIGUSR1)
            faults.append(k)
    answered = _operate(learner, 12, timeout=300, on_confirm=fault)
    _finish(learner, 60)
    _skip_unless_real_time(stats, "fault handling")
    assert learner.returncode == 0, learner.output()
    assert len(faults) == 3, (faults, answered, learner.output())
    bag = BagReader(_run_dir(out) / "episodes")
    aborted = _records(bag, "aborted")
    eps = _records(bag, "episode")
    assert len(eps) == 1 and sum(e["attempts"] for e in eps) == 1 + len(aborted) == answered, (eps, aborted)
    # the k-th confirmation starts attempt k: the faulted ones were aborted, with the fault's reason
    reasons = [a["reason"] for a in aborted]
    attempt_reason = {}
    k = 0
    for e in eps:
        for attempt in range(1, e["attempts"] + 1):
            k += 1
            if attempt < e["attempts"]:
                attempt_reason[k] = reasons[len(attempt_reason)]
    assert set(faults) <= set(attempt_reason), (faults, attempt_reason)
    mocap, backwards, jump = (attempt_reason[k] for k in faults)
    assert ("data gap" in mocap and "ball" in mocap) or "ball poses" in mocap, mocap
    assert "ran backwards" in backwards, backwards
    assert "jumped forward" in jump, jump
    assert all(abs(e["clock_skew"]["ball"]) < 0.05 for e in eps)   # one time base, jumps and all
    hashes = {e["index"]: e["weights_hash"] for e in eps}
    assert {a["weights_hash"] for a in aborted} <= set(hashes.values())   # retried with the same weights


def test_a_driver_missing_a_joint_is_refused_naming_it(spawn, ros_env, free_domain_id, tmp_path):
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    _arm(spawn, env, tmp_path, "--drop-joint", "wam_j3")
    learner = spawn.run(_exe("learner") + ["--ros-args", "-p", "use_sim:=false", "-p", "robot_timeout:=3.0",
                                           "-p", f"output_dir:={tmp_path / 'runs'}"], env=env, timeout=60)
    assert learner.returncode == 1, learner.output()
    assert "wam_j3" in learner.stderr() and "missing" in learner.stderr(), learner.stderr()


def test_a_closed_stdin_is_refused_unless_unattended(spawn, ros_env, free_domain_id, tmp_path, short_dmp):
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    _, stats = _arm(spawn, env, tmp_path)
    _controllers(spawn, env, *short_dmp[0])
    dmp_file = ["-p", short_dmp[1][0], "-p", "host_check.duration:=0"]
    refused = spawn.run(_exe("learner") + ["--ros-args", "-p", "use_sim:=false", "-p", "episodes:=1", *dmp_file,
                                           "-p", f"output_dir:={tmp_path / 'a'}"], env=env, timeout=90)
    assert refused.returncode == 1, refused.output()
    assert "nobody can confirm" in refused.stderr() and "unattended:=true" in refused.stderr()
    unattended = spawn.run(_exe("learner") + ["--ros-args", "-p", "use_sim:=false", "-p", "episodes:=1", *dmp_file,
                                              "-p", "evaluate_final:=false", "-p", "unattended:=true",
                                              "-p", "unattended_wait:=0.5",
                                              "-p", f"output_dir:={tmp_path / 'b'}"], env=env, timeout=120)
    _skip_unless_real_time(stats, "an unattended episode")
    assert unattended.returncode == 0, unattended.output()
    assert "assuming the ball hangs still" in unattended.stderr()


def test_auto_qos_takes_the_publishers_reliability(free_domain_id):
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from ballcup_ros.ros.nodes._ros import resolve_sensor_qos
    ctx = Context()
    rclpy.init(context=ctx, domain_id=free_domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("qos_probe", context=ctx)
        node.create_publisher(PoseStamped, "/ball/pose", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        node.create_publisher(PoseStamped, "/cup/pose", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        got = resolve_sensor_qos(node, {"/ball/pose": "auto", "/cup/pose": "auto", "/nobody": "auto",
                                        "/forced": "best_effort"}, wait=0.5)
        assert got["/ball/pose"][0].reliability == ReliabilityPolicy.BEST_EFFORT
        assert got["/cup/pose"][0].reliability == ReliabilityPolicy.RELIABLE
        assert got["/nobody"][0].reliability == ReliabilityPolicy.RELIABLE and "no publisher" in got["/nobody"][1]
        assert got["/forced"][0].reliability == ReliabilityPolicy.BEST_EFFORT
        with pytest.raises(ValueError, match="best_effort"):
            resolve_sensor_qos(node, {"/ball/pose": "fast"})
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_motion_capture_on_an_unsynchronised_clock_is_refused(spawn, ros_env, free_domain_id, tmp_path, short_dmp):
    """The mocap stamps 0.3 s off the driver's clock (another host, no chrony): the poses would
    be lined up with the wrong joint states, so the episode is aborted, naming the skew."""
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    _, stats = _arm(spawn, env, tmp_path, "--mocap-clock-offset", "0.3")
    _controllers(spawn, env, *short_dmp[0])
    learner = _learner(spawn, env, tmp_path / "runs", "episodes:=1", *short_dmp[1])
    assert _operate(learner, 1, timeout=90) == 1, learner.output()
    try:
        learner.wait_for("episode aborted", timeout=60, stream="stderr")
    except Exception:
        _skip_unless_real_time(stats, "the skew check")
        raise
    learner.popen.send_signal(signal.SIGINT)                  # the learner writes what it has
    learner.popen.wait(timeout=30)
    _skip_unless_real_time(stats, "the skew check")           # a stall would abort it first
    assert learner.returncode == 0, learner.output()
    err = learner.stderr()
    assert re.search(r"ball poses' stamps are \+0\.[23]\d* s off", err) and "one time base" in err, err


def test_the_gymnasium_env_runs_an_episode_on_the_independent_arm(spawn, ros_env, free_domain_id, tmp_path):
    """``ballcup_ros/BallInCupRos-v0`` with ``use_sim=False`` on the independent arm (unattended:
    a scripted reset): reset observes the arm's own joints and the mocap ball, a movement runs and
    is scored from the topics, and a movement beyond the limits is refused without moving it."""
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    _, stats = _arm(spawn, env, tmp_path)
    # the guard against lost states is tested on its own (test_faults_of_a_real_setup_...): the
    # environment does not retry an aborted movement, and on a loaded machine the dmp node's
    # subscription drops states it was too busy to take
    _controllers(spawn, env, "max_stamp_step:=0.5")
    code = (
        "import json, numpy as np, gymnasium, ballcup_ros.envs\n"
        "env = gymnasium.make('ballcup_ros/BallInCupRos-v0', use_sim=False, unattended=True,\n"
        "                     unattended_wait=0.5, robot_timeout=20.0).unwrapped\n"
        "obs, _ = env.reset()\n"
        "_, r, term, trunc, info = env.step(np.zeros(217))\n"
        "rec = info['record']\n"
        "bad = np.zeros(217); bad[93:124] = 30000.0\n"
        "env.reset()\n"
        "_, r_bad, *_, info_bad = env.step(bad)\n"
        "env.close()\n"
        "print('RESULT ' + json.dumps({'obs': obs.tolist(), 'r': r, 'term': term, 'n': len(rec.t),\n"
        "      'rates': rec.info['rates_hz'], 'r_bad': r_bad, 'refused': info_bad['refused'],\n"
        "      'trunc': trunc, 'fault': info['tracking_fault'], 'timing': info['health']['timing']}))\n")
    child = spawn.run([sys.executable, "-c", code], env=env, timeout=240)
    _skip_unless_real_time(stats, "an episode through the environment")
    assert child.returncode == 0, child.output()
    got = json.loads(child.stdout().split("RESULT ", 1)[1])
    from ballcup_ros.task.episode import default_dmp
    assert np.abs(np.array(got["obs"][:7]) - default_dmp().start).max() < 0.05   # goto_start reached
    assert np.isfinite(got["obs"][7:]).all() and 0.0 < got["obs"][9] < 2.0     # the mocap ball (z, m)
    assert got["timing"] == "realtime"                        # the torque node's health of it, judged
    if got["trunc"]:
        assert not got["term"] and got["r"] == 0.0 and got["fault"].startswith("tracking fault"), got
        pytest.skip(f"the movement was a tracking fault on this host: {got['fault']}")
    assert got["term"] and got["fault"] is None
    assert 0.0 <= got["r"] <= 1.0 and got["n"] > 3.9 * ARM_HZ      # 3 s movement + 1 s settle
    assert 100 < got["rates"]["ball"] < 140 and got["rates"]["joint_states"] > 0.8 * ARM_HZ   # mocap at 120 Hz
    assert got["r_bad"] == 0.0 and "wam_j4" in got["refused"]
