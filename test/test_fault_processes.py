"""Faults across processes: the sim killed mid-episode under a running learner, the learner
stopped by signals (bag readable by mcap's own reader), message loss and delay in realtime
through the ``relay`` node, every node stopping promptly on SIGINT and SIGTERM."""
import json
import re
import signal
import sys
import time

import numpy as np
import pytest

from _graph import SWING_TICKS, ComposedGraph, dmp_file  # noqa: F401 (fixture)

pytestmark = pytest.mark.ros


def _exe(name):
    return [sys.executable, "-m", "ballcup_ros", name]


def _run_dir(base):
    (run,) = sorted(p for p in base.iterdir() if p.is_dir())
    return run


def _records(bag, name):
    return [{k: json.loads(v) for k, v in values.items()} for _, values in bag.metadata(name)]


def _assert_bag_finite(path):
    """Every message of the bag decodes (rosbags, an independent reader) and is finite."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    counts = {}

    def floats(msg):
        for name in getattr(msg, "__dataclass_fields__", {}):
            v = getattr(msg, name)
            if isinstance(v, float):
                yield v
            elif isinstance(v, np.ndarray) and v.dtype.kind == "f":
                yield from v.tolist()
            elif hasattr(v, "__dataclass_fields__"):
                yield from floats(v)
            elif isinstance(v, list):
                for item in v:
                    if hasattr(item, "__dataclass_fields__"):
                        yield from floats(item)
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert all(np.isfinite(list(floats(msg)))), conn.topic
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


# -- 1. the sim dies mid-episode ------------------------------------------------------------------

@pytest.mark.realtime
def test_sim_killed_mid_episode_the_learner_aborts_waits_and_continues(spawn, ros_env, free_domain_id,
                                                                       tmp_path, dmp_file, figures):
    from sensor_msgs.msg import JointState

    from ballcup_ros.io.bag import BagReader
    from ballcup_ros.ros.nodes._ros import qos
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    sim = spawn.exe("sim", env=env)
    others = [spawn.exe("torque", env=env), spawn.exe("dmp", "--ros-args", "-p", f"dmp_file:={dmp_file}", env=env)]
    for child in (sim, *others):
        child.wait_for("ready", timeout=30, stream="stderr")
    out = tmp_path / "runs"
    learner = spawn(_exe("learner") + ["--ros-args", "-p", "use_sim:=false", "-p", "episodes:=3",
                                       "-p", "evaluate_final:=false",
                                       "-p", f"output_dir:={out}", "-p", f"dmp_file:={dmp_file}",
                                       "-p", "robot_timeout:=60.0"], name="learner", env=env)
    learner.wait_for(r"episode +1/3", timeout=120)
    # watch the states and kill the sim when a movement is under way
    watcher = ComposedGraph(factories=[], domain_id=free_domain_id)
    try:
        seen = []
        watcher.client.create_subscription(JointState, "/joint_states", lambda m: seen.append(1), qos("stream"))
        deadline = time.monotonic() + 60
        while len(seen) < 300 and time.monotonic() < deadline:
            watcher.executor.spin_once(timeout_sec=0.05)
        assert len(seen) >= 300, learner.output()
    finally:
        watcher.close()
    sim.send_signal(signal.SIGKILL)
    # mid-movement the data-gap detector fires; on a loaded machine the watcher may only see the
    # tail of a movement and the kill then lands in the reset, where the reset call times out
    m = learner.wait_for(r"episode aborted: (no /joint_states for (\d+\.\d+) s|timed out after "
                         r"[\d.]+ s waiting for the response of /sim/reset)", timeout=30, stream="stderr")
    noticed_after = float(m.group(2)) if m.group(2) else None
    if noticed_after is not None:
        assert noticed_after < 1.0                        # the data-gap detector fired
    assert learner.poll() is None                         # waiting for the robot
    restarted = spawn.exe("sim", env=env)                  # the robot comes back
    assert learner.wait(timeout=180) == 0, learner.output()
    run = _run_dir(out)
    bag = BagReader(run / "episodes")
    assert bag.complete and bag.damage is None
    episodes = _records(bag, "episode")
    aborted = _records(bag, "aborted")
    assert [e["kind"] for e in episodes] == ["explore"] * 3                  # every episode kept
    assert [e["index"] for e in episodes] == [0, 1, 2]
    # the killed try (episode 2 or 3, whichever ran when the sim died), and on a loaded machine
    # maybe others (a gap in what the learner received)
    assert any(a["index"] in (1, 2) and ("no /joint_states" in a["reason"] or "/sim/reset" in a["reason"])
               for a in aborted), aborted
    for i, e in enumerate(episodes):
        assert e["attempts"] == 1 + len([a for a in aborted if a["index"] == i])
    history = json.loads((run / "history.json").read_text())
    assert len(history["returns"]) == 3                   # the aborted try was never fed
    live = [json.loads(msg.message.data)["kind"] for msg in bag.messages(["/learner/episode"])]
    assert live.count("aborted") == len(aborted)
    _assert_bag_finite(run / "episodes")
    for child in (restarted, *others):
        assert child.stop() == 0 and not child.killed, child.output()
    figures["sim killed mid-episode: noticed after [s]"] = noticed_after if noticed_after is not None \
        else "killed during the reset (service timeout)"
    figures["sim killed mid-episode: episodes lost"] = 3 - len(history["returns"])


# -- 2. signals to the learner: the bag is finished -------------------------------------------------

def test_learner_stopped_by_a_signal_leaves_a_bag_mcap_reads_without_repair(spawn, tmp_path, dmp_file):
    # SIGTERM here; SIGINT takes the same path (test_learner.py stops the learner with both)
    sig = signal.SIGTERM
    from mcap.reader import make_reader

    from ballcup_ros.io.bag import BagReader
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=50", "-p", f"output_dir:={out}",
                      "-p", f"dmp_file:={dmp_file}")
    child.wait_for(r"episode +1/50", timeout=120)
    child.send_signal(sig)
    assert child.wait(timeout=30) == 0, child.output()
    run = _run_dir(out)
    from ballcup_ros.io.bag import bag_file
    assert (run / "episodes" / "metadata.yaml").is_file()     # a rosbag2 bag folder
    with open(bag_file(run / "episodes"), "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        n = sum(1 for _ in reader.iter_messages())
    assert n == summary.statistics.message_count
    bag = BagReader(run / "episodes")
    assert bag.complete and bag.damage is None
    history = json.loads((run / "history.json").read_text())
    assert len(_records(bag, "episode")) == len(history["returns"]) >= 1
    assert (run / "learning_curve.png").stat().st_size > 0 and (run / "summary.txt").exists()


# -- 3. message loss and delay in realtime ------------------------------------------------------------

def _realtime_graph(spawn, env, dmp_file, sim_args=(), dmp_args=(), relay_args=()):
    children = [spawn.exe("sim", "--ros-args", "-p", "mode:=realtime", *sim_args, env=env),
                spawn.exe("torque", "--ros-args", "-p", "timing:=realtime", env=env),
                spawn.exe("dmp", "--ros-args", "-p", f"dmp_file:={dmp_file}", *dmp_args, env=env),
                spawn.exe("relay", "--ros-args", *relay_args, env=env)]
    for child in children:
        child.wait_for("ready", timeout=30, stream="stderr")
    return children


@pytest.mark.realtime
def test_lost_joint_states_are_flagged_not_fatal(spawn, ros_env, free_domain_id, tmp_path, dmp_file, figures):
    """20 % of /joint_states lost between the realtime sim and everyone else: the learner runs
    its episode, flags its gaps in the record (gaps, max_gap) and learns from it; the movement
    keeps its duration (the dmp node indexes the reference by stamp)."""
    from ballcup_ros.io.bag import BagReader
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    # the guards against a stalled robot (a stamp step beyond 0.05 s, 0.5 s without a state, the
    # relayed states arriving later than the poses) are tested on their own; relaxed here, a
    # loaded machine's stall is not what this test is about
    children = _realtime_graph(
        spawn, env, dmp_file, sim_args=["-r", "/joint_states:=/raw/joint_states"],
        dmp_args=["-p", "max_stamp_step:=0.5"],
        relay_args=["-p", "input_topic:=/raw/joint_states", "-p", "output_topic:=/joint_states",
                    "-p", "message_type:=sensor_msgs/msg/JointState", "-p", "drop:=0.2", "-p", "seed:=4"])
    out = tmp_path / "runs"
    learner = spawn.run(_exe("learner") + ["--ros-args", "-p", "use_sim:=false", "-p", "episodes:=1",
                                           "-p", "evaluate_final:=false", "-p", f"output_dir:={out}",
                                           "-p", "data_timeout:=2.0", "-p", "gap_limit:=0.5",
                                           "-p", "max_clock_skew:=0.5",   # the relay lags on a slow machine
                                           "-p", "host_check.duration:=0",
                                           "-p", f"dmp_file:={dmp_file}"], env=env, timeout=120)
    assert learner.returncode == 0, learner.output()
    run = _run_dir(out)
    bag = BagReader(run / "episodes")
    (ep,) = _records(bag, "episode")
    assert ep["kind"] == "explore" and ep["attempts"] == 1 and not _records(bag, "aborted")
    assert ep["gaps"]["joint_states"] > 100                # ~20 % of ~1500 ticks
    assert 0.002 < ep["max_gap"] < 0.5                    # lost ticks, flagged (a loaded machine stalls too)
    # the progress line names gaps longer than 3 sample periods and 10 ms (shorter ones are jitter)
    assert ("data gaps" in learner.stdout()) == (ep["longest_gap"]["joint_states"] > max(0.01, 3 / ep["rates_hz"]["joint_states"]))
    ticks = (ep["last_stamp_ns"] - ep["first_stamp_ns"]) // 2_000_000 + 1
    assert SWING_TICKS <= ticks <= SWING_TICKS + 10        # the movement + 1 s settle, not stretched
    figures["realtime, 20 % /joint_states lost: missing ticks, max gap [s]"] = (ep["gaps"]["joint_states"], ep["max_gap"])
    for child in children:
        assert child.stop() == 0 and not child.killed, child.output()


@pytest.mark.realtime
def test_delayed_references_make_the_watchdog_hold_the_posture(spawn, ros_env, free_domain_id, dmp_file, figures):
    """/dmp/reference delivered 0.5 s late (ten times the 0.05 s watchdog): the torque node
    holds the arm where it is instead of following stale references."""
    from ballcup_ros.motion.dmp import DMP
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    # the dmp node's guard against lost states is tested on its own: on a loaded machine its
    # subscription drops states it was too busy to take, which is not what this tests
    children = _realtime_graph(
        spawn, env, dmp_file, dmp_args=["-r", "/dmp/reference:=/raw/dmp/reference", "-p", "max_stamp_step:=0.5"],
        relay_args=["-p", "input_topic:=/raw/dmp/reference", "-p", "output_topic:=/dmp/reference",
                    "-p", "message_type:=trajectory_msgs/msg/JointTrajectory", "-p", "delay:=0.5"])
    client = ComposedGraph(factories=[], domain_id=free_domain_id)
    try:
        client.robot.wait_for_robot(20)
        dmp = DMP.load(dmp_file)
        rec = client.robot.run(dmp.weights)
        torque = client.status("/torque/status")
    finally:
        client.close()
    _, q_plan, _, _ = dmp.rollout()
    moved = float(np.max(np.abs(rec.q - rec.q[0])))
    assert np.ptp(q_plan, axis=0).max() > 0.3              # what the movement would have done
    assert moved < 0.02, moved                             # what the arm did: it held
    assert torque["watchdog_holds"] >= 1
    figures["realtime, references 0.5 s late: arm moved [rad]"] = round(moved, 4)
    for child in children:
        assert child.stop() == 0 and not child.killed, child.output()


@pytest.mark.realtime
def test_delayed_commands_still_track_within_the_limits(spawn, ros_env, free_domain_id, dmp_file, figures):
    """Torque commands delivered 10 ms (5 ticks) late to the realtime sim: the episode completes,
    every state is finite and no applied torque exceeds the effort limits. The loop is not
    designed for actuation delay: on a quiet machine it tracks, on a loaded one the wrist joints
    oscillate, the torque node's state guard brakes, and a joint may reach its stop - tracking,
    safety stops and the worst excursion beyond a position limit are reported, not asserted
    (docs/reliability.md). The dmp node's guard against lost states is relaxed: on a loaded
    machine its subscription drops states it was too busy to take, which is not what this tests."""
    from ballcup_ros.motion.dmp import DMP
    from ballcup_ros.robot.description import joint_limits
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    children = [spawn.exe("sim", "--ros-args", "-p", "mode:=realtime", env=env),
                spawn.exe("torque", "--ros-args", "-p", "timing:=realtime",
                          "-r", "/effort_controller/commands:=/raw/commands", env=env),
                spawn.exe("dmp", "--ros-args", "-p", f"dmp_file:={dmp_file}", "-p", "max_stamp_step:=0.5",
                          env=env),
                spawn.exe("relay", "--ros-args", "-p", "input_topic:=/raw/commands",
                          "-p", "output_topic:=/effort_controller/commands",
                          "-p", "message_type:=std_msgs/msg/Float64MultiArray", "-p", "delay:=0.01", env=env)]
    for child in children:
        child.wait_for("ready", timeout=30, stream="stderr")
    client = ComposedGraph(factories=[], domain_id=free_domain_id)
    try:
        client.robot.wait_for_robot(20)
        rec = client.robot.run(DMP.load(dmp_file).weights)
        relay = client.status("/relay/status")
        torque = client.status("/torque/status")
    finally:
        client.close()
    lim = joint_limits()
    rms = float(np.sqrt(np.nanmean((rec.q - rec.q_ref) ** 2)))
    assert np.all(np.isfinite(rec.q)) and len(rec) >= SWING_TICKS - 5
    assert np.all(np.abs(rec.effort) <= lim.effort + 1e-9)
    assert relay["forwarded"] > 1000 and relay["dropped"] == 0
    beyond = float(np.max(np.maximum(lim.lower - rec.q, rec.q - lim.upper)))
    if beyond > 0:
        assert torque["safety_stops"] >= 1              # the guard saw it and braked
    figures["realtime, commands 10 ms late: tracking RMS [rad], safety stops, max beyond a limit [rad]"] = (
        round(rms, 4), torque["safety_stops"], round(max(beyond, 0.0), 4))
    for child in children:
        assert child.stop() == 0 and not child.killed, child.output()


# -- 7. every node stops promptly -----------------------------------------------------------------------

@pytest.mark.parametrize("exe, args", [
    ("dmp", []), ("relay", []),
    ("sim", ["-p", "mode:=realtime"]),                     # busy: 500 Hz
])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_every_node_exits_promptly_on_signals(spawn, ros_env, free_domain_id, exe, args, sig):
    env = dict(ros_env, ROS_DOMAIN_ID=str(free_domain_id))
    child = spawn.exe(exe, "--ros-args", *args, env=env)
    child.wait_for("ready", timeout=30, stream="stderr")
    child.send_signal(sig)
    assert child.wait(timeout=5.0) == 0, child.output()


def test_a_hung_node_is_ended_by_the_signal_watch(spawn, tmp_path):
    """A process whose main thread hangs in a wait (like rclpy's shutdown futex wait, stack.md)
    still ends within the grace period after SIGTERM."""
    script = tmp_path / "hang.py"
    script.write_text(
        "import sys, threading\n"
        "from ballcup_ros.ros.nodes._ros import SignalWatch\n"
        "with SignalWatch('hang', grace=1.0, status=0):\n"
        "    print('ready', file=sys.stderr, flush=True)\n"
        "    lock = threading.Lock()\n"
        "    lock.acquire()\n"
        "    lock.acquire()\n")                         # waits forever
    child = spawn([sys.executable, str(script)])
    child.wait_for("ready", timeout=30, stream="stderr")
    t0 = time.monotonic()
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=10) == 0, child.output()
    assert "exiting now" in child.stderr()
    assert time.monotonic() - t0 < 10
