"""The one recorder of the graph's topics, as rosbag2 records: raw subscriptions, each message
written as the CDR bytes it arrived in (never decoded on the way) into a :class:`BagWriter`.

The learners record the episode topics with it (messages that could hold a NaN or inf are
decoded and, if they do, kept out of the bag and counted); the teach-in records a
demonstration with it as the robot published it (``screen_nonfinite=False``: the fit names a
bad sample, the bag keeps the evidence).
"""
from __future__ import annotations

import threading
from typing import Callable, Mapping, Optional

from rclpy.serialization import deserialize_message

from ballcup_ros.io.monitor import may_hold_nonfinite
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

    Messages are written under the topic names given, whatever they are remapped to. Each
    topic's subscription profile (:attr:`profiles`) is declared to the writer as the topic's
    offered QoS (``BagWriter.declare_topic``) when the writer is set, so that the bag replays
    it alike (the latched /dmp/weights: reliable, transient local, depth 1).
    """

    def __init__(self, node, topics: Mapping[str, str], log_time: Callable[[], Optional[int]],
                 writer=None, latched=(), screen_nonfinite: bool = True, qos_of=None):
        self.types = dict(topics)
        qos_of = dict(qos_of or {})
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
        self.subscriptions = {
            topic: node.create_subscription(
                message_class(type_name), topic, self._keeper(topic, type_name),
                self.profiles[topic], raw=True)
            for topic, type_name in self.types.items()}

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
                declare(topic, type_name, self.profiles[topic])
        self._writer = writer

    def matched(self, topics) -> bool:
        """True when each of ``topics`` has a publisher matched (nothing sent is missed)."""
        return all(sub.get_publisher_count() > 0 for topic, sub in self.subscriptions.items() if topic in topics)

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
                self.writer.write(topic, type_name, data, self.log_time() or 0)
                self.counts[topic] += 1
        return keep


def _finite(data: bytes, typ) -> bool:
    """Decode CDR bytes that the cheap screen flagged; undecodable counts as not finite."""
    try:
        return message_is_finite(deserialize_message(data, typ))
    except Exception:  # noqa: BLE001 - undecodable: keep it out
        return False
