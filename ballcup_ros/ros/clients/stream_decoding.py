"""The episode client's streams decoded: CDR bytes (as its raw subscriptions took them) into
compact samples holding what an episode record needs (stamp and numbers as tuples, no
message objects kept).

Decoding is rclpy's (``deserialize_message``): ~25-60 us per message on the 2-core machine
of docs/speed_graph.md, ~8000 messages per 3 s lockstep episode (joint states, ball, cup,
reference), ~0.4 s after the episode. A worker process decoding on the other core while the
episode ran took that off the end of the episode, but the episodes got no faster (6 episodes
each, interleaved: 2.81 s mean with the worker, 2.74 s without), so decoding stays in the
client's process.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence, Union

__all__ = ["JointSample", "PoseSample", "ReferenceSample", "decode_chunk", "KEYS"]

#: the streams, by key: joint states, ball pose, cup pose, the dmp node's reference
KEYS = ("js", "ball", "cup", "ref")


class JointSample(NamedTuple):
    """One accepted /joint_states: its stamp (ns) and fields as the driver sent them (tuples,
    in the message's joint order; ``effort`` may be empty)."""
    stamp_ns: int
    name: tuple
    position: tuple
    velocity: tuple
    effort: tuple


class PoseSample(NamedTuple):
    """One accepted ball or cup pose: stamp (ns), position (x, y, z) m, orientation (x, y, z, w)."""
    stamp_ns: int
    position: tuple
    orientation: tuple


class ReferenceSample(NamedTuple):
    """One accepted /dmp/reference: stamp (ns) and its single point's positions (rad)."""
    stamp_ns: int
    positions: tuple


Sample = Union[JointSample, PoseSample, ReferenceSample]


def _each_decoded(chunks: Sequence[bytes], msg_type):
    """rclpy's decoding of each message; None for bytes that do not decode as ``msg_type``."""
    from rclpy.serialization import deserialize_message
    for data in chunks:
        try:
            yield deserialize_message(data, msg_type)
        except Exception:  # noqa: BLE001 - undecodable bytes: a bad sample, named by the caller
            yield None


def decode_chunk(key: str, chunks: Sequence[bytes], joint_names: Sequence[str], mapper=None) -> list:
    """Decode one stream's messages: per message, a sample or a str naming why it was rejected.

    Parameters
    ----------
    key : {"js", "ball", "cup", "ref"}
    chunks : sequence of bytes
        CDR messages of that stream, in arrival order.
    joint_names : sequence of str
        The arm's joints: a joint state must name them all with finite positions and
        velocities; a reference must have one point of that many finite positions.
    mapper : JointStateMapper, optional
        Reused across calls (it caches the message's joint order).
    """
    from ballcup_ros.robot.joint_map import JointStateMapper
    from ballcup_ros.ros.nodes._ros import stamp_to_ns
    n = len(joint_names)
    out: list = []
    if key == "js":
        from sensor_msgs.msg import JointState
        mapper = mapper or JointStateMapper(joint_names)
        for msg in _each_decoded(chunks, JointState):
            if msg is None:
                out.append("undecodable")
                continue
            try:
                mapper(msg.name, msg.position, msg.velocity)
            except ValueError as exc:       # unknown joints, sizes, NaN: a bad sample
                out.append(str(exc))
                continue
            out.append(JointSample(stamp_to_ns(msg.header.stamp), tuple(msg.name), tuple(msg.position),
                                   tuple(msg.velocity), tuple(msg.effort)))
    elif key in ("ball", "cup"):
        from geometry_msgs.msg import PoseStamped
        for msg in _each_decoded(chunks, PoseStamped):
            if msg is None:
                out.append("undecodable")
                continue
            p, o = msg.pose.position, msg.pose.orientation
            norm = o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w
            if not math.isfinite(p.x + p.y + p.z + norm):
                out.append("non-finite pose")
            elif key == "cup" and not norm > 1e-12:
                out.append("zero quaternion")
            else:
                out.append(PoseSample(stamp_to_ns(msg.header.stamp), (p.x, p.y, p.z), (o.x, o.y, o.z, o.w)))
    elif key == "ref":
        from trajectory_msgs.msg import JointTrajectory
        for msg in _each_decoded(chunks, JointTrajectory):
            if msg is None:
                out.append("undecodable")
            elif len(msg.points) != 1:
                out.append(f"{len(msg.points)} points")
            elif len(msg.points[0].positions) != n or not math.isfinite(sum(msg.points[0].positions)):
                out.append("positions not finite or not one per joint")
            else:
                out.append(ReferenceSample(stamp_to_ns(msg.header.stamp), tuple(msg.points[0].positions)))
    else:
        raise ValueError(f"unknown stream {key!r}; expected one of {KEYS}")
    return out
