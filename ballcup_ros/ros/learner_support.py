"""What the two learner executables (``learner``, ``sarsa_learner``) share on the live graph:
the run folder, the operator's confirmation, the bag recorder of the graph's topics, and the
per-episode record published on /learner/episode and written into the bag."""
from __future__ import annotations

import datetime as _dt
import json
import threading
import time
from pathlib import Path

from rclpy.exceptions import InvalidHandle
from std_msgs.msg import String

from ballcup_ros.ros.clients.dmp_episode_client import Interrupted, RobotTimeout
from ballcup_ros.ros.interfaces import LATCHED, LEARNER_EPISODE, RECORDED, STREAMED, TOPIC_TYPES
from ballcup_ros.ros.logic.operator import OperatorConfirmation
from ballcup_ros.ros.recording import TopicRecorder

__all__ = ["episode_summary", "start_recording", "take_episode_tail", "drain", "publish_record",
           "operator_confirmation", "run_dir", "SharedWriter"]


def episode_summary(log, record, seed: int, algorithm: str) -> dict:
    """The per-episode facts written as MCAP metadata ``episode`` and on /learner/episode (JSON):
    the score, the run, the transport's stamps and gaps, the DMP (episodic optimizers) or the
    optimizer's own facts (``log.details``: SARSA's outcome, shaped return, epsilon)."""
    info = {} if record is None else record.info
    start = info.get("start", {})
    out = {
        "index": log.index, "kind": log.kind, "return": log.reward, "success": log.success,
        "rejected": log.rejected,
        "t_c": log.t_c, "miss_distance": log.miss_distance, "seed": seed, "algorithm": algorithm,
        "attempts": log.attempts, "wall_time": round(log.wall_time, 4),
        "weights_hash": start.get("weights_hash"),
        "coupled": start.get("coupled"),
        "first_stamp_ns": info.get("first_stamp_ns"),
        "last_stamp_ns": info.get("done", {}).get("last_stamp_ns"),
        "dmp": {k: start.get(k) for k in ("start", "goal", "duration", "n_basis", "dmp_file")},
        "gaps": info.get("gaps"), "max_gap": info.get("max_gap"), "longest_gap": info.get("longest_gap"),
        "rates_hz": info.get("rates_hz"), "stale_samples": info.get("stale_samples"),
        "max_sample_age": info.get("max_sample_age"), "cup_source": info.get("cup_source"),
        "clock_skew": info.get("clock_skew"),
        "rejected_samples": info.get("rejected_samples"),
        "episode_params": info.get("reset", {}).get("episode_params"),
        "health": info.get("health"),
    }
    out.update({k: v for k, v in log.details.items() if k != "summary"})
    catch = info.get("done", {}).get("catch") or info.get("catch")
    if catch is not None:                    # the catch's facts: hand-off, plans, scaling, clips
        out["catch"] = catch
    if "sarsa" in info:
        out["sarsa"] = info["sarsa"]
    if "robot" in info:                      # which robot of a batch ran it
        out["robot"] = info["robot"]
    if log.params is not None:
        out["weights"] = [float(v) for v in log.params]
    return out


def operator_confirmation(unattended: bool = False, wait: float = 10.0, should_stop=None):
    """The reset confirmation of a real arm (:class:`~ballcup_ros.ros.logic.operator.OperatorConfirmation`
    on stdin) as the episode client calls it: a stop request while waiting becomes
    :class:`~ballcup_ros.ros.clients.dmp_episode_client.Interrupted`."""
    confirmation = OperatorConfirmation(unattended=unattended, wait=wait, should_stop=should_stop)

    def confirm() -> None:
        try:
            confirmation()
        except KeyboardInterrupt as exc:
            raise Interrupted(str(exc)) from None
    confirm.confirmation = confirmation
    return confirm


def start_recording(robot, writer, timeout: float, log, wait_for=STREAMED, topics=RECORDED,
                    namespaced: bool = False) -> TopicRecorder:
    """Record the recorded topics into ``writer`` through the episode client ``robot`` (a
    :class:`~ballcup_ros.ros.clients.dmp_episode_client.RosRobot`): a deferred
    :class:`~ballcup_ros.ros.recording.TopicRecorder` sharing the client's raw subscriptions of
    its streams (subscribing the rest itself), written at the client's ``flush_recording``
    (after each episode; :func:`take_episode_tail`, :func:`drain`). Waits (up to ``timeout``
    s) until the publishers of ``wait_for`` are matched; on a timeout it warns and records
    what comes. ``topics``: what it records (default every recorded topic); ``namespaced``:
    under the names they resolve to on the client's node (a robot of a batch)."""
    recorder = TopicRecorder(robot.node, {t: TOPIC_TYPES[t] for t in topics}, lambda: robot.latest_js_ns,
                             writer, latched=[t for t in LATCHED if t in topics], shared=robot.stream_subscriptions,
                             resolve_names=namespaced)
    robot.attach_recorder(recorder)
    spin_until = robot.spin_until
    try:
        spin_until(lambda: recorder.matched(wait_for), timeout, "the recorded topics")
    except RobotTimeout as exc:
        log.warn(f"recording may miss the start: {exc}")
    return recorder


def take_episode_tail(executor, robot) -> None:
    """Take the messages of the episode's last ticks still in the queues and write everything
    taken into the bag (``robot.flush_recording``)."""
    for _ in range(5):
        executor.spin_once(timeout_sec=0.002)
    robot.flush_recording()


def drain(executor, robot, seconds: float = 0.3) -> None:
    """Spin ``seconds`` so that what is still queued is taken, then write it into the bag,
    before the bag closes."""
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        try:
            executor.spin_once(timeout_sec=0.02)
        except InvalidHandle:          # an event of a subscription destroyed meanwhile
            pass
    robot.flush_recording()


def publish_record(publisher, writer, name: str, data: dict, stamp_ns: int) -> None:
    """Publish ``data`` as JSON on /learner/episode and, when recording, write the same message
    and an MCAP metadata record ``name`` into the bag, flushed (a kill -9 loses at most the
    next episode)."""
    msg = String(data=json.dumps(data, allow_nan=False))
    publisher.publish(msg)
    if writer is not None:
        declare = getattr(writer, "declare_topic", None)
        profile = getattr(publisher, "qos_profile", None)
        if declare is not None and profile is not None:   # recorded with the publisher's QoS
            declare(LEARNER_EPISODE, "std_msgs/msg/String", profile)
        writer.write(LEARNER_EPISODE, "std_msgs/msg/String", msg, stamp_ns)
        writer.write_metadata(name, {k: json.dumps(v) for k, v in data.items()})
        writer.flush()


def run_dir(base: str, seed: int) -> Path:
    """A new folder ``<base>/<date-time>-seed<seed>`` (``-2``, ``-3``, ... when it exists)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = Path(base) / f"{stamp}-seed{seed}"
    n = 1
    while path.exists():
        n += 1
        path = Path(base) / f"{stamp}-seed{seed}-{n}"
    path.mkdir(parents=True)
    return path


class SharedWriter:
    """One BagWriter written from several threads (the robots of a batch flush their episodes
    from their own threads): every write under one lock; everything else as the writer's."""

    def __init__(self, writer):
        self._writer = writer
        self._lock = threading.Lock()

    def write(self, *args, **kwargs):
        with self._lock:
            return self._writer.write(*args, **kwargs)

    def declare_topic(self, *args, **kwargs):
        with self._lock:
            return self._writer.declare_topic(*args, **kwargs)

    def write_metadata(self, *args, **kwargs):
        with self._lock:
            return self._writer.write_metadata(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._writer, name)
