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


def _stamp(msg) -> int:
    s = msg.header.stamp
    return s.sec * 1_000_000_000 + s.nanosec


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
    from rclpy.serialization import deserialize_message

    from ballcup_ros.robot.joint_map import JointStateMapper
    n = len(joint_names)
    out: list = []
    if key == "js":
        from sensor_msgs.msg import JointState
        mapper = mapper or JointStateMapper(joint_names)
        for data in chunks:
            try:
                msg = deserialize_message(data, JointState)
                mapper(msg.name, msg.position, msg.velocity)
            except Exception as exc:  # noqa: BLE001 - undecodable bytes or unknown joints: a bad sample
                out.append(str(exc) or type(exc).__name__)
                continue
            out.append(JointSample(_stamp(msg), tuple(msg.name), tuple(msg.position), tuple(msg.velocity),
                                   tuple(msg.effort)))
    elif key in ("ball", "cup"):
        from geometry_msgs.msg import PoseStamped
        for data in chunks:
            try:
                msg = deserialize_message(data, PoseStamped)
            except Exception:  # noqa: BLE001
                out.append("undecodable")
                continue
            p, o = msg.pose.position, msg.pose.orientation
            norm = o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w
            if not math.isfinite(p.x + p.y + p.z + norm) or (key == "cup" and not norm > 1e-12):
                out.append("non-finite pose" if not math.isfinite(p.x + p.y + p.z + norm) else "zero quaternion")
                continue
            out.append(PoseSample(_stamp(msg), (p.x, p.y, p.z), (o.x, o.y, o.z, o.w)))
    elif key == "ref":
        from trajectory_msgs.msg import JointTrajectory
        for data in chunks:
            try:
                msg = deserialize_message(data, JointTrajectory)
            except Exception:  # noqa: BLE001
                out.append("undecodable")
                continue
            if len(msg.points) != 1:
                out.append(f"{len(msg.points)} points")
                continue
            pos = tuple(msg.points[0].positions)
            if len(pos) != n or not math.isfinite(sum(pos)):
                out.append("positions not finite or not one per joint")
                continue
            out.append(ReferenceSample(_stamp(msg), pos))
    else:
        raise ValueError(f"unknown stream {key!r}; expected one of {KEYS}")
    return out
