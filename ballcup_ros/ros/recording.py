"""The one recorder of the graph's topics, as rosbag2 records: raw subscriptions, each message
written as the CDR bytes it arrived in (never decoded on the way) into a :class:`BagWriter`.

The learners record the episode topics with it, deferred: the episode client's own raw
subscriptions of the streams it takes (joint states, poses, reference) are shared, nothing is
subscribed twice; every message is kept as bytes while the episode runs and written after it
(:meth:`TopicRecorder.write_batches`, called by the client's ``flush_recording``), so the
control loop pays a list append per message, not a screen and an MCAP write. Messages that
could hold a NaN or inf are decoded and, if they do, kept out of the bag and counted. The
teach-in records a demonstration with it as the robot published it, each message written as
it comes (``screen_nonfinite=False``: the fit names a bad sample, the bag keeps the evidence).
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Mapping, Optional

import numpy as np
from rclpy.serialization import deserialize_message

from ballcup_ros.io.monitor import may_hold_nonfinite, may_hold_nonfinite_each
from ballcup_ros.ros.interfaces import message_class
from ballcup_ros.ros.nodes._ros import message_is_finite, qos

__all__ = ["TopicRecorder"]


class TopicRecorder:
    """Raw subscriptions on ``topics``, written into :attr:`writer` while it is set.

    Parameters
    ----------
    node : rclpy.node.Node
        Owns the subscriptions.
    topics : mapping
        ``{topic: "pkg/msg/Type"}``.
    log_time : callable
        ``() -> int`` ns, each message's log time.
    writer : BagWriter, optional
        Record from the start (else from when :attr:`writer` is set).
    latched : iterable of str
        Topics subscribed with the latched QoS (reliable, transient local); the rest as streams.
    screen_nonfinite : bool
        Keep messages holding NaN or inf out of the bag (counted in :attr:`dropped`).
    qos_of : mapping, optional
        ``{topic: QoSProfile}`` for topics subscribed otherwise (a best-effort sensor stream).
    shared : mapping, optional
        ``{topic: Subscription}``: topics another raw subscription takes for this recorder (the
        episode client's); not subscribed again, recorded with that subscription's QoS, their
        bytes handed to :meth:`write_batches`. Makes the recorder deferred.
    deferred : bool
        Keep the messages of its own subscriptions as bytes and write them at
        :meth:`write_batches` (True with ``shared``), not in the callback.

    resolve_names : bool
        Write each topic under the name it resolves to on ``node`` (remapping rules applied: a
        robot of a batch pushed into ``/robot_0`` records ``/robot_0/joint_states``); False
        (default) under the names given, whatever they are remapped to.

    Each
    topic's subscription profile (:attr:`profiles`) is declared to the writer as the topic's
    offered QoS (``BagWriter.declare_topic``) when the writer is set, so that the bag replays
    it alike (the latched /dmp/weights: reliable, transient local, depth 1).
    """

    def __init__(self, node, topics: Mapping[str, str], log_time: Callable[[], Optional[int]],
                 writer=None, latched=(), screen_nonfinite: bool = True, qos_of=None,
                 shared=None, deferred: bool = False, resolve_names: bool = False):
        self.types = dict(topics)
        #: ``{topic: the name it is written under}``
        self.bag_names = {t: node.resolve_topic_name(t) if resolve_names else t for t in self.types}
        qos_of = dict(qos_of or {})
        shared = {t: sub for t, sub in dict(shared or {}).items() if t in self.types}
        qos_of.update({t: sub.qos_profile for t, sub in shared.items()})
        self.deferred = deferred or bool(shared)
        #: ``{topic: [(arrival ns, bytes), ...]}`` taken by its own subscriptions, not yet written
        self.pending: dict[str, list] = {t: [] for t in self.types if t not in shared}
        #: ``{topic: QoSProfile}`` of each subscription (recorded as the topic's offered QoS)
        self.profiles = {
            topic: qos_of.get(topic) or (qos("latched") if topic in latched else qos("stream"))
            for topic in self.types}
        self._writer = None
        self.writer = writer
        self.log_time = log_time
        self.screen = screen_nonfinite
        self.counts = {topic: 0 for topic in self.types}
        self.dropped: dict[str, int] = {}
        self._lock = threading.Lock()
        self.subscriptions = dict(shared)
        self.subscriptions.update({
            topic: node.create_subscription(
                message_class(type_name), topic,
                self._pender(topic) if self.deferred else self._keeper(topic, type_name),
                self.profiles[topic], raw=True)
            for topic, type_name in self.types.items() if topic not in shared})

    @property
    def writer(self):
        """The BagWriter messages go into (None: not recording). Setting one declares each
        topic's type and QoS to it (writers without ``declare_topic`` are used as they are)."""
        return self._writer

    @writer.setter
    def writer(self, writer) -> None:
        declare = getattr(writer, "declare_topic", None)
        if declare is not None:
            for topic, type_name in self.types.items():
                declare(self.bag_names[topic], type_name, self.profiles[topic])
        self._writer = writer

    def matched(self, topics) -> bool:
        """True when each of ``topics`` has a publisher matched (nothing sent is missed)."""
        return all(sub.get_publisher_count() > 0 for topic, sub in self.subscriptions.items() if topic in topics)

    def _pender(self, topic: str):
        buf, now = self.pending[topic], time.monotonic_ns      # the episode client's clock

        def pend(data: bytes):
            buf.append((now(), data))
        return pend

    def write_batches(self, batches: Mapping[str, list], log_times: Callable[[np.ndarray], np.ndarray]) -> int:
        """Write ``batches`` (``{topic: [(arrival ns, bytes), ...]}``, the shared streams;
        arrival on ``time.monotonic_ns``, as its own subscriptions take them) and
        everything its own subscriptions took since the last call, in arrival order, each
        message under the log time ``log_times(arrivals)`` gives (ns, per message); screened
        for NaN and inf first (:attr:`dropped`). Nothing is written (and the own messages are
        let go) while :attr:`writer` is None. Returns the messages written."""
        own = {t: buf for t, buf in self.pending.items() if buf}
        if self.writer is None:
            for buf in own.values():
                buf.clear()
            return 0
        topics, arrivals, datas = [], [], []
        for topic, entries in (*batches.items(), *own.items()):
            if not entries or topic not in self.types:
                continue
            chunk = [data for _, data in entries]
            keep = np.ones(len(chunk), dtype=bool)
            if self.screen:
                typ = message_class(self.types[topic])
                for i in np.flatnonzero(may_hold_nonfinite_each(chunk)):
                    if not _finite(chunk[i], typ):
                        keep[i] = False
                dropped = int(len(chunk) - keep.sum())
                if dropped:
                    self.dropped[topic] = self.dropped.get(topic, 0) + dropped
            for (arrival, data), k in zip(entries, keep):
                if k:
                    topics.append(topic)
                    arrivals.append(arrival)
                    datas.append(data)
        for buf in own.values():
            buf.clear()
        if not datas:
            return 0
        arrival = np.asarray(arrivals, dtype=np.int64)
        order = np.argsort(arrival, kind="stable")
        log_ns = log_times(arrival)
        write, types, counts, names = self.writer.write, self.types, self.counts, self.bag_names
        with self._lock:
            for i in order.tolist():
                topic = topics[i]
                write(names[topic], types[topic], datas[i], int(log_ns[i]))
                counts[topic] += 1
        return len(datas)

    def _keeper(self, topic: str, type_name: str):
        typ = message_class(type_name)

        def keep(data: bytes):
            if self.writer is None:
                return
            if self.screen and may_hold_nonfinite(data) and not _finite(data, typ):
                self.dropped[topic] = self.dropped.get(topic, 0) + 1
                return
            with self._lock:
                if self.writer is None:
                    return
                self.writer.write(self.bag_names[topic], type_name, data, self.log_time() or 0)
                self.counts[topic] += 1
        return keep


def _finite(data: bytes, typ) -> bool:
    """Decode CDR bytes that the cheap screen flagged; undecodable counts as not finite."""
    try:
        return message_is_finite(deserialize_message(data, typ))
    except Exception:  # noqa: BLE001 - undecodable: keep it out
        return False
