"""``replay`` - plays recorded episodes of a learner bag back, like ``ros2 bag play`` but by
episode; lists them, re-simulates them, renders them to video.

Modes (one per start; the core is ballcup_ros.io.replay / ballcup_ros.io.render, no rclpy):
  play (default)   republishes the recorded topics of the selected episodes with their recorded
                   timing (log times) scaled by ``rate``, publishing /clock with the recorded
                   time, so that nodes with use_sim_time follow it; episodes back to back
  list:=true       prints the bag's episodes: number, kind, return, success, t_c, miss
  info:=true       prints what ``ros2 bag info`` prints (files, size, storage, duration, start,
                   end, messages; per topic type, count, serialization format, offered QoS)
                   and the episodes: how many of each kind, catches, best return, first catch
  resimulate:=true runs the recorded weights again on the simulated arm (direct path) and
                   prints how far the ball path departs from the recording (max, RMS)
  video:=DIR       renders the selected episodes from the recorded joint states and ball
                   positions with MuJoCo's offscreen renderer (MUJOCO_GL=egl by default) to
                   DIR/episode_<n>.gif (or .mp4) and DIR/episode_<n>_keyframes.png

Publishes (play)
  every recorded topic of the selection (or ``topics``), with its recorded type and, when the
  bag recorded it (offered_qos_profiles), its recorded QoS: reliability, durability, deadline,
  liveliness; history keep all (a slow reliable subscriber delays playback rather than losing
  messages), except a transient local topic, which keeps its recorded depth (what a late
  subscriber gets). Bags without recorded QoS: reliable, keep all; /dmp/weights latched
  (reliable, transient local, depth 1)
  /clock   rosgraph_msgs/Clock   the recorded time of the message being played (reliable, keep
                                 all; use_sim_time's best-effort subscriptions match it)
Parameters (config/replay.yaml)
  bag          the bag: its folder (runs/<run>/episodes/, as ros2 bag takes it) or its .mcap
               file (required). A complete bag is opened by its summary (list, info and play
               read nothing else at open); play then reads only the chosen episodes' chunks by
               the summary's indexes, each CRC-checked as it is read: a damaged one is skipped
               and named. A bag without a usable summary (writer killed, file cut) and the
               resimulate and video modes read every chunk at open, checked, up to the damage,
               which is reported; its complete episodes are used
  episode      "all" | "4" | "3-7" | "1,3-5,final" (numbers as the learner prints them)
  rate         playback speed, 1.0 = as recorded
  loop         play the selection again and again (the clock jumps back at each start)
  list, info, resimulate, video   the modes above
  topics       comma-separated topics to play, "" = all recorded
  clock        publish /clock
  wait_for     comma-separated topics: start playing once each has a subscriber (<= 30 s)
  start_delay  s to wait before playing (discovery)
  sim_overrides  JSON of config/sim.yaml overrides for resimulate, e.g. '{"string.length": 0.35}'
  dmp_file     DMP file for resimulate, "" = the recorded one
  video_format gif | mp4 (mp4 needs imageio-ffmpeg);  video_speed (0.5 = slow motion), video_fps,
  video_width, video_height
  live_view    (play) also serve each episode as it starts to Foxglove, as the learner's live
               view does (ballcup_ros.ros.live_view; the scene at ``rate`` times real time);
               live_view.port (0 = a free one, logged), live_view.host (localhost)

Exit status: 0 done (or stopped by SIGINT/SIGTERM), 2 bad parameter or a bag that cannot be
used as asked (not a bag, no such episode, another robot's joints, a missing topic: named),
1 no offscreen OpenGL for video.

usage: ros2 run ballcup_ros replay --ros-args -p bag:=runs/.../episodes [-p episode:=3-7]
       [-p rate:=2.0] [-p loop:=true] [-p list:=true] [-p resimulate:=true] [-p video:=out/]
"""
from __future__ import annotations

import json
import signal
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from ballcup_ros.common.params import Param
from ballcup_ros.common.params import ParameterError
from ballcup_ros.common.params import ParameterError as PE
from ballcup_ros.common.params import in_range, json_object, one_of
from ballcup_ros.io import replay
from ballcup_ros.io.bag import BagError, BagReader
from ballcup_ros.io.replay import parse_selection
from ballcup_ros.ros.dds import apply_dds_defaults
from ballcup_ros.ros.interfaces import message_class
from ballcup_ros.ros.live_view import PARAMETERS as live_view_parameters
from ballcup_ros.ros.live_view import from_parameters
from ballcup_ros.ros.nodes._ros import (
    _wants_help, declare_and_validate, ns_to_stamp, qos, stray_arguments, teardown)


def _selection(text: str):
    try:
        parse_selection(text)
    except ValueError as exc:
        return str(exc).split("; expected ", 1)[-1]
    return None




def _nonempty(text: str):
    return None if text.strip() else ("the path of a bag (its folder or .mcap file), e.g. "
                                      "runs/<run>/episodes")


class _Text(Param):
    """A str parameter that also takes a number (``-p episode:=4`` arrives as an int)."""

    def coerce(self, value):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = str(value)
        return super().coerce(value)


SCHEMA = [
    Param("bag", str, "the bag folder or .mcap file", _nonempty),
    _Text("episode", str, "all | 4 | 3-7 | 1,3-5,final", _selection),
    Param("rate", float, "playback speed, 1.0 = recorded", in_range(1e-3, 1000.0)),
    Param("loop", bool, "play again and again"),
    Param("list", bool, "print the episodes and exit"),
    Param("info", bool, "print what ros2 bag info prints and the episodes, and exit"),
    Param("resimulate", bool, "re-run the recorded weights on the simulated arm"),
    Param("video", str, "folder for videos of the episodes, '' = no video"),
    Param("topics", str, "comma-separated topics to play, '' = all"),
    Param("clock", bool, "publish /clock"),
    Param("wait_for", str, "comma-separated topics to wait for a subscriber of"),
    Param("start_delay", float, "s before playing", in_range(0.0, 60.0)),
    Param("sim_overrides", str, "JSON overrides of config/sim.yaml for resimulate", json_object('{"string.length": 0.35}')),
    Param("dmp_file", str, "DMP file for resimulate, '' = recorded"),
    Param("video_format", str, "gif or mp4", one_of("gif", "mp4")),
    Param("video_speed", float, "video speed relative to real time", in_range(0.01, 10.0)),
    Param("video_fps", float, "frames per second", in_range(1.0, 120.0)),
    Param("video_width", int, "pixels", in_range(16, 640)),
    Param("video_height", int, "pixels", in_range(16, 480)),
    *live_view_parameters,
]


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


_INFINITE_NS = 2**63 - 1


def recorded_profile(profiles: list, fallback: QoSProfile) -> QoSProfile:
    """The publisher profile for a topic recorded with ``profiles`` (the bag's offered QoS,
    ``BagReader.qos_profiles``; the first when several): its reliability, durability,
    deadline and liveliness; keep all, or for a transient local topic keep last its recorded
    depth. ``fallback`` when the bag recorded none. The lifespan is not taken (recorded
    messages are older than any lifespan by the time they are played)."""
    if not profiles:
        return fallback
    p = profiles[0]
    latched = p.get("durability") == "transient_local"
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_LAST if latched else HistoryPolicy.KEEP_ALL,
        depth=max(1, int(p.get("depth") or 1)) if latched else 1,
        reliability=(ReliabilityPolicy.BEST_EFFORT if p.get("reliability") == "best_effort"
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE))

    def duration(key):
        d = p.get(key) or {}
        ns = int(d.get("sec", 0)) * 10**9 + int(d.get("nsec", 0))
        return Duration(nanoseconds=ns) if 0 < ns < _INFINITE_NS else None
    if duration("deadline") is not None:
        profile.deadline = duration("deadline")
    if p.get("liveliness") in ("automatic", "manual_by_topic"):
        profile.liveliness = (LivelinessPolicy.AUTOMATIC if p["liveliness"] == "automatic"
                              else LivelinessPolicy.MANUAL_BY_TOPIC)
        if duration("liveliness_lease_duration") is not None:
            profile.liveliness_lease_duration = duration("liveliness_lease_duration")
    return profile


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if _wants_help(argv):
        print(__doc__)
        return 0
    stray = stray_arguments("replay", argv)
    if stray:
        print(stray, file=sys.stderr)
        return 2
    apply_dds_defaults()

    stop = {"flag": False}

    def on_signal(signum, _frame):
        stop["flag"] = True
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=["replay", *argv], signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    try:
        node = rclpy.create_node("replay")
        nodes.append(node)
        try:
            params = declare_and_validate(node, SCHEMA, "replay")
        except ParameterError as exc:
            print(f"[replay] error: {exc}", file=sys.stderr)
            return 2
        return _main(node, params, stop)
    finally:
        teardown(nodes, None, previous)


def _main(node, params: dict, stop: dict) -> int:
    path = params["bag"]
    try:
        # resimulate and video: every chunk checked at open (a corrupt one ends the readable
        # part there); list and info need only the summary, play reads its episodes' chunks
        reader = BagReader(path, verify=params["resimulate"] or bool(params["video"]))
    except FileNotFoundError:
        print(f"[replay] error: parameter 'bag' = {path!r}: no such file or folder",
              file=sys.stderr)
        return 2
    except BagError as exc:
        print(f"[replay] error: parameter 'bag' = {path!r}: {exc}", file=sys.stderr)
        return 2
    episodes = replay.list_episodes(reader)
    if reader.damage:
        print(f"[replay] warning: the bag is damaged: {reader.damage}; using its "
              f"{len(episodes)} complete episode(s)", file=sys.stderr)
    if params["list"]:
        print(replay.listing(episodes, reader), flush=True)
        return 0
    if params["info"]:
        print(replay.info_text(reader, episodes), flush=True)
        return 0
    try:
        chosen = replay.select(episodes, params["episode"])
        if not chosen:
            raise replay.ReplayError(f"{path}: no complete episode to replay")
        if params["live_view"] and (params["resimulate"] or params["video"]):
            raise PE("live_view", True, "false with resimulate or video (the live view serves "
                     "the episodes being played)")
        if params["resimulate"]:
            return _resimulate(reader, chosen, params, stop)
        if params["video"]:
            return _video(reader, chosen, params, stop)
        return _play(node, reader, chosen, params, stop)
    except BagError as exc:          # ReplayError included: no such episode, other robot, ...
        print(f"[replay] error: {exc}", file=sys.stderr)
        return 2
    except PE as exc:
        print(f"[replay] error: {exc}", file=sys.stderr)
        return 2


def _resimulate(reader, chosen, params, stop) -> int:
    overrides = json.loads(params["sim_overrides"])
    print(f"[replay] re-simulating {len(chosen)} episode(s) of {reader.path} on the simulated "
          f"arm{' with ' + json.dumps(overrides) if overrides else ''}", flush=True)
    worst = 0.0
    try:
        for info in chosen:
            if stop["flag"]:
                break
            (d,) = replay.resimulate(reader, [info], sim_config=overrides or None,
                                     dmp_file=params["dmp_file"] or None)
            worst = max(worst, d.max_m)
            print(d, flush=True)
    except PE as exc:
        print(f"[replay] error: parameter 'sim_overrides': {exc}", file=sys.stderr)
        return 2
    print(f"[replay] largest departure {100 * worst:.6f} cm", flush=True)
    return 0


def _video(reader, chosen, params, stop) -> int:
    from ballcup_ros.io import render     # MuJoCo's renderer: loaded for this mode only
    try:
        backend = render.check_offscreen()
    except render.RenderError as exc:
        print(f"[replay] error: {exc}", file=sys.stderr)
        return 1
    renderer = render.EpisodeRenderer(params["video_width"], params["video_height"])
    try:
        for info in chosen:
            if stop["flag"]:
                break
            record = replay.read_episode_record(reader, info)
            out = render.render_episode(record, params["video"], f"episode_{info.label}",
                                        fps=params["video_fps"], speed=params["video_speed"],
                                        fmt=params["video_format"], renderer=renderer)
            keys = ", ".join(f"{k} {record.t[i]:.3f} s" for k, i in out["key_ticks"].items())
            print(f"[replay] episode {info.label}: {out['video']} and {out['keyframes']} "
                  f"({keys}; MUJOCO_GL={backend})", flush=True)
    except render.RenderError as exc:
        print(f"[replay] error: {exc}", file=sys.stderr)
        return 1
    finally:
        renderer.close()
    return 0


class EpisodeShow:
    """The replay's side of the live view: each played episode's record, read from the bag and
    scored as the learner scored it, handed to a :class:`~ballcup_ros.ros.live_view.LiveView`."""

    def __init__(self, view, reader, cup):
        self.view, self.reader, self.cup = view, reader, cup

    def show(self, info) -> None:
        """Serve episode ``info`` (an :class:`~ballcup_ros.io.replay.EpisodeInfo`); a record that
        cannot be assembled is only summarised."""
        from ballcup_ros.learning.loop import EpisodeLog
        from ballcup_ros.task.episode import evaluate
        try:
            record = replay.read_episode_record(self.reader, info)
            result = evaluate(record, self.cup)
        except BagError as exc:
            print(f"[replay] live view: episode {info.label}: {exc}", file=sys.stderr)
            record, result = None, None
        def recorded(value, scored):          # the bag's figure, else the one scored from its poses
            return value if value is not None else (None if result is None else scored(result))
        ep = EpisodeLog(index=-1 if info.number is None else info.number - 1, params=None,
                        reward=recorded(info.ret, lambda r: r.reward) or 0.0,
                        success=bool(recorded(info.success, lambda r: r.success)),
                        t_c=recorded(info.t_c, lambda r: r.t_c),
                        miss_distance=recorded(info.miss_distance, lambda r: r.miss_distance),
                        kind="explore" if info.kind == "explore" else "evaluate",
                        attempts=int(info.attempts or 1), wall_time=0.0, result=result)
        self.view.episode(ep, record)


def _live_view(reader, params):
    if not params["live_view"]:
        return None
    from ballcup_ros.robot.description import robot_description
    robot = robot_description()
    view = from_parameters(params, robot=robot, run={"bag": str(reader.path)}, speed=params["rate"],
                           name="ballcup_ros replay", info=lambda m: print(f"[replay] {m}", flush=True))
    return EpisodeShow(view, reader, robot.cup)


def _play(node, reader, chosen, params, stop) -> int:
    show = _live_view(reader, params)
    try:
        status = _play_topics(node, reader, chosen, params, stop, show)
        if show is not None:        # the view's own replay of the last episode to its end
            deadline = time.monotonic() + 120.0
            while not stop["flag"] and not show.view.wait_idle(0.1) and time.monotonic() < deadline:
                pass
        return status
    finally:
        if show is not None:
            show.view.close()


def _play_topics(node, reader, chosen, params, stop, show) -> int:
    have = reader.topics()
    topics = _split(params["topics"]) or sorted(have)
    missing = [t for t in topics if t not in have]
    if missing:
        raise replay.ReplayError(f"{reader.path}: parameter 'topics': topic(s) "
                                 f"{', '.join(missing)} not in the bag; it has "
                                 f"{', '.join(sorted(have))}")
    # keep all (reliable): a slow subscriber makes publish() wait instead of losing messages
    lossless = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {}
    for t in topics:
        profile = recorded_profile(reader.qos_profiles(t),
                                   qos("latched") if t == "/dmp/weights" else lossless)
        pubs[t] = node.create_publisher(message_class(have[t]), t, profile)
    clock_pub = node.create_publisher(Clock, "/clock", lossless) if params["clock"] else None
    clock = Clock()
    wanted = _split(params["wait_for"])
    deadline = time.monotonic() + 30.0
    for t in wanted:
        pub = pubs.get(t) or (clock_pub if t == "/clock" else None)
        if pub is None:
            raise replay.ReplayError(f"parameter 'wait_for': {t!r} is not a played topic")
        while pub.get_subscription_count() == 0 and not stop["flag"]:
            if time.monotonic() > deadline:
                print(f"[replay] warning: no subscriber of {t} after 30 s; playing anyway",
                      file=sys.stderr)
                break
            time.sleep(0.02)
    _sleep_until(time.monotonic() + params["start_delay"], stop)
    labels = ", ".join(e.label for e in chosen)
    rate = params["rate"]
    rounds = 0
    while not stop["flag"]:
        print(f"[replay] playing episode(s) {labels} of {reader.path} at rate {rate:g}",
              flush=True)
        count, current, last_clock = 0, None, None
        t0 = time.monotonic()
        messages = replay.episode_messages(
            reader, chosen, topics=topics,
            on_damage=lambda what: print(f"[replay] warning: {reader.path}: {what}", file=sys.stderr, flush=True))
        for offset, (info, topic, _type, log, data) in replay.playback(messages, rate):
            if stop["flag"]:
                break
            if info is not current:
                current = info
                print(f"[replay] episode {info.label}", flush=True)
                if show is not None:
                    show.show(info)
            _sleep_until(t0 + offset, stop)
            if clock_pub is not None and log != last_clock:
                ns_to_stamp(log, clock.clock)
                clock_pub.publish(clock)
                last_clock = log
            pubs[topic].publish(data)
            count += 1
        rounds += 1
        print(f"[replay] played {count} messages", flush=True)
        if not params["loop"]:
            break
    deadline = time.monotonic() + 20.0          # delivered before exit (a slow subscriber)
    for pub in [*pubs.values(), *([clock_pub] if clock_pub else [])]:
        while not stop["flag"] and time.monotonic() < deadline:
            if pub.wait_for_all_acked(Duration(seconds=0.1)):
                break
    return 0


def _sleep_until(target: float, stop: dict) -> None:
    while not stop["flag"]:
        left = target - time.monotonic()
        if left <= 0:
            return
        time.sleep(min(left, 0.05))
