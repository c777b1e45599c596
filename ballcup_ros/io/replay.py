"""Replay of recorded episodes from MCAP bags (no rclpy): which episodes a bag holds, their
messages in recorded order and timing, their time series as an :class:`EpisodeRecord`, their
reward recomputed from the poses, and their re-simulation on the simulated arm.

A bag written by the ``learner`` holds, in file order, for each episode: the messages of the
episode (reset, weights, the movement's /joint_states, /ball/pose, /cup/pose, /dmp/reference,
/effort_controller/commands, /dmp/done, /learner/episode), then an MCAP metadata record
``episode`` (index, return, success, t_c, weights, the DMP's start/goal/duration, the stamps
of the movement, ...) and, after the optimizer's update, a record ``state`` (see
:mod:`ballcup_ros.learning.resume`). So **episode i is every message between the (i-1)-th and the i-th
``episode`` record**; messages after the last one belong to an episode that was cut off (writer
killed) and are not an episode. A bag without ``episode`` records (e.g. recorded on a real arm
by other tools) is one episode, the whole bag.

Episodes are numbered as the learner prints them: ``number = index + 1`` (1-based; the
learner's metadata ``index`` is 0-based); the final run of the mean policy without exploration
is ``"final"``. Selections: ``"all"``, ``"4"``, ``"3-7"`` (inclusive), ``"1,3-5,final"``.

Example
-------
>>> from ballcup_ros.io.bag import BagReader
>>> from ballcup_ros.io import replay
>>> r = BagReader("runs/x/episodes")        # the bag folder, or its .mcap file
>>> eps = replay.list_episodes(r)                        # [EpisodeInfo, ...]
>>> print(replay.listing(eps))
>>> rec = replay.read_episode_record(r, eps[0])               # EpisodeRecord from the bag
>>> replay.recompute_result(rec).reward                  # == eps[0].ret for this simulator
>>> replay.resimulate(r, eps[:2])                        # [Departure(max_m, rms_m, ...), ...]
"""
from __future__ import annotations

import datetime
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Mapping, Optional, Sequence

import numpy as np

from ballcup_ros.io.bag import BagError, BagReader
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.description import robot_description
from ballcup_ros.task.timeline import Stream, StreamFault, assemble_record, pose_rows

if TYPE_CHECKING:    # the simulator and the catch (MuJoCo, Pinocchio) load only where used:
    # list, info and play start without them
    from ballcup_ros.task.episode import EpisodeRecord, EpisodeResult

__all__ = ["EpisodeInfo", "Departure", "ReplayError", "list_episodes", "listing",
           "parse_selection", "select", "episode_messages", "playback", "read_episode_record",
           "recompute_result", "episode_dmp", "resimulate", "departure", "JOINT_STATES",
           "BALL_POSE", "CUP_POSE", "POSE_TOPICS"]

JOINT_STATES = "/joint_states"
BALL_POSE = "/ball/pose"
CUP_POSE = "/cup/pose"
REFERENCE = "/dmp/reference"
POSE_TOPICS = {JOINT_STATES: "sensor_msgs/msg/JointState",
               BALL_POSE: "geometry_msgs/msg/PoseStamped",
               CUP_POSE: "geometry_msgs/msg/PoseStamped"}


class ReplayError(BagError):
    """A bag cannot be replayed as asked: no such episode, another robot, a topic missing,
    an episode without the data a step needs (weights for re-simulation, ...)."""


# --------------------------------------------------------------------------------------------
# Episodes of a bag
# --------------------------------------------------------------------------------------------
@dataclass
class EpisodeInfo:
    """One recorded episode (from its ``episode`` metadata record).

    Attributes
    ----------
    ordinal : int
        0-based position among the bag's episodes (file order).
    number : int or None
        The learner's episode number (1-based, ``index + 1``); None for the final evaluation
        and for a bag without episode records.
    kind : str
        "explore", "evaluate" (the final mean policy) or "recorded" (a bag without episode
        records: the whole bag).
    ret : float or None
        The recorded return.
    success : bool or None
    t_c : float or None
        s after the movement's start; None without a downward rim crossing.
    miss_distance : float or None
        m.
    attempts : int or None
    weights : ndarray, (n_joints, n_basis), or None
        The weights that were run.
    dmp : dict
        ``start``, ``goal`` (rad), ``duration`` (s), ``n_basis``, ``dmp_file`` as the dmp node
        reported them.
    first_stamp_ns, last_stamp_ns : int or None
        Stamps of the movement's first and last tick (the episode's time series runs from
        ``first_stamp_ns`` to ``last_stamp_ns`` + one control period).
    episode_params : dict or None
        The simulator's per-episode parameters (string length, ball mass, ...).
    values : dict
        Every field of the record, JSON-decoded.
    start_after_ns : int or None
        A lower bound of the log times of the episode's messages (the previous episode's last
        stamp), to skip what comes before.
    """

    ordinal: int
    number: Optional[int]
    kind: str
    ret: Optional[float]
    success: Optional[bool]
    t_c: Optional[float]
    miss_distance: Optional[float]
    attempts: Optional[int]
    weights: Optional[np.ndarray] = field(repr=False)
    dmp: dict = field(repr=False)
    first_stamp_ns: Optional[int] = None
    last_stamp_ns: Optional[int] = None
    episode_params: Optional[dict] = None
    values: dict = field(default_factory=dict, repr=False)
    start_after_ns: Optional[int] = None

    @property
    def label(self) -> str:
        """``"4"`` (the learner's episode number), ``"final"`` or ``"bag"``."""
        if self.kind == "evaluate":
            return "final"
        return "bag" if self.number is None else str(self.number)


def _json(values: Mapping[str, str], key: str, default=None):
    text = values.get(key)
    if text is None:
        return default
    try:
        return json.loads(text)
    except ValueError:
        return text


def list_episodes(reader: BagReader) -> list[EpisodeInfo]:
    """The complete episodes of a bag, in file order.

    Parameters
    ----------
    reader : BagReader
        Complete or damaged (then only the episodes whose ``episode`` record was recovered).

    Returns
    -------
    list of EpisodeInfo
        One per ``episode`` metadata record; for a bag without any, one ``"recorded"``
        episode spanning the whole bag (when it has messages).
    """
    records = reader.metadata("episode")
    out: list[EpisodeInfo] = []
    previous_last = None
    for ordinal, (_, v) in enumerate(records):
        index = _json(v, "index")
        kind = _json(v, "kind", "explore")
        weights = _json(v, "weights")
        dmp = _json(v, "dmp") or {}
        w = None
        if isinstance(weights, list) and weights:
            w = np.asarray(weights, dtype=float)
            n_basis = dmp.get("n_basis")
            if isinstance(n_basis, int) and n_basis > 0 and w.size % n_basis == 0:
                w = w.reshape(-1, n_basis)
        ret = _json(v, "return")
        last = _json(v, "last_stamp_ns")
        out.append(EpisodeInfo(
            ordinal=ordinal,
            number=(int(index) + 1 if kind != "evaluate" and isinstance(index, int)
                    and index >= 0 else None),
            kind=str(kind), ret=None if ret is None else float(ret),
            success=_json(v, "success"), t_c=_json(v, "t_c"),
            miss_distance=_json(v, "miss_distance"), attempts=_json(v, "attempts"),
            weights=w, dmp=dmp, first_stamp_ns=_json(v, "first_stamp_ns"),
            last_stamp_ns=last, episode_params=_json(v, "episode_params"),
            values={k: _json(v, k) for k in v}, start_after_ns=previous_last))
        if isinstance(last, int):
            previous_last = last
    if not out and reader.message_count() > 0:
        out.append(EpisodeInfo(ordinal=0, number=None, kind="recorded", ret=None, success=None,
                               t_c=None, miss_distance=None, attempts=None, weights=None,
                               dmp={}, first_stamp_ns=None, last_stamp_ns=None,
                               episode_params=None, values={}))
    return out


def listing(episodes: Sequence[EpisodeInfo], reader: BagReader | None = None) -> str:
    """A table of the episodes (episode, kind, return, success, t_c, miss), and the bag's
    damage if any."""
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)
    lines = [f"{'episode':>7}  {'kind':<8}  {'return':>7}  {'success':>7}  {'t_c [s]':>7}  "
             f"{'miss [cm]':>9}  {'attempts':>8}"]
    for e in episodes:
        miss = None if e.miss_distance is None else 100 * e.miss_distance
        success = "-" if e.success is None else ("CATCH" if e.success else "no")
        lines.append(f"{e.label:>7}  {e.kind:<8}  {f(e.ret, '.4f'):>7}  {success:>7}  "
                     f"{f(e.t_c, '.3f'):>7}  {f(miss, '.2f'):>9}  {f(e.attempts, 'd'):>8}")
    if reader is not None:
        n = len([e for e in episodes if e.kind != "recorded"])
        head = f"{reader.path}: {n} complete episode(s)"
        if reader.damage:
            head += f"\nDAMAGED: {reader.damage}"
        lines.insert(0, head)
    return "\n".join(lines)


def _stamp_text(ns: int) -> str:
    t = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
    return f"{t.strftime('%b %d %Y %H:%M:%S')}.{ns % 1_000_000_000 // 1_000_000:03d} ({ns / 1e9:.9f})"


def _size_text(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


def info_text(reader: BagReader, episodes: Sequence[EpisodeInfo]) -> str:
    """What ``ros2 bag info`` prints of the bag (files, size, storage, duration, start, end,
    messages, per topic its type, count, serialization format and offered QoS), then its
    episodes: how many of each kind, catches, the best return, the first catch."""
    meta = (reader.bag_info or {})
    topics = reader.topics()
    start, end = reader.start_ns, reader.end_ns
    lines = [f"{'Files:':<19}{reader.path.name}",
             f"{'Bag size:':<19}{_size_text(reader.path.stat().st_size)}",
             f"{'Storage id:':<19}{meta.get('storage_identifier', 'mcap')}",
             f"{'ROS Distro:':<19}{meta.get('ros_distro', 'jazzy')}"]
    if start is not None and end is not None:
        lines += [f"{'Duration:':<19}{(end - start) / 1e9:.9f}s",
                  f"{'Start:':<19}{_stamp_text(start)}", f"{'End:':<19}{_stamp_text(end)}"]
    lines.append(f"{'Messages:':<19}{reader.message_count()}")
    for k, topic in enumerate(sorted(topics)):
        qos = reader.qos_profiles(topic)
        q = (f" | QoS: {qos[0].get('reliability')}, {qos[0].get('durability')}, "
             f"{qos[0].get('history')} {qos[0].get('depth')}" if qos else "")
        lines.append(f"{'Topic information:' if k == 0 else '':<19}Topic: {topic} | Type: {topics[topic]} | "
                     f"Count: {reader.message_count(topic)} | Serialization Format: cdr{q}")
    if not topics:
        lines.append(f"{'Topic information:':<19}")
    kinds: dict[str, int] = {}
    for e in episodes:
        kinds[e.kind] = kinds.get(e.kind, 0) + 1
    learned = [e for e in episodes if e.kind == "explore"]
    catches = [e for e in learned if e.success]
    rets = [e.ret for e in learned if e.ret is not None]
    lines.append(f"{'Episodes:':<19}{len(episodes)} complete ("
                 + ", ".join(f"{n} {k}" for k, n in kinds.items()) + ")" if episodes else f"{'Episodes:':<19}0")
    if learned:
        lines.append(f"{'':<19}catches {len(catches)} of {len(learned)}, best return "
                     f"{max(rets) if rets else float('nan'):.4f}, first catch "
                     + (f"episode {catches[0].label}" if catches else "none"))
    if reader.damage:
        lines.append(f"{'DAMAGED:':<19}{reader.damage}")
    return "\n".join(lines)


_RANGE = re.compile(r"^\s*(\d+)\s*-\s*(\d+)\s*$")


def parse_selection(text: str) -> Optional[list]:
    """Parse an episode selection: None for ``"all"``, else a list of episode numbers
    (int, 1-based) and ``"final"``.

    Raises
    ------
    ValueError
        Naming the part that is not ``all``, a number, ``a-b`` with a <= b, or ``final``.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"episode: got {text!r}; expected 'all', a number like '4', a range "
                         "like '3-7', 'final', or a comma-separated list of these")
    if text.strip().lower() == "all":
        return None
    out: list = []
    for part in text.split(","):
        p = part.strip().lower()
        m = _RANGE.match(p)
        if p == "final":
            out.append("final")
        elif p.isdigit() and int(p) >= 1:
            out.append(int(p))
        elif m and 1 <= int(m.group(1)) <= int(m.group(2)):
            out.extend(range(int(m.group(1)), int(m.group(2)) + 1))
        else:
            raise ValueError(f"episode: part {part!r} of {text!r} is not allowed; expected "
                             "'all', a number >= 1 like '4', a range like '3-7', 'final', or "
                             "a comma-separated list of these")
    return out


def select(episodes: Sequence[EpisodeInfo], selection: str | None) -> list[EpisodeInfo]:
    """The episodes named by ``selection`` (see :func:`parse_selection`), in file order.

    Raises
    ------
    ReplayError
        Naming the episodes the bag does not hold and the ones it does.
    """
    wanted = parse_selection(selection) if isinstance(selection, str) else selection
    if wanted is None:
        return list(episodes)
    by_label = {e.label: e for e in episodes}
    missing = [str(w) for w in wanted if str(w) not in by_label]
    if missing:
        have = ", ".join(e.label for e in episodes) or "none"
        raise ReplayError(f"episode(s) {', '.join(missing)} not in the bag; it holds "
                          f"episode(s) {have}")
    labels = {str(w) for w in wanted}
    return [e for e in episodes if e.label in labels]


# --------------------------------------------------------------------------------------------
# Messages of episodes, and their timing
# --------------------------------------------------------------------------------------------
def episode_messages(reader: BagReader, episodes: Sequence[EpisodeInfo], *,
                     topics: Iterable[str] | None = None, decode: bool = False,
                     on_damage=None) -> Iterator[tuple[EpisodeInfo, str, str, int, Any]]:
    """The recorded messages of ``episodes``, in file order (= recorded order): an episode is
    what lies between the ``episode`` record before it and its own.

    Parameters
    ----------
    reader : BagReader
    episodes : sequence of EpisodeInfo
        From :func:`list_episodes` of the same reader.
    topics : iterable of str, optional
        Only these topics.
    decode : bool
        Decoded messages (mcap_ros2) instead of CDR bytes.
    on_damage : callable, optional
        On a complete, indexed bag only the episodes' own chunks are read (by the summary's
        chunk and metadata indexes, each CRC-checked as it is read); a damaged one is skipped
        and named to ``on_damage(text)`` - without it, BagError.

    Yields
    ------
    (EpisodeInfo, topic, msg_type, log_time_ns, data)
    """
    if not episodes:
        return
    recorded = episodes[0].kind == "recorded"
    lows = [e.start_after_ns for e in episodes]
    start = None if recorded or any(lo is None for lo in lows) else min(lows)
    bounds = reader.metadata_offsets("episode")
    if reader.indexed and not recorded and len(bounds) == len(reader.metadata("episode")):
        for info in sorted(episodes, key=lambda e: e.ordinal):
            lo = bounds[info.ordinal - 1] if info.ordinal else 0
            for ev in reader.between_metadata(lo, bounds[info.ordinal], topics=topics, decode=decode,
                                              on_damage=on_damage):
                if start is None or ev[3] >= start:
                    yield info, ev[1], ev[2], ev[3], ev[5]
        return
    wanted = {e.ordinal: e for e in episodes}
    last_wanted = max(wanted)
    ordinal = 0
    for ev in reader.entries(decode=decode, topics=topics, start_ns=start):
        if ev[0] == "metadata":
            if ev[1] == "episode" and not recorded:
                ordinal += 1
                if ordinal > last_wanted:
                    return
            continue
        info = wanted.get(0 if recorded else ordinal)
        if info is not None:
            yield info, ev[1], ev[2], ev[3], ev[5]


def playback(messages: Iterable[tuple], rate: float = 1.0) -> Iterator[tuple[float, tuple]]:
    """When to play each message: ``(seconds after the start, message tuple)``.

    The recorded log times, scaled by ``1 / rate``; episodes are played back to back (the
    next one starts where the previous one's last message was, whatever the recorded gap).

    Parameters
    ----------
    messages : iterable of (EpisodeInfo, topic, msg_type, log_time_ns, data)
        From :func:`episode_messages`.
    rate : float
        > 0; 1.0 is recorded speed, 2.0 twice as fast.
    """
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate: got {rate!r}; expected a number > 0")
    offset = 0.0
    current = None
    first = last = 0
    for item in messages:
        info, log = item[0], item[3]
        if info is not current:
            if current is not None:
                offset += (last - first) * 1e-9 / rate
            current, first, last = info, log, log
        last = max(last, log)
        yield offset + max(log - first, 0) * 1e-9 / rate, item


# --------------------------------------------------------------------------------------------
# Time series of an episode
# --------------------------------------------------------------------------------------------
def _stamp(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _check_joints(names: list, joint_names: list, where: str) -> np.ndarray:
    missing = [n for n in joint_names if n not in names]
    if missing:
        extra = [n for n in names if n not in joint_names]
        raise ReplayError(
            f"{where}: the bag is of another robot: its /joint_states has {len(names)} joints "
            f"{names}, this robot has {len(joint_names)} {joint_names}"
            + (f" (missing {missing})" if missing else "")
            + (f" (not ours: {extra})" if extra else ""))
    return np.array([names.index(n) for n in joint_names])


def read_episode_record(reader: BagReader, info: EpisodeInfo,
                   joint_names: Sequence[str] | None = None) -> EpisodeRecord:
    """The episode's time series from the bag, assembled by time as the learner assembled it
    (:func:`ballcup_ros.task.timeline.assemble_record`): the joint states' stamps from the
    movement's first to the state after its last (or every state of a ``"recorded"`` episode)
    are the rows; ball and cup poses are resampled onto them; the cup from the kinematics of the
    measured joints where the learner took it so (``cup_source``) or the bag has no cup poses.

    Parameters
    ----------
    reader : BagReader
    info : EpisodeInfo
    joint_names : sequence of str, optional
        The robot's joints (default: the shipped robot description's); /joint_states is mapped
        by name, extra joints (a gripper) are ignored.

    Returns
    -------
    EpisodeRecord
        ``t`` (n,) s since the first row, ``q``, ``qd``, ``effort`` (n, n_joints), ``q_ref``
        (n, n_joints; NaN where no reference was recorded), ``ball_pos``, ``cup_pos``, ``cup_axis``
        (n, 3); ``info["stamps_ns"]`` (n,) int and the streams' gaps and rates.

    Raises
    ------
    ReplayError
        /joint_states or /ball/pose is missing (named); a joint of ``joint_names`` is missing
        from /joint_states; no joint state or no pose falls in the episode; pose stamps run
        backwards.
    """
    if joint_names is None:
        joint_names = robot_description().joint_names
    joint_names = list(joint_names)
    where = f"{reader.path} episode {info.label}"
    # the cup as the learner took it: motion capture, or the kinematics of the measured joints
    cup_tracked = CUP_POSE in reader.topics() and (info.values or {}).get("cup_source") != "kinematics"
    _require(reader, {k: v for k, v in POSE_TOPICS.items() if k != CUP_POSE or cup_tracked}, f"episode {info.label}")
    js: list = []
    poses: dict[str, list] = {BALL_POSE: [], CUP_POSE: []}
    refs: list = []
    index = None
    names_seen = None
    topics = [JOINT_STATES, BALL_POSE] + ([CUP_POSE] if cup_tracked else [])
    if REFERENCE in reader.topics():
        topics.append(REFERENCE)
    for _, topic, _, _, msg in episode_messages(reader, [info], topics=topics, decode=True):
        s = _stamp(msg.header)
        if topic == JOINT_STATES:
            names = list(msg.name)
            if names != names_seen:
                index = _check_joints(names, joint_names, where)
                names_seen = names
            js.append((s, msg, index))
        elif topic in poses:
            if _usable_pose(msg.pose, topic == CUP_POSE):   # as the live client screens them
                poses[topic].append((s, msg.pose))
        elif msg.points and len(msg.points[0].positions) == len(joint_names):
            refs.append((s, msg.points[0].positions))
    if not js or not poses[BALL_POSE] or (cup_tracked and not poses[CUP_POSE]):
        raise ReplayError(f"{where}: no tick has a joint state, a ball pose and a cup pose (counts: "
                          f"{len(js)}, {len(poses[BALL_POSE])}, {len(poses[CUP_POSE])})")
    stamps = np.array([s for s, _, _ in js], dtype=np.int64)
    period = int(np.median(np.diff(np.unique(stamps)))) if len(stamps) > 1 else 2_000_000
    first, last = int(stamps.min()), int(stamps.max())
    if info.first_stamp_ns is not None and info.last_stamp_ns is not None:
        # as the learner scored it: the movement's first state to the one after its last
        after = stamps[stamps > info.last_stamp_ns]
        first, last = info.first_stamp_ns, int(after.min()) if after.size else info.last_stamp_ns
    keep = sorted({s: k for k, (s, _, _) in enumerate(js) if first <= s <= last}.items())
    if not keep:
        raise ReplayError(f"{where}: no joint state between the episode's first and last stamp")
    nj = len(joint_names)
    q, qd, eff = np.empty((len(keep), nj)), np.empty((len(keep), nj)), np.full((len(keep), nj), np.nan)
    for i, (_, k) in enumerate(keep):
        _, m, idx = js[k]
        q[i] = np.asarray(m.position, dtype=float)[idx]
        v = np.asarray(m.velocity, dtype=float)
        qd[i] = v[idx] if v.size == len(m.name) else np.nan
        e = np.asarray(m.effort, dtype=float)
        if e.size == len(m.name):
            eff[i] = e[idx]
    ticks = np.array([s for s, _ in keep], dtype=np.int64)

    def pose_stream(topic, with_axis):
        msgs = poses[topic]
        return Stream(topic, [s for s, _ in msgs], pose_rows(
            [(p.position.x, p.position.y, p.position.z) for _, p in msgs],
            [(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w) for _, p in msgs]
            if with_axis else None))
    kinematics = None
    if not cup_tracked:
        from ballcup_ros.robot.kinematics import CupKinematics
        kinematics = CupKinematics().rim_path
    try:
        record = assemble_record(
            ticks, q, qd, eff, ball=pose_stream(BALL_POSE, False),
            cup=pose_stream(CUP_POSE, True) if cup_tracked else None,
            refs=Stream("ref", [s for s, _ in refs], np.array([r for _, r in refs], dtype=float).reshape(-1, nj)),
            first_ns=first, last_ns=last, period_ns=period, max_age_ns={"ball": 50_000_000, "cup": 50_000_000},
            cup_from_q=kinematics, info={"transport": "bag", "bag": str(reader.path), "episode": info.label,
                                          "stamps_ns": ticks})
    except StreamFault as exc:
        raise ReplayError(f"{where}: {exc}") from None
    record.t = (ticks - ticks[0]) * 1e-9
    return record


def _usable_pose(pose, oriented: bool) -> bool:
    """Finite numbers, and a non-zero quaternion where the orientation is used (the cup)."""
    p, o = pose.position, pose.orientation
    norm = o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w
    return math.isfinite(p.x + p.y + p.z + norm) and (not oriented or norm > 1e-12)


def _require(reader: BagReader, topics: Mapping[str, str], what: str) -> None:
    try:
        reader.require_topics(topics)
    except BagError as exc:
        raise ReplayError(f"{what}: {exc}") from None


def recompute_result(record: EpisodeRecord, cup=None) -> EpisodeResult:
    """Score a recorded episode offline from its ball and cup poses (the rim reward and
    success, :func:`ballcup_ros.task.episode.evaluate`).

    Parameters
    ----------
    record : EpisodeRecord
        E.g. from :func:`read_episode_record` (also a real arm's bag with motion capture).
    cup : CupGeometry, optional
        Default: the shipped cup (``config/sim.yaml``).
    """
    if cup is None:
        cup = robot_description().cup
    from ballcup_ros.task.episode import evaluate
    return evaluate(record, cup)


# --------------------------------------------------------------------------------------------
# Re-simulation
# --------------------------------------------------------------------------------------------
@dataclass
class Departure:
    """How far a re-simulated ball path departs from the recorded one.

    Attributes
    ----------
    episode : str
        The episode's label.
    max_m, rms_m : float
        Largest and root-mean-square distance (m) between the recorded and the re-simulated
        ball centre over the compared ticks.
    ticks : int
        Ticks compared (tick k of the recording against tick k of the re-simulation).
    recorded_return, resimulated_return : float or None
    recorded_success, resimulated_success : bool or None
    recorded, resimulated : EpisodeRecord
    """

    episode: str
    max_m: float
    rms_m: float
    ticks: int
    recorded_return: Optional[float]
    resimulated_return: float
    recorded_success: Optional[bool]
    resimulated_success: bool
    recorded: EpisodeRecord = field(repr=False)
    resimulated: EpisodeRecord = field(repr=False)

    def __str__(self) -> str:
        rr = "-" if self.recorded_return is None else f"{self.recorded_return:.4f}"
        return (f"episode {self.episode:>5}: ball path departs max {100 * self.max_m:.4f} cm, "
                f"RMS {100 * self.rms_m:.4f} cm over {self.ticks} ticks; return recorded "
                f"{rr}, re-simulated {self.resimulated_return:.4f}")


def departure(recorded: np.ndarray, resimulated: np.ndarray) -> tuple[float, float, int]:
    """Max and RMS distance (m) between two ball paths (n, 3) and (m, 3), tick by tick over
    the first ``min(n, m)`` ticks; returns ``(max_m, rms_m, ticks)``."""
    a, b = np.asarray(recorded, dtype=float), np.asarray(resimulated, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or b.ndim != 2 or b.shape[1] != 3:
        raise ValueError(f"ball paths must have shape (n, 3), got {a.shape} and {b.shape}")
    n = min(len(a), len(b))
    if n == 0:
        raise ValueError("ball paths are empty")
    d = np.linalg.norm(a[:n] - b[:n], axis=1)
    return float(d.max()), float(np.sqrt(np.mean(d * d))), n


def episode_dmp(info: EpisodeInfo, dmp_file: str | None = None):
    """The DMP an episode ran: the recorded DMP file (or ``dmp_file``, or the shipped one when
    neither is given or found), with the recorded start, goal, duration and weights.

    Raises
    ------
    ReplayError
        The episode has no recorded weights, or weights of another shape than the DMP's.
    """
    if info.weights is None:
        raise ReplayError(f"episode {info.label} has no recorded weights (not a learner "
                          "episode): it cannot be re-simulated")
    path = dmp_file or info.dmp.get("dmp_file")
    from ballcup_ros.task.episode import default_dmp
    dmp = DMP.load(path) if path and Path(path).is_file() else default_dmp()
    if dmp_file and not Path(dmp_file).is_file():
        raise ReplayError(f"dmp_file {dmp_file!r} does not exist")
    d = info.dmp
    dmp.configure(start=d.get("start"), goal=d.get("goal"), duration=d.get("duration"))
    w = np.asarray(info.weights, dtype=float)
    extra = w.size - dmp.n_weights
    if extra > 0 and extra % (6 * dmp.n_joints) == 0:
        raise ReplayError(f"episode {info.label}: a perceptually coupled DMP's episode ({dmp.n_weights} weights "
                          f"and {extra} coupling gains): re-simulating coupled episodes is not supported yet "
                          "(play it back, or run learn(coupling=...) on the direct path)")
    if w.size != dmp.n_weights:
        raise ReplayError(f"episode {info.label}: {w.size} recorded weights, the DMP "
                          f"({path or 'shipped'}) has {dmp.n_joints} x {dmp.n_basis} = "
                          f"{dmp.n_weights}")
    dmp.weights_flat = w.ravel()
    return dmp


def resimulate(reader: BagReader, episodes: Sequence[EpisodeInfo], *,
               sim_config: Mapping[str, Any] | None = None, dmp_file: str | None = None,
               joint_names: Sequence[str] | None = None) -> list[Departure]:
    """Run the recorded weights of ``episodes`` again on the simulated arm (the direct path,
    :class:`ballcup_ros.task.episode.DirectRobot`) and compare the ball paths.

    For a bag recorded by this simulator with the same configuration the paths agree to the
    last bit; for one recorded on another model or a real arm the departure is the gap
    between the two worlds.

    Parameters
    ----------
    reader : BagReader
    episodes : sequence of EpisodeInfo
        Learner episodes (with weights and the DMP's start/goal/duration).
    sim_config : mapping, optional
        Overrides of ``config/sim.yaml`` for the re-simulation (e.g. ``{"string.length":
        0.35}``).
    dmp_file : str, optional
        DMP file to use instead of the recorded one.
    joint_names : sequence of str, optional
        Default: the simulator's.

    Returns
    -------
    list of Departure

    The episodes run with the catch their run learned with (the bag's ``catch`` record; a bag
    without one: none, the DMP alone).
    """
    from ballcup_ros.sim.simulator import BallCupSim
    from ballcup_ros.task.catch.policy import with_catch
    from ballcup_ros.task.catch.settings import CATCH_RECORD, settings_from_record
    from ballcup_ros.task.episode import DirectRobot, evaluate
    sim = BallCupSim(sim_config)
    robot = DirectRobot(sim)
    names = list(joint_names) if joint_names is not None else sim.joint_names
    records = reader.metadata(CATCH_RECORD)
    catch = settings_from_record(records[0][1] if records else None)
    out = []
    for info in episodes:
        dmp = episode_dmp(info, dmp_file)
        recorded = read_episode_record(reader, info, names)
        again = robot.run(with_catch(dmp, catch))
        result = evaluate(again, robot.cup_geometry)
        mx, rms, n = departure(recorded.ball_pos, again.ball_pos)
        out.append(Departure(episode=info.label, max_m=mx, rms_m=rms, ticks=n,
                             recorded_return=info.ret, resimulated_return=result.reward,
                             recorded_success=info.success, resimulated_success=result.success,
                             recorded=recorded, resimulated=again))
    return out
