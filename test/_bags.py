"""A learner-format bag written from an EpisodeRecord, as another robot or model would record
it (for the replay and live-view tests)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ballcup_ros.io.bag import BagWriter
from ballcup_ros.robot.description import robot_description


def write_episode_bag(path: Path, record, weights, dmp, *, joint_names=None, topics=None):
    """A learner-format bag of one episode from an EpisodeRecord: /joint_states, /ball/pose,
    /cup/pose by tick (2 ms apart), then an episode record with return 0.5."""
    import mujoco
    names = joint_names or robot_description().joint_names
    topics = topics or ["/joint_states", "/ball/pose", "/cup/pose"]
    dt = 2_000_000
    t0 = 10**9
    with BagWriter(path, metadata={"seed": "0"}) as w:
        axis_quat = np.empty(4)
        for k in range(len(record.t)):
            ns = t0 + k * dt
            stamp = {"sec": ns // 10**9, "nanosec": ns % 10**9}
            if "/joint_states" in topics:
                q = list(record.q[k][: len(names)]) + [0.0] * max(0, len(names) - 7)
                w.write("/joint_states", "sensor_msgs/msg/JointState",
                        {"header": {"stamp": stamp}, "name": names, "position": q,
                         "velocity": q, "effort": q}, ns)
            if "/ball/pose" in topics:
                b = record.ball_pos[k]
                w.write("/ball/pose", "geometry_msgs/msg/PoseStamped",
                        {"header": {"stamp": stamp, "frame_id": "world"},
                         "pose": {"position": {"x": b[0], "y": b[1], "z": b[2]},
                                  "orientation": {"w": 1.0}}}, ns)
            if "/cup/pose" in topics:
                c, a = record.cup_pos[k], record.cup_axis[k]
                # a rotation whose z axis is the cup axis
                mujoco.mju_quatZ2Vec(axis_quat, np.ascontiguousarray(a))
                w.write("/cup/pose", "geometry_msgs/msg/PoseStamped",
                        {"header": {"stamp": stamp, "frame_id": "world"},
                         "pose": {"position": {"x": c[0], "y": c[1], "z": c[2]},
                                  "orientation": {"x": axis_quat[1], "y": axis_quat[2],
                                                  "z": axis_quat[3], "w": axis_quat[0]}}}, ns)
        w.write_metadata("episode", {k: json.dumps(v) for k, v in {
            "index": 0, "kind": "explore", "return": 0.5, "success": False, "t_c": None,
            "first_stamp_ns": t0, "last_stamp_ns": t0 + (len(record.t) - 2) * dt,
            "dmp": {"start": dmp.start.tolist(), "goal": dmp.goal.tolist(),
                    "duration": dmp.duration, "n_basis": dmp.n_basis, "dmp_file": ""},
            "weights": weights.ravel().tolist()}.items()})
    return path
