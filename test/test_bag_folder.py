"""rosbag2 bag folders written by BagWriter (``<folder>/<name>_0.mcap`` + metadata.yaml, version
9 as Jazzy writes it), the recorded QoS and type hashes, crash semantics, repair and reading a
folder wherever a bag is taken."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from ballcup_ros.io import replay
from ballcup_ros.io.bag import (BagError, BagReader, BagWriter, bag_file, parse_qos_yaml,
                                qos_profile, reindex, repair, type_hash)

JS = "sensor_msgs/msg/JointState"
F64 = "std_msgs/msg/Float64MultiArray"
STR = "std_msgs/msg/String"
LATCHED = {"history": "keep_last", "depth": 1, "reliability": "reliable",
           "durability": "transient_local"}
STREAM = {"history": "keep_last", "depth": 1000, "reliability": "reliable",
          "durability": "volatile"}


def _fill(w: BagWriter, episodes=2, ticks=20):
    """/joint_states ticks, a latched /dmp/weights per episode, an 'episode' record after each."""
    t = 10**9
    for ep in range(episodes):
        w.write("/dmp/weights", F64, {"data": [float(ep), 1.0]}, t)
        for k in range(ticks):
            w.write("/joint_states", JS, {"name": ["a"], "position": [float(k)]}, t)
            t += 2_000_000
        w.write("/learner/episode", STR, {"data": json.dumps({"index": ep})}, t)
        w.write_metadata("episode", {"index": str(ep), "kind": '"explore"', "return": "0.5"})
    return t


def _writer(folder: Path, **kw) -> BagWriter:
    w = BagWriter(folder, metadata={"seed": "3", "cmd": "pytest"},
                  qos_of={"/joint_states": STREAM}, **kw)
    w.declare_topic("/dmp/weights", F64, LATCHED)
    return w


def test_a_folder_bag_is_read_by_rosbags_and_mcap_with_qos_and_type_hashes(tmp_path):
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader

    folder = tmp_path / "episodes"
    with _writer(folder) as w:
        _fill(w)
    assert sorted(p.name for p in folder.iterdir()) == ["episodes_0.mcap", "metadata.yaml"]
    counts = {"/dmp/weights": 2, "/joint_states": 40, "/learner/episode": 2}

    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["episodes_0.mcap"]
    assert info["ros_distro"] == "jazzy" and info["custom_data"] == {"seed": "3", "cmd": "pytest"}
    assert info["message_count"] == 44 and info["files"][0]["message_count"] == 44
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {k: v["message_count"] for k, v in topics.items()} == counts
    w_meta = topics["/dmp/weights"]["topic_metadata"]
    assert w_meta["serialization_format"] == "cdr"
    assert w_meta["offered_qos_profiles"] == [qos_profile(LATCHED)]   # a list in version 9
    assert w_meta["type_description_hash"] == type_hash(F64)
    assert type_hash(JS).startswith("RIHS01_")

    # rosbags' rosbag2 reader: topics, counts, QoS, hashes, every message
    with Reader(folder) as r:
        assert r.message_count == 44
        conns = {c.topic: c for c in r.connections}
        assert {t: c.msgcount for t, c in conns.items()} == counts
        (lat,) = conns["/dmp/weights"].ext.offered_qos_profiles
        assert lat.durability == QosDurability.TRANSIENT_LOCAL and lat.depth == 1
        assert lat.reliability == QosReliability.RELIABLE
        (js,) = conns["/joint_states"].ext.offered_qos_profiles
        assert js.durability == QosDurability.VOLATILE and js.depth == 1000
        assert conns["/learner/episode"].ext.offered_qos_profiles == []   # not declared
        assert conns["/joint_states"].digest == type_hash(JS)
        # messages are matched to metadata.yaml's topics by QoS too: all of them come through
        assert sum(1 for _ in r.messages()) == 44
        assert r.duration > 0 and r.start_time == 10**9

    # mcap's own reader: the channels carry the QoS and the hash as rosbag2_storage_mcap does
    with open(bag_file(folder), "rb") as f:
        summary = make_reader(f).get_summary()
        chans = {c.topic: c for c in summary.channels.values()}
        assert summary.statistics.message_count == 44
        assert parse_qos_yaml(chans["/dmp/weights"].metadata["offered_qos_profiles"]) == \
            [qos_profile(LATCHED)]
        assert chans["/joint_states"].metadata["topic_type_hash"] == type_hash(JS)
        assert chans["/learner/episode"].metadata["offered_qos_profiles"] == ""

    r = BagReader(folder)
    assert r.complete and r.folder == folder and r.path == folder / "episodes_0.mcap"
    assert r.qos_profiles("/dmp/weights") == [qos_profile(LATCHED)]
    assert r.type_hash("/joint_states") == type_hash(JS)
    assert [n for n, _ in r.metadata()] == ["bag", "rosbag2", "episode", "episode"]


def test_rclpy_profiles_are_recorded_as_rosbag2_writes_them():
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    p = qos_profile(QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL,
                               deadline=Duration(nanoseconds=2**63 - 1)))
    assert p == {**qos_profile(LATCHED), "deadline": {"sec": 9223372036, "nsec": 854775807}}
    # version 8 (rmw numbers) reads as version 9
    assert qos_profile({"history": 1, "depth": 1, "reliability": 1, "durability": 1}) == \
        qos_profile(LATCHED)
    with pytest.raises(ValueError):
        qos_profile({"reliability": "sometimes"})


@pytest.mark.process
def test_metadata_yaml_after_a_flush_of_a_writer_never_closed_and_repair(tmp_path):
    """A writer killed after a flush (simulated in a child process that exits without closing)
    leaves a folder with a metadata.yaml describing what was flushed; repair() makes it a
    complete bag folder that rosbags reads."""
    from rosbags.rosbag2 import Reader
    folder = tmp_path / "killed"
    code = f"""
import os, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_bag_folder import _writer, _fill
w = _writer(__import__('pathlib').Path({str(folder)!r}))
_fill(w, episodes=2)
w.write('/joint_states', {JS!r}, {{'name': ['a'], 'position': [9.0]}}, 5 * 10**9)  # not flushed
os._exit(0)                               # no close(), no atexit: as kill -9 after the flush
"""
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 44          # what the last flush wrote
    assert not list(folder.glob("*.tmp"))

    r = BagReader(folder)                         # read like a cut bag
    assert not r.complete and r.message_count() == 44
    assert [e.number for e in replay.list_episodes(r)] == [1, 2]

    report = repair(folder, tmp_path / "fixed")
    assert report.messages == 44 and not report.was_complete
    fixed = tmp_path / "fixed"
    assert sorted(p.name for p in fixed.iterdir()) == ["fixed_0.mcap", "metadata.yaml"]
    assert not (tmp_path / "fixed.partial").exists()
    rf = BagReader(fixed)
    assert rf.complete and rf.message_count() == 44
    assert rf.qos_profiles("/dmp/weights") == [qos_profile(LATCHED)]
    assert [n for n, _ in rf.metadata()].count("rosbag2") == 1
    with Reader(fixed) as rb:
        assert rb.message_count == 44 and sum(1 for _ in rb.messages()) == 44
    # reindex rewrites metadata.yaml from the file (here: a deleted one)
    (folder / "metadata.yaml").unlink()
    content = reindex(folder)["rosbag2_bagfile_information"]
    assert content["message_count"] == 44 and content["relative_file_paths"] == ["killed_0.mcap"]
    assert BagReader(folder).bag_info["message_count"] == 44


def test_folder_and_file_read_alike_and_mcap_paths_keep_the_bare_file(tmp_path):
    with _writer(tmp_path / "run") as w:
        _fill(w)
    with _writer(tmp_path / "run.mcap") as w:
        _fill(w)
    assert (tmp_path / "run.mcap").is_file()
    a, b, c = (BagReader(p) for p in (tmp_path / "run", tmp_path / "run" / "run_0.mcap",
                                      tmp_path / "run.mcap"))
    for r in (b, c):
        assert r.topics() == a.topics() and r.message_count() == a.message_count()
        assert [e.values for e in replay.list_episodes(r)] == \
            [e.values for e in replay.list_episodes(a)]
        assert [m[:3] for m in r.raw_messages()] == [m[:3] for m in a.raw_messages()]
        assert r.qos_profiles("/dmp/weights") == [qos_profile(LATCHED)]
    assert "rosbag2" not in [n for n, _ in c.metadata()]          # the bare file: as before
    # a folder without metadata.yaml: its single .mcap
    (tmp_path / "run" / "metadata.yaml").unlink()
    assert BagReader(tmp_path / "run").message_count() == a.message_count()
    # errors
    with pytest.raises(BagError, match="not an empty folder"):
        BagWriter(tmp_path / "run")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="without a .mcap"):
        BagReader(tmp_path / "empty")
    with pytest.raises(FileNotFoundError):
        BagReader(tmp_path / "nope")


def test_the_recorder_declares_each_subscription_profile():
    from ballcup_ros.ros.recording import TopicRecorder

    class Node:
        def create_subscription(self, *args, **kwargs):
            return object()

        def resolve_topic_name(self, name):
            return name

    class Writer:
        def __init__(self):
            self.declared = {}

        def declare_topic(self, topic, type_name, qos):
            self.declared[topic] = (type_name, qos_profile(qos))

    w = Writer()
    TopicRecorder(Node(), {"/joint_states": JS, "/dmp/weights": F64}, lambda: 0, w,
                  latched=("/dmp/weights",))
    assert w.declared["/dmp/weights"] == (F64, qos_profile(LATCHED))
    assert w.declared["/joint_states"] == (JS, qos_profile(STREAM))


def test_resume_and_fit_take_a_folder(tmp_path):
    from ballcup_ros.learning.resume import load_resume_point, ResumeError
    from ballcup_ros.imitation.fitting import read_demonstration, DemonstrationError
    with _writer(tmp_path / "b") as w:
        _fill(w)
    with pytest.raises(ResumeError, match="no 'state'"):        # read, and it says why
        load_resume_point(tmp_path / "b")
    with pytest.raises(DemonstrationError, match="joints"):     # read: joint 'a' is no joint
        read_demonstration(tmp_path / "b")


@pytest.mark.ros
def test_replay_takes_a_folder_and_republishes_with_the_recorded_qos(tmp_path, spawn):
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    folder = tmp_path / "episodes"
    with BagWriter(folder, qos_of={"/joint_states": {**STREAM, "reliability": "best_effort"}}) as w:
        w.declare_topic("/dmp/weights", F64, LATCHED)
        w.write("/dmp/weights", F64, {"data": [1.0]}, 10**9)
        for k in range(5):
            w.write("/joint_states", JS, {"name": ["a"], "position": [float(k)]}, 10**9 + k)
    child = spawn.exe("replay", "--ros-args", "-p", f"bag:={folder}", "-p", "start_delay:=30")
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("qos_probe", context=ctx)
    try:
        deadline = time.monotonic() + 60
        while True:
            infos = {t: node.get_publishers_info_by_topic(t)
                     for t in ("/dmp/weights", "/joint_states")}
            if all(infos.values()):
                break
            assert time.monotonic() < deadline and child.poll() is None, child.output()
            time.sleep(0.1)
        (lat,) = infos["/dmp/weights"]
        assert lat.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert lat.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        (js,) = infos["/joint_states"]
        assert js.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert js.qos_profile.durability == DurabilityPolicy.VOLATILE
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        child.send_signal(signal.SIGTERM)
        child.wait(30)
    assert child.returncode == 0, child.output()
