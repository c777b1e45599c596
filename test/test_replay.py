"""Replay from MCAP (issue 6): episodes of a learner bag listed, played back over ROS with
/clock, re-simulated (0 departure on this simulator, centimetres on another world), rewards
recomputed offline, learning resumed after SIGKILL (identical history), video, bad input.

The reference bag is recorded once per module by the real learner executable (2 episodes +
the final evaluation, over topics). Expectations are checked against independent readers
(mcap's StreamReader on the raw file, the learner's history.json) or independent
computations, not against the replay code itself."""
from __future__ import annotations

import json
import os
import signal
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Metadata
from mcap.stream_reader import StreamReader

from _bags import write_episode_bag as _write_bag
from _graph import SWING_TICKS, dmp_file  # noqa: F401 (fixture)
from ballcup_ros.io import replay
from ballcup_ros.io.bag import BagReader

PY = sys.executable
SEED = 4


def _exe(*args):
    return [PY, "-m", "ballcup_ros", *args]


def _run_learner(out: Path, *extra, timeout=240):
    proc = subprocess.run(_exe("learner", "--ros-args", "-p", f"output_dir:={out}", *extra),
                          capture_output=True, text=True, timeout=timeout, env=dict(os.environ),
                          cwd=str(out.parent), start_new_session=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (run,) = sorted(p for p in out.iterdir() if p.is_dir())
    return run


@pytest.fixture(scope="module")
def learned(tmp_path_factory, dmp_file):
    """A learner run: 2 episodes + final evaluation, seed 4: (run dir, bag path)."""
    out = tmp_path_factory.mktemp("learned") / "runs"
    run = _run_learner(out, "-p", "episodes:=2", "-p", f"seed:={SEED}", "-p",
                       f"dmp_file:={dmp_file}")
    return run, run / "episodes"


def _segments(path: Path):
    """Independent of ballcup_ros.io.bag: mcap's StreamReader over the file, messages grouped by
    the 'episode' metadata records that follow them: [[(topic, log_time, data), ...], ...]."""
    from ballcup_ros.io.bag import bag_file
    segments, current, channels = [], [], {}
    with open(bag_file(path), "rb") as f:
        for rec in StreamReader(f).records:
            if type(rec).__name__ == "Channel":
                channels[rec.id] = rec.topic
            elif type(rec).__name__ == "Message":
                current.append((channels[rec.channel_id], rec.log_time, rec.data))
            elif isinstance(rec, Metadata) and rec.name == "episode":
                segments.append(current)
                current = []
    return segments


# ---------------------------------------------------------------------------- selection, timing
def test_selection_parsing_and_errors():
    assert replay.parse_selection("all") is None
    assert replay.parse_selection("3-7") == [3, 4, 5, 6, 7]
    assert replay.parse_selection(" 2, 5-6 ,final") == [2, 5, 6, "final"]
    for bad in ("", "0", "7-3", "x", "1-", "-2"):
        with pytest.raises(ValueError, match="episode"):
            replay.parse_selection(bad)


def test_playback_scales_recorded_timing_and_plays_episodes_back_to_back():
    a, b = object(), object()
    msgs = [(a, "/x", "t", 1_000_000_000, b""), (a, "/x", "t", 1_500_000_000, b""),
            (b, "/x", "t", 9_000_000_000, b""), (b, "/x", "t", 9_250_000_000, b"")]
    got = [round(t, 12) for t, _ in replay.playback(msgs, rate=2.0)]
    # episode a: 0, 0.5 s / 2; episode b starts where a ended (0.25 s), then + 0.25 s / 2
    assert got == [0.0, 0.25, 0.25, 0.375]
    with pytest.raises(ValueError, match="rate"):
        list(replay.playback(msgs, rate=0.0))


# ---------------------------------------------------------------------------- 1. listing, play
@pytest.mark.ros
def test_list_episodes_agrees_with_the_learners_history(learned):
    run, bag = learned
    history = json.loads((run / "history.json").read_text())
    eps = replay.list_episodes(BagReader(bag))
    assert [e.label for e in eps] == ["1", "2", "final"]
    assert [e.ret for e in eps[:2]] == history["returns"]
    assert [e.success for e in eps[:2]] == history["successes"]
    assert eps[2].ret == history["evaluation"]["return"]
    assert all(e.weights.shape == (7, 31) for e in eps)
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={bag}", "-p", "list:=true"),
                           capture_output=True, text=True, timeout=60)
    assert child.returncode == 0, child.stderr
    rows = [l.split() for l in child.stdout.splitlines() if l.strip()[:1].isdigit()
            or l.strip().startswith("final")]
    assert [r[0] for r in rows] == ["1", "2", "final"]
    assert [float(r[2]) for r in rows[:2]] == pytest.approx(history["returns"], abs=6e-5)
    for row, e in zip(rows, eps):
        assert row[4] == ("-" if e.t_c is None else f"{e.t_c:.3f}")


@pytest.mark.ros
def test_replay_republishes_an_episode_in_order_with_the_clock(learned, spawn):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from ballcup_ros.ros.interfaces import message_class
    _, bag = learned
    expected = _segments(bag)[1]                     # episode 2, from the raw file
    types = BagReader(bag).topics()
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("replay_listener", context=ctx)
    got: dict[str, list] = {}
    clock: list[int] = []
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                         reliability=ReliabilityPolicy.RELIABLE)
    for topic in sorted({t for t, _, _ in expected}):
        got[topic] = []
        node.create_subscription(message_class(types[topic]), topic,
                                 lambda data, t=topic: got[t].append(bytes(data)), profile,
                                 raw=True)

    def on_clock(msg):
        clock.append(msg.clock.sec * 10**9 + msg.clock.nanosec)
    from rosgraph_msgs.msg import Clock
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        # the replay starts once /clock has a subscriber; that one is made only when every
        # other subscription here has matched the replay's publishers (volatile topics: a
        # message sent before the match is not delivered)
        child = spawn.exe("replay", "--ros-args", "-p", f"bag:={bag}", "-p", "episode:=2",
                          "-p", "rate:=2.0", "-p", "wait_for:=/clock", "-p", "start_delay:=0.5")
        subs = list(node.subscriptions)
        deadline = time.monotonic() + 60
        while not all(s.get_publisher_count() > 0 for s in subs):
            assert time.monotonic() < deadline and child.poll() is None, child.output()
            executor.spin_once(timeout_sec=0.05)
        node.create_subscription(Clock, "/clock", on_clock, profile)
        want_counts = {t: sum(1 for e in expected if e[0] == t) for t in got}
        n_clock = len({log for _, log, _ in expected})

        def complete():
            return (all(len(got[t]) >= n for t, n in want_counts.items())
                    and len(clock) >= n_clock)
        deadline = time.monotonic() + 90
        while (child.poll() is None or not complete()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if child.poll() is not None and not complete():
                # the replay exits once everything is acknowledged (in this process's reader
                # queues): take what is queued; what is still missing then was lost
                idle = time.monotonic()
                while not complete() and time.monotonic() - idle < 5.0:
                    before = sum(map(len, got.values())) + len(clock)
                    executor.spin_once(timeout_sec=0.05)
                    if sum(map(len, got.values())) + len(clock) > before:
                        idle = time.monotonic()
                break
        child.wait(30)
        assert child.returncode == 0, child.output()
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert f"played {len(expected)} messages" in child.stdout()
    for topic in got:
        want = [d for t, _, d in expected if t == topic]
        assert len(got[topic]) == len(want), topic
        # DDS pads a serialized payload to a multiple of 4 bytes: compare up to the padding
        same = [g[:len(w)] == w and len(g) - len(w) < 4 and not any(g[len(w):])
                for g, w in zip(got[topic], want)]
        assert all(same), f"{topic}: message {same.index(False)} is not the recorded one"
    logs = sorted({log for _, log, _ in expected})
    assert clock == logs                      # one /clock per recorded instant, in order


# ---------------------------------------------------------------------------- 2. re-simulation
@pytest.mark.ros
def test_resimulating_this_simulators_bag_departs_by_nothing(learned):
    _, bag = learned
    r = BagReader(bag)
    deps = replay.resimulate(r, replay.list_episodes(r)[:2])
    for d in deps:
        assert d.ticks >= SWING_TICKS - 1 and d.max_m < 1e-9 and d.rms_m < 1e-9, str(d)
        assert d.resimulated_return == d.recorded_return
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={bag}", "-p", "episode:=1",
                                "-p", "resimulate:=true"), capture_output=True, text=True,
                           timeout=90)
    assert child.returncode == 0 and "departs max 0.0000 cm" in child.stdout, child.stdout


@pytest.fixture(scope="module")
def other_world(tmp_path_factory):
    """An episode of the shipped DMP recorded on a 0.35 m string and on the nominal 0.40 m."""
    from ballcup_ros.task.episode import DirectRobot, default_dmp
    from ballcup_ros.sim.simulator import BallCupSim
    dmp = default_dmp()
    d = tmp_path_factory.mktemp("worlds")
    out = {}
    for name, cfg in (("short", {"string": {"length": 0.35}}), ("nominal", None)):
        rec = DirectRobot(BallCupSim(cfg)).run(dmp)
        out[name] = (rec, _write_bag(d / f"{name}.mcap", rec, dmp.weights, dmp))
    out["dmp"] = dmp
    return out


def test_resimulating_another_worlds_bag_departs_by_centimetres(other_world):
    rec, short = other_world["short"]
    r = BagReader(short)
    (d,) = replay.resimulate(r, replay.list_episodes(r))
    # independent: the ball paths of the two simulator runs, tick by tick
    nominal_rec, nominal = other_world["nominal"]
    truth = np.linalg.norm(rec.ball_pos - nominal_rec.ball_pos, axis=1)
    assert d.max_m > 0.02 and d.max_m == pytest.approx(truth[:d.ticks].max(), abs=1e-9)
    assert d.rms_m == pytest.approx(np.sqrt(np.mean(truth[:d.ticks] ** 2)), abs=1e-9)
    r = BagReader(nominal)                      # the same bag writer, the nominal world: ~0
    (d0,) = replay.resimulate(r, replay.list_episodes(r))
    assert d0.max_m < 1e-9


# ---------------------------------------------------------------------------- 3. reward, resume
@pytest.mark.ros
def test_rewards_recomputed_offline_from_the_recorded_poses(learned):
    _, bag = learned
    r = BagReader(bag)
    for info in replay.list_episodes(r):
        rec = replay.read_episode_record(r, info)
        res = replay.recompute_result(rec)
        assert res.reward == pytest.approx(info.ret, abs=1e-12)
        assert res.success == info.success
        assert (res.t_c is None) == (info.t_c is None)
        if res.t_c is not None:
            assert res.t_c == pytest.approx(info.t_c, abs=1e-12)


LEARN_CHILD = textwrap.dedent("""
    import sys, time
    from ballcup_ros.learning.loop import learn
    def on_episode(log, record):
        print("EPISODE", log.index, flush=True)
        if log.index == 2:
            time.sleep(60)          # killed here: states of episodes 0 and 1 are in the bag
    learn(episodes=4, seed=2, evaluate_final=False, record=sys.argv[1], on_episode=on_episode)
""")


@pytest.mark.process
def test_learn_killed_and_resumed_gives_the_uninterrupted_history(spawn, tmp_path):
    from ballcup_ros.learning.loop import learn
    from ballcup_ros.learning.resume import load_resume_point
    bag = tmp_path / "killed.mcap"
    child = spawn([PY, "-c", LEARN_CHILD, str(bag)])
    child.wait_for("EPISODE 2", timeout=120)
    child.send_signal(signal.SIGKILL)
    child.wait(10)
    point = load_resume_point(bag)
    assert point.n_episodes == 2 and point.damage            # a killed writer's bag
    resumed = learn(episodes=4, evaluate_final=False, resume_from=bag,
                    record=tmp_path / "resumed.mcap")
    full = learn(episodes=4, seed=2, evaluate_final=False)
    np.testing.assert_array_equal(resumed.returns, full.returns)
    np.testing.assert_array_equal(resumed.successes, full.successes)
    np.testing.assert_array_equal(resumed.weights, full.weights)
    meta = BagReader(tmp_path / "resumed.mcap").metadata("bag")[0][1]
    assert meta["parent"] == str(bag) and meta["resumed_at"] == "2"
    assert load_resume_point(tmp_path / "resumed.mcap").returns == list(full.returns)


@pytest.mark.ros
def test_learner_killed_and_resumed_gives_the_uninterrupted_history(learned, spawn, tmp_path,
                                                                    dmp_file):
    run, _ = learned                                    # uninterrupted: 2 episodes, seed 4
    full = json.loads((run / "history.json").read_text())
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=2", "-p", f"seed:={SEED}",
                      "-p", f"output_dir:={out}", "-p", f"dmp_file:={dmp_file}")
    child.wait_for(r"episode 1/2", timeout=120)
    (killed_dir,) = list(out.iterdir())
    bag = killed_dir / "episodes"
    deadline = time.monotonic() + 60
    while not BagReader(bag).metadata("state"):         # the first state is on disk
        assert time.monotonic() < deadline and child.poll() is None, child.output()
        time.sleep(0.02)
    child.send_signal(signal.SIGKILL)
    child.wait(10)
    assert "episode 2/2" not in child.stdout()
    resumed_out = tmp_path / "resumed"
    run2 = _run_learner(resumed_out, "-p", "episodes:=2", "-p", f"resume_from:={bag}")
    again = json.loads((run2 / "history.json").read_text())
    assert again["returns"] == full["returns"] and again["successes"] == full["successes"]
    assert again["final_weights"] == full["final_weights"] and again["seed"] == SEED
    r = BagReader(run2 / "episodes")
    assert r.metadata("bag")[0][1]["parent"] == str(bag)
    assert [e.label for e in replay.list_episodes(r)] == ["2", "final"]


# ---------------------------------------------------------------------------- 4. video
def _offscreen_probe() -> str | None:
    """None when some MUJOCO_GL backend renders here, else why not (both tried)."""
    reasons = []
    for backend in ("egl", "osmesa"):
        p = subprocess.run([PY, "-c", "from ballcup_ros.io.render import check_offscreen; "
                            "print(check_offscreen())"], capture_output=True, text=True,
                           timeout=60, env=dict(os.environ, MUJOCO_GL=backend))
        if p.returncode == 0:
            return None
        reasons.append(f"{backend}: {p.stderr.strip().splitlines()[-1] if p.stderr else '?'}")
    return "; ".join(reasons)


@pytest.mark.ros
def test_video_of_a_recorded_episode(learned, tmp_path):
    from PIL import Image
    why = _offscreen_probe()
    if why is not None:
        pytest.skip(f"no offscreen OpenGL (install libegl1 or libosmesa6): {why}")
    _, bag = learned
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={bag}", "-p", "episode:=1",
                                "-p", f"video:={tmp_path}", "-p", "video_width:=160", "-p",
                                "video_height:=120", "-p", "video_speed:=2.0", "-p",
                                "video_fps:=10.0"),
                           capture_output=True, text=True, timeout=120)
    assert child.returncode == 0, child.stdout + child.stderr
    r = BagReader(bag)
    info = replay.list_episodes(r)[0]
    rec = replay.read_episode_record(r, info)
    gif = Image.open(tmp_path / "episode_1.gif")
    # one frame per 0.2 s of the recording (speed 2, 10 fps)
    assert gif.n_frames == len(np.arange(rec.t[0], rec.t[-1] + 1e-12, 0.2))
    frames = []
    for i in (0, gif.n_frames // 2):
        gif.seek(i)
        frames.append(np.asarray(gif.convert("RGB"), dtype=float))
    assert np.abs(frames[0] - frames[1]).mean() > 0.5       # the arm moved between them
    sheet = Image.open(tmp_path / "episode_1_keyframes.png")
    keys = (["start", "ball up"] + (["t_c"] if info.t_c is not None else [])
            + (["in the cup"] if info.success else []) + ["end"])
    assert sheet.size[0] == 160 * len(keys)
    for k in keys:
        assert k in child.stdout
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={bag}", "-p", "episode:=1",
                                "-p", f"video:={tmp_path / 'mp4'}", "-p", "video_format:=mp4",
                                "-p", "video_width:=160", "-p", "video_height:=120",
                                "-p", "video_speed:=2.0", "-p", "video_fps:=10.0"),
                           capture_output=True, text=True, timeout=120)
    assert child.returncode == 0, child.stdout + child.stderr
    import imageio_ffmpeg
    frames = imageio_ffmpeg.read_frames(str(tmp_path / "mp4" / "episode_1.mp4"))
    meta = next(frames)
    assert tuple(meta["size"]) == (160, 120) and sum(1 for _ in frames) == gif.n_frames


# ---------------------------------------------------------------------------- 5. bad input
@pytest.mark.ros
def test_truncated_and_corrupted_bags_give_their_complete_episodes(learned, tmp_path):
    from ballcup_ros.io.bag import bag_file
    _, bag = learned
    data = bag_file(bag).read_bytes()
    full = replay.list_episodes(BagReader(bag))
    segments = _segments(bag)
    # cut inside the data of episode 2: the first episode is complete, the damage reported
    cut = tmp_path / "cut.mcap"
    n_first = len(segments[0])
    for frac in (0.55, 0.6, 0.7):
        cut.write_bytes(data[: int(len(data) * frac)])
        r = BagReader(cut)
        assert not r.complete and ("cut short" in r.damage or "did not close" in r.damage)
        eps = replay.list_episodes(r)
        assert 1 <= len(eps) < len(full)
        assert [e.ret for e in eps] == [e.ret for e in full[: len(eps)]]
        n = sum(1 for _ in replay.episode_messages(r, eps[:1]))
        assert n == n_first
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={cut}", "-p", "list:=true"),
                           capture_output=True, text=True, timeout=60)
    assert child.returncode == 0 and "DAMAGED" in child.stdout and "damaged" in child.stderr
    # a flipped byte inside a chunk of episode 2's data: verify finds it, episode 1 survives
    bad = bytearray(data)
    bad[int(len(data) * 0.6)] ^= 0xFF
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(bad))
    r = BagReader(corrupt, verify=True)
    assert not r.complete and r.damage
    eps = replay.list_episodes(r)
    assert 1 <= len(eps) < len(full) and [e.ret for e in eps] == [e.ret for e in full[:len(eps)]]
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={corrupt}", "-p",
                                "episode:=1", "-p", "resimulate:=true"),
                           capture_output=True, text=True, timeout=90)
    assert child.returncode == 0 and "departs max 0.0000 cm" in child.stdout, child.stderr
    assert "damaged" in child.stderr


@pytest.mark.parametrize("names", [[f"joint_{i}" for i in range(7)],
                                   [f"wam_j{i}" for i in range(1, 7)]])
@pytest.mark.process
def test_a_bag_of_another_robot_is_a_clear_error(other_world, tmp_path, names):
    rec, _ = other_world["nominal"]
    dmp = other_world["dmp"]
    path = _write_bag(tmp_path / "other.mcap", rec, dmp.weights, dmp, joint_names=names)
    r = BagReader(path)
    with pytest.raises(replay.ReplayError, match="another robot") as exc:
        replay.read_episode_record(r, replay.list_episodes(r)[0])
    assert str(len(names)) in str(exc.value) and names[0] in str(exc.value)
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={path}", "-p",
                                "resimulate:=true"), capture_output=True, text=True, timeout=60)
    assert child.returncode == 2 and "another robot" in child.stderr, child.stderr


@pytest.mark.process
def test_a_missing_topic_is_named(other_world, tmp_path):
    rec, _ = other_world["nominal"]
    dmp = other_world["dmp"]
    path = _write_bag(tmp_path / "noball.mcap", rec, dmp.weights, dmp,
                      topics=["/joint_states", "/cup/pose"])
    r = BagReader(path)
    with pytest.raises(replay.ReplayError, match="'/ball/pose'"):
        replay.read_episode_record(r, replay.list_episodes(r)[0])
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={path}", "-p",
                                "resimulate:=true"), capture_output=True, text=True, timeout=60)
    assert child.returncode == 2 and "missing topic(s) '/ball/pose'" in child.stderr
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={tmp_path / 'nope.mcap'}"),
                           capture_output=True, text=True, timeout=60)
    assert child.returncode == 2 and "no such file" in child.stderr


@pytest.mark.process
def test_learner_refuses_a_bag_it_cannot_resume_from(other_world, tmp_path):
    _, bag = other_world["nominal"]                      # episodes, but no optimizer state
    for path, why in ((bag, "no 'state' metadata records"),
                      (tmp_path / "absent.mcap", "an existing bag")):
        child = subprocess.run(_exe("learner", "--ros-args", "-p", f"resume_from:={path}",
                                    "-p", f"output_dir:={tmp_path / 'runs'}"),
                               capture_output=True, text=True, timeout=60)
        assert child.returncode == 2 and "parameter 'resume_from'" in child.stderr
        assert why in child.stderr, child.stderr
    assert not (tmp_path / "runs").exists()


@pytest.mark.ros
def test_play_reads_an_indexed_bags_episodes_by_seeking_and_gets_what_the_scan_gets(learned):
    """A complete bag is read by its summary's chunk and metadata indexes: only the chosen
    episodes' chunks, the same messages in the same order as reading every chunk."""
    from ballcup_ros.io.bag import BagReader
    _, bag = learned
    fast, scanned = BagReader(bag), BagReader(bag, verify=True)
    assert fast.indexed and not scanned.indexed and scanned.complete
    eps_fast, eps_scan = replay.list_episodes(fast), replay.list_episodes(scanned)
    for chosen in ([1], [0, 2], [0, 1, 2]):
        got = [(i.ordinal, t, log, bytes(d)) for i, t, _, log, d in
               replay.episode_messages(fast, [eps_fast[k] for k in chosen])]
        ref = [(i.ordinal, t, log, bytes(d)) for i, t, _, log, d in
               replay.episode_messages(scanned, [eps_scan[k] for k in chosen])]
        assert got == ref and {o for o, *_ in got} == set(chosen), chosen
    assert replay.read_episode_record(fast, eps_fast[1]).t.size == replay.read_episode_record(scanned, eps_scan[1]).t.size


@pytest.mark.ros
def test_a_damaged_chunk_in_an_indexed_bag_is_skipped_and_named_the_other_episodes_play(learned, tmp_path):
    from mcap.reader import make_reader

    from ballcup_ros.io.bag import BagError, BagReader, bag_file
    _, bag = learned
    path = bag_file(bag)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    reader = BagReader(path)
    bounds = reader.metadata_offsets("episode")
    victim = next(c for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
                  if bounds[0] < c.chunk_start_offset < bounds[1])          # a chunk of episode 2
    data = bytearray(path.read_bytes())
    data[victim.chunk_start_offset + victim.chunk_length - 5] ^= 0xFF          # inside its data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    reader = BagReader(bad)
    assert reader.complete and reader.indexed                                  # the summary is intact
    eps = replay.list_episodes(reader)
    named = []
    first = list(replay.episode_messages(reader, [eps[0]], on_damage=named.append))
    assert first and not named                                                 # episode 1 untouched
    second = list(replay.episode_messages(reader, [eps[1]], on_damage=named.append))
    (what,) = named                                                            # named, with its place
    assert what.startswith(f"damaged at byte {victim.chunk_start_offset}: ") and what.endswith(
        ": its messages skipped"), what
    ref = [m for m in replay.episode_messages(BagReader(path), [replay.list_episodes(BagReader(path))[1]])]
    assert 0 < len(second) < len(ref)                                          # the rest of it plays
    with pytest.raises(BagError, match="damaged"):
        list(replay.episode_messages(reader, [eps[1]]))


@pytest.mark.ros
def test_info_prints_what_ros2_bag_info_prints_and_the_episodes(learned):
    _, bag = learned
    child = subprocess.run(_exe("replay", "--ros-args", "-p", f"bag:={bag}", "-p", "info:=true"),
                           capture_output=True, text=True, timeout=60)
    assert child.returncode == 0, child.stderr
    out = child.stdout
    for field in ("Files:", "Bag size:", "Storage id:", "ROS Distro:", "Duration:", "Start:", "End:",
                  "Messages:", "Topic information:"):
        assert re.search(rf"^{re.escape(field)}", out, re.M), out
    assert re.search(r"Topic: /joint_states \| Type: sensor_msgs/msg/JointState \| Count: \d+ \| "
                     r"Serialization Format: cdr \| QoS: reliable, volatile, keep_last 1000", out), out
    assert "Episodes:          3 complete (2 explore, 1 evaluate)" in out, out
