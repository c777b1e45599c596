"""ballcup_ros.io.bag: ros2-profile MCAP bags, checked with independent readers (mcap's own reader
for the summary/Statistics, rosbags with its built-in Jazzy type store for every message), and
crash safety tested for real (a writer process killed with SIGKILL; truncated copies)."""
from __future__ import annotations

import random
import signal
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.records import Chunk, Message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from ballcup_ros.io import bag as bagmod
from ballcup_ros.io.bag import BagError, BagReader, BagWriter, message_definition, repair

JAZZY = get_typestore(Stores.ROS2_JAZZY)
SEP = "=" * 80
JS = "sensor_msgs/msg/JointState"
F64 = "std_msgs/msg/Float64MultiArray"
PT = "geometry_msgs/msg/PointStamped"
CLOCK = "rosgraph_msgs/msg/Clock"


def rosbags_read(path: Path, decode: bool = True):
    """All messages of a bag through rosbags (its mcap reader + built-in Jazzy types)."""
    out = []
    with RosbagsReader(path) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
        for conn, t, raw in r.messages():
            out.append((conn.topic, t,
                        JAZZY.deserialize_cdr(raw, conn.msgtype) if decode else raw))
        total = r.message_count
    return out, counts, types, total


def msg_file(pkg: str, name: str) -> str:
    return bagmod.find_msg_file(pkg, name).read_text(encoding="utf-8")


# ------------------------------------------------------------------------------ definitions
def test_joint_state_definition_is_what_ros2_bag_writes():
    expected = (msg_file("sensor_msgs", "JointState")
                + "\n" + SEP + "\nMSG: std_msgs/Header\n" + msg_file("std_msgs", "Header")
                + "\n" + SEP + "\nMSG: builtin_interfaces/Time\n"
                + msg_file("builtin_interfaces", "Time"))
    assert message_definition(JS) == expected


def test_dependency_closure_order_and_rosbags_parses_it_to_the_jazzy_types():
    name = "geometry_msgs/msg/PoseWithCovarianceStamped"
    text = message_definition(name)
    deps = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    # depth first, each type once, a type's dependencies sorted (rosbag2's order)
    assert deps == ["geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose",
                    "geometry_msgs/Point", "geometry_msgs/Quaternion", "std_msgs/Header",
                    "builtin_interfaces/Time"]
    assert text.count(SEP + "\nMSG: ") == len(deps)
    for t in (name, JS, F64, PT, CLOCK, "trajectory_msgs/msg/JointTrajectory"):
        types = get_types_from_msg(message_definition(t), t)
        assert t in types
        for k, v in types.items():
            assert v == JAZZY.fielddefs[k], k


def test_definitions_found_without_ament_prefix_path(monkeypatch):
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    bagmod.find_msg_file.cache_clear()
    bagmod.message_definition.cache_clear()
    try:
        assert bagmod.find_msg_file("std_msgs", "Float64MultiArray").is_file()
        assert "MSG: std_msgs/MultiArrayDimension" in message_definition(F64)
    finally:
        bagmod.find_msg_file.cache_clear()
        bagmod.message_definition.cache_clear()


def test_missing_definition_and_bad_type_names_are_clear(tmp_path):
    with pytest.raises(BagError, match="nonexistent_msgs/msg/Foo"):
        message_definition("nonexistent_msgs/msg/Foo")
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        message_definition("sensor_msgs/JointState")
    with BagWriter(tmp_path / "a.mcap") as w:
        with pytest.raises(BagError, match="nonexistent_msgs/msg/Foo"):
            w.add_topic("/x", "nonexistent_msgs/msg/Foo")


@pytest.mark.process
def test_core_bag_module_works_without_rclpy(spawn, tmp_path):
    code = textwrap.dedent(f"""
        import sys
        sys.modules['rclpy'] = None
        from ballcup_ros.io.bag import BagWriter, BagReader
        with BagWriter({str(tmp_path / 'n.mcap')!r}, metadata={{'seed': '1'}}) as w:
            w.write('/js', 'sensor_msgs/msg/JointState', {{'position': [1.0, 2.0]}}, 5)
        r = BagReader({str(tmp_path / 'n.mcap')!r})
        assert [m.message.position for m in r.messages()] == [[1.0, 2.0]]
        loaded = [m for m in sys.modules if m.split('.')[0] == 'rclpy' and sys.modules[m]]
        assert not loaded, loaded
        print('OK')
    """)
    child = spawn.run([sys.executable, "-c", code], timeout=60)
    assert child.returncode == 0 and "OK" in child.stdout(), child.output()


# ------------------------------------------------------------------------------ round trip
def _rclpy_messages():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    out = []   # (topic, type, object, log_time)
    for i in range(60):
        t = 1_700_000_000_000_000_000 + i * 2_000_000
        js = JointState()
        js.header.stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
        js.header.frame_id = "base"
        js.name = [f"joint_{j}" for j in range(7)]
        js.position = [0.1 * i + j for j in range(7)]
        js.velocity = [-0.5 * i] * 7
        js.effort = [float(j * i) for j in range(7)]
        out.append(("/joint_states", JS, js, t))
        if i % 3 == 0:
            f = Float64MultiArray()
            f.layout.dim = [MultiArrayDimension(label="joint", size=7, stride=7)]
            f.data = [float(i)] * 7
            out.append(("/torque", F64, f, t + 1))
        if i % 10 == 0:
            p = PointStamped()
            p.header.frame_id = "world"
            p.point.x, p.point.y, p.point.z = 0.01 * i, -1.0, 2.5
            out.append(("/ball", PT, p, t + 2))
    return out, serialize_message


def _check_equal(topic, decoded, original):
    if topic == "/joint_states":
        assert decoded.header.frame_id == original.header.frame_id
        assert decoded.header.stamp.sec == original.header.stamp.sec
        assert decoded.header.stamp.nanosec == original.header.stamp.nanosec
        assert list(decoded.name) == list(original.name)
        for f in ("position", "velocity", "effort"):
            assert list(getattr(decoded, f)) == list(getattr(original, f))
    elif topic == "/torque":
        assert list(decoded.data) == list(original.data)
        assert [(d.label, d.size, d.stride) for d in decoded.layout.dim] == \
               [(d.label, d.size, d.stride) for d in original.layout.dim]
    elif topic == "/ball":
        assert (decoded.point.x, decoded.point.y, decoded.point.z) == \
               (original.point.x, original.point.y, original.point.z)
        assert decoded.header.frame_id == original.header.frame_id


@pytest.mark.parametrize("compression", ["zstd", "lz4", None])
def test_round_trip_checked_by_mcap_and_rosbags(tmp_path, compression):
    msgs, serialize = _rclpy_messages()
    path = tmp_path / "run.mcap"
    with BagWriter(path, compression=compression, metadata={"seed": "7", "cmd": "pytest"},
                   chunk_size=4096) as w:
        for n, (topic, ty, obj, t) in enumerate(msgs):
            if topic == "/ball":
                w.write(topic, ty, obj, t, publish_time_ns=t - 5)   # object path (mcap_ros2)
            else:
                w.write(topic, ty, serialize(obj), t)               # raw CDR bytes
            if n == len(msgs) // 2:
                w.write_metadata("episode", {"index": "0", "reward": "0.25"})
        w.write_metadata("episode", {"index": "1", "reward": "0.5"})
    counts = {}
    for topic, *_ in msgs:
        counts[topic] = counts.get(topic, 0) + 1

    # mcap's own reader: header, summary, Statistics, schemas, channels, metadata
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        stats = summary.statistics
        assert stats is not None
        assert stats.message_count == len(msgs)
        assert stats.metadata_count == 3
        assert stats.message_start_time == min(m[3] for m in msgs)
        assert stats.message_end_time == max(m[3] for m in msgs)
        by_topic = {ch.topic: ch for ch in summary.channels.values()}
        assert {t: stats.channel_message_counts[ch.id] for t, ch in by_topic.items()} == counts
        for topic, ch in by_topic.items():
            assert ch.message_encoding == "cdr"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "ros2msg"
            expected_type = {"/joint_states": JS, "/torque": F64, "/ball": PT}[topic]
            assert schema.name == expected_type
            assert schema.data.decode() == message_definition(expected_type)
        assert [m.name for m in reader.iter_metadata()] == ["bag", "episode", "episode"]
        assert summary.chunk_indexes and all(
            ci.compression == (compression or "") for ci in summary.chunk_indexes)

    # rosbags decodes every message, values equal what was written
    got, rb_counts, rb_types, total = rosbags_read(path)
    assert total == len(msgs) == len(got)
    assert rb_counts == counts
    assert rb_types == {"/joint_states": JS, "/torque": F64, "/ball": PT}
    for (topic, t, dec), (otopic, _ty, obj, ot) in zip(got, msgs):
        assert (topic, t) == (otopic, ot)
        _check_equal(topic, dec, obj)

    # and so does BagReader
    r = BagReader(path)
    assert r.complete and r.damage is None
    assert r.topics() == rb_types
    assert r.message_count() == len(msgs)
    assert {t: r.message_count(t) for t in counts} == counts
    assert r.message_count("/nope") == 0
    assert r.metadata() == [("bag", {"seed": "7", "cmd": "pytest"}),
                            ("episode", {"index": "0", "reward": "0.25"}),
                            ("episode", {"index": "1", "reward": "0.5"})]
    assert r.metadata("episode")[1][1]["reward"] == "0.5"
    decoded = list(r.messages())
    assert len(decoded) == len(msgs)
    for m, (otopic, oty, obj, ot) in zip(decoded, msgs):
        assert (m.topic, m.msg_type, m.log_time_ns) == (otopic, oty, ot)
        _check_equal(m.topic, m.message, obj)
    topic, ty, t, data = next(iter(r.raw_messages("/joint_states")))
    assert (topic, ty, t) == ("/joint_states", JS, msgs[0][3]) and isinstance(data, bytes)
    # publish time kept
    pubs = [ev[4] for ev in r.entries() if ev[0] == "message" and ev[1] == "/ball"]
    assert pubs == [t - 5 for topic, _, _, t in msgs if topic == "/ball"]


def test_filters_and_require_topics(tmp_path):
    path = tmp_path / "f.mcap"
    with BagWriter(path) as w:
        for i in range(100):
            w.write("/a", F64, {"data": [float(i)]}, 1000 + i)
            w.write("/b", CLOCK, {"clock": {"sec": i}}, 1000 + i)
    r = BagReader(path)
    assert [m.message.data[0] for m in r.messages("/a", start_ns=1010, end_ns=1020)] == \
           [float(i) for i in range(10, 20)]
    assert [m.message.clock.sec for m in r.messages(["/b"], start_ns=1098)] == [98, 99]
    assert list(r.messages(["/missing"])) == []
    assert (r.start_ns, r.end_ns) == (1000, 1099)
    r.require_topics(["/a", "/b"])
    r.require_topics({"/a": F64})
    with pytest.raises(BagError, match=r"'/missing'.*'/also_missing'"):
        r.require_topics(["/a", "/missing", "/also_missing"])
    with pytest.raises(BagError, match="expected sensor_msgs/msg/JointState"):
        r.require_topics({"/a": JS})


def test_objects_dicts_numpy_and_decoded_messages_encode(tmp_path):
    import numpy as np
    from sensor_msgs.msg import JointState

    # empty velocity/effort: rclpy's serialize_message would add 8 junk bytes here (its size
    # estimate), which rosbags rejects; the object path must write the exact CDR
    js = JointState(name=["a", "b"], position=[1.0, 2.0])
    src = tmp_path / "src.mcap"
    with BagWriter(src) as w:
        w.write("/js", JS, js, 1)                                        # rclpy object
        w.write("/js", JS, {"name": ["c"], "position": np.array([3.5])}, 2)  # dict + numpy
        w.write("/pt", PT, {"point": {"x": np.float64(4.0)}}, 3)
        with pytest.raises(TypeError, match="JointState"):
            w.write("/pt", PT, js, 4)                                    # wrong object type
    again = tmp_path / "again.mcap"
    with BagWriter(again) as w:                                          # re-encode decoded
        for m in BagReader(src).messages():
            w.write(m.topic, m.msg_type, m.message, m.log_time_ns)
    for path in (src, again):
        got, *_ = rosbags_read(path)
        assert list(got[0][2].position) == [1.0, 2.0] and got[0][2].name == ["a", "b"]
        assert list(got[1][2].position) == [3.5] and got[1][2].name == ["c"]
        assert got[2][2].point.x == 4.0


def test_writer_argument_errors(tmp_path):
    w = BagWriter(tmp_path / "e.mcap", compression=None)
    w.write("/a", F64, b"\x00\x01\x00\x00" + bytes(12), 10)
    with pytest.raises(BagError, match="'/a' is recorded as std_msgs/msg/Float64MultiArray"):
        w.write("/a", JS, b"", 11)
    with pytest.raises(TypeError, match="nanoseconds"):
        w.write("/a", F64, b"", 1.5)
    with pytest.raises(ValueError):
        w.write("/a", F64, b"", -1)
    with pytest.raises(TypeError, match="str"):
        w.write_metadata("episode", {"reward": 0.5})
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        w.write("/b", "JointState", b"", 1)
    w.close()
    w.close()   # idempotent
    with pytest.raises(BagError, match="closed"):
        w.write("/a", F64, b"", 12)
    with pytest.raises(ValueError):
        BagWriter(tmp_path / "x.mcap", compression="gzip")
    # the failed calls left the file intact
    r = BagReader(tmp_path / "e.mcap")
    assert r.complete and r.message_count() == 1


def test_reader_errors(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_bytes(b"these are not the bytes you are looking for")
    with pytest.raises(BagError, match="not an MCAP file"):
        BagReader(bad)
    from mcap.writer import Writer
    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    with pytest.raises(BagError, match="profile"):
        BagReader(other)
    with pytest.raises(FileNotFoundError):
        BagReader(tmp_path / "absent.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    r = BagReader(empty)
    assert not r.complete and "empty" in r.damage and r.message_count() == 0


# ------------------------------------------------------------------------------ crash safety
def test_flushed_data_is_readable_while_the_writer_is_open(tmp_path):
    path = tmp_path / "live.mcap"
    w = BagWriter(path, metadata={"seed": "1"})
    for i in range(50):
        w.write("/a", F64, {"data": [float(i)]}, i)
    w.write_metadata("episode", {"index": "0"})
    for i in range(50, 60):           # not flushed: in the writer's chunk, not in the file
        w.write("/a", F64, {"data": [float(i)]}, i)
    r = BagReader(path)
    assert not r.complete and "did not close" in r.damage
    assert r.message_count() == 50 and [n for n, _ in r.metadata()] == ["bag", "episode"]
    w.flush()
    assert BagReader(path).message_count() == 60
    w.close()
    r = BagReader(path)
    assert r.complete and r.message_count() == 60


CHILD = textwrap.dedent("""
    import sys, time
    from mcap_ros2._dynamic import serialize_dynamic
    from ballcup_ros.io.bag import BagWriter, message_definition

    path, n_episodes, pause_episode, chunk_size = (sys.argv[1], int(sys.argv[2]),
                                                   int(sys.argv[3]), int(sys.argv[4]))
    TOPICS = [("/joint_states", "sensor_msgs/msg/JointState"),
              ("/dmp/reference", "sensor_msgs/msg/JointState"),
              ("/torque", "std_msgs/msg/Float64MultiArray"),
              ("/ball", "geometry_msgs/msg/PointStamped"),
              ("/clock", "rosgraph_msgs/msg/Clock")]
    enc = {ty: serialize_dynamic(ty, message_definition(ty))[ty] for _, ty in TOPICS}

    def value(ty, ep, k):
        return {"sensor_msgs/msg/JointState": {"name": ["j"] * 7, "position": [ep, k] * 3},
                "std_msgs/msg/Float64MultiArray": {"data": [float(ep)] * 7},
                "geometry_msgs/msg/PointStamped": {"point": {"x": float(ep)}},
                "rosgraph_msgs/msg/Clock": {"clock": {"sec": ep}}}[ty]

    T0 = 1_000_000_000_000
    w = BagWriter(path, metadata={"seed": "42"}, chunk_size=chunk_size)
    print("START", flush=True)
    for ep in range(n_episodes):
        data = [enc[ty](value(ty, ep, k)) for k, (_, ty) in enumerate(TOPICS)]
        for tick in range(2000):
            if ep == pause_episode and tick == 1000:
                print("MID", ep, flush=True)
                time.sleep(60)
            t = T0 + ep * 10**9 + tick * 10**5
            for k, (topic, ty) in enumerate(TOPICS):
                w.write(topic, ty, data[k], t + k)
        w.write_metadata("episode", {"index": str(ep), "ticks": "2000"})
        w.flush()
        print("DONE", ep, flush=True)
    w.close()
    print("CLOSED", flush=True)
""")
TOPICS5 = ["/joint_states", "/dmp/reference", "/torque", "/ball", "/clock"]
T0 = 1_000_000_000_000


def _expected(n):
    """The first ``n`` (topic, log time) pairs the child writes."""
    out = []
    for i in range(n):
        ep, rest = divmod(i, 10_000)
        tick, k = divmod(rest, 5)
        out.append((TOPICS5[k], T0 + ep * 10**9 + tick * 10**5 + k))
    return out


def _episode_of(t):
    return (t - T0) // 10**9


def _check_cut_bag(path: Path):
    """Invariants of a bag whose writer was killed; returns (reader, complete episodes,
    messages of the episode in progress)."""
    r = BagReader(path)
    assert not r.complete and r.damage
    got = [(m.topic, m.log_time_ns) for m in r.raw_messages()]
    assert got == _expected(len(got)), "recovered messages are not a prefix of those written"
    assert r.message_count() == len(got)
    episodes = [int(v["index"]) for n, v in r.metadata("episode")]
    assert r.metadata()[0] == ("bag", {"seed": "42"})
    assert episodes == list(range(len(episodes)))
    # every committed episode is whole; after the last "episode" record come only messages of
    # the episode in progress (a prefix of it)
    per_episode, current = [], 0
    for ev in r.entries():
        if ev[0] == "metadata" and ev[1] == "episode":
            per_episode.append(current)
            current = 0
        elif ev[0] == "message":
            assert _episode_of(ev[3]) == len(per_episode)
            current += 1
    assert per_episode == [10_000] * len(episodes)
    assert current <= 10_000   # == only if killed between the last write and the marker
    return r, len(episodes), current


@pytest.mark.process
@pytest.mark.parametrize("chunk_size", [1024 * 1024, 32 * 1024])
def test_kill_9_mid_episode_loses_only_that_episode(spawn, tmp_path, chunk_size):
    script = tmp_path / "writer.py"
    script.write_text(CHILD)
    path = tmp_path / "killed.mcap"
    child = spawn([sys.executable, str(script), str(path), "4", "2", str(chunk_size)])
    child.wait_for(r"MID 2", timeout=60)
    child.send_signal(signal.SIGKILL)
    assert child.wait(10) == -signal.SIGKILL
    assert "DONE 1" in child.stdout() and "DONE 2" not in child.stdout()

    r, episodes, partial = _check_cut_bag(path)
    assert episodes == 2
    if chunk_size >= 1024 * 1024:
        # 5000 messages of episode 2 (~0.3 MB) fit in one chunk: nothing of it is on disk
        assert partial == 0 and r.message_count() == 20_000
    else:
        # chunks of 32 KiB were completed during episode 2: those survive, whole
        assert 0 < partial < 5_000

    fixed = tmp_path / "fixed.mcap"
    report = repair(path, fixed)
    assert not report.was_complete and report.messages == r.message_count()
    got, counts, types, total = rosbags_read(fixed)    # independent reader, every message
    assert total == len(got) == r.message_count()
    assert [(t, ts) for t, ts, _ in got] == _expected(len(got))
    for topic, ts, msg in got:
        ep = _episode_of(ts)
        if topic in ("/joint_states", "/dmp/reference"):
            assert list(msg.position[:2]) == [ep, TOPICS5.index(topic)]
        elif topic == "/torque":
            assert list(msg.data) == [float(ep)] * 7
        elif topic == "/ball":
            assert msg.point.x == float(ep)
        else:
            assert msg.clock.sec == ep
    fixed_r = BagReader(fixed)
    assert fixed_r.complete
    assert [n for n, _ in fixed_r.metadata()] == ["bag", "episode", "episode", "repair"]
    trimmed = tmp_path / "trimmed.mcap"
    rep = repair(path, trimmed, cut_after_last="episode")
    assert rep.messages == 20_000 and rep.dropped_messages == partial
    assert rosbags_read(trimmed)[3] == 20_000


@pytest.mark.process
def test_kill_9_at_random_moments(spawn, tmp_path, figures):
    script = tmp_path / "writer.py"
    script.write_text(CHILD)
    rng = random.Random(20240607)
    for round_ in range(3):
        path = tmp_path / f"random{round_}.mcap"
        child = spawn([sys.executable, str(script), str(path), "1000", "-1", str(48 * 1024)])
        child.wait_for("START", timeout=60)
        time.sleep(rng.uniform(0.2, 0.8))
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        r, episodes, partial = _check_cut_bag(path)
        figures[f"bag kill -9 round {round_}"] = (
            f"{episodes} episodes + {partial} messages recovered; {r.damage.split(';')[0]}")
        fixed = tmp_path / f"random{round_}.fixed.mcap"
        repair(path, fixed)
        assert rosbags_read(fixed, decode=False)[3] == r.message_count()


def _reference_bag(tmp_path: Path) -> Path:
    path = tmp_path / "ref.mcap"
    with BagWriter(path, metadata={"seed": "3"}, chunk_size=8 * 1024) as w:
        for ep in range(3):
            for tick in range(300):
                t = 10**9 * ep + tick * 1000
                w.write("/a", F64, {"data": [float(ep), float(tick)]}, t)
                w.write("/b", PT, {"point": {"x": float(tick)}}, t + 1)
            w.write_metadata("episode", {"index": str(ep)})
    return path


def _chunk_layout(path: Path):
    """(end offset, message count) of every chunk and end offset of every metadata record,
    from mcap's own readers."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = []
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                chunks.append(sum(isinstance(x, Message) for x in breakup_chunk(rec)))
    ends = [ci.chunk_start_offset + ci.chunk_length for ci in summary.chunk_indexes]
    meta_ends = [mi.offset + mi.length for mi in summary.metadata_indexes]
    return list(zip(ends, chunks)), meta_ends, summary.chunk_indexes


@pytest.mark.slow
def test_truncated_copies_recover_a_prefix(tmp_path):
    path = _reference_bag(tmp_path)
    data = path.read_bytes()
    full = BagReader(path)
    ref = list(full.raw_messages())
    ref_meta = full.metadata()
    chunks, meta_ends, chunk_indexes = _chunk_layout(path)
    assert len(chunks) >= 6
    rng = random.Random(1)
    offsets = set(range(0, 40)) | set(rng.sample(range(len(data)), 40))
    for ci in chunk_indexes:
        for d in (-1, 0, 1, 30):
            offsets.add(ci.chunk_start_offset + d)
            offsets.add(ci.chunk_start_offset + ci.chunk_length + d)
    offsets |= {len(data) - d for d in (0, 1, 8, 9, 37, 38, 200)}
    cut = tmp_path / "cut.mcap"
    for off in sorted(o for o in offsets if 0 <= o <= len(data)):
        cut.write_bytes(data[:off])
        r = BagReader(cut)                      # never raises on a cut file
        got = list(r.raw_messages())
        assert got == ref[:len(got)], off
        # everything recoverable is recovered: every chunk that ends before the cut, whole
        assert len(got) == sum(n for end, n in chunks if end <= off), off
        assert r.message_count() == len(got)
        assert r.metadata() == ref_meta[:sum(1 for e in meta_ends if e <= off)], off
        if off == len(data):
            assert r.complete and r.damage is None
        else:
            assert not r.complete and r.damage, off
        if off in (len(data) // 3, len(data) - 1):
            fixed = tmp_path / f"fixed{off}.mcap"
            rep = repair(cut, fixed)
            got_rb, *_, total = rosbags_read(fixed)
            assert total == len(got) == rep.messages
            assert [(t, ts) for t, ts, _ in got_rb] == [(m.topic, m.log_time_ns) for m in got]


def test_corrupt_chunk_is_damage_not_garbage(tmp_path):
    path = _reference_bag(tmp_path)
    data = bytearray(path.read_bytes())
    _, _, chunk_indexes = _chunk_layout(path)
    victim = chunk_indexes[2]
    data[victim.chunk_start_offset + victim.chunk_length - 5] ^= 0xFF   # inside compressed data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = BagReader(bad)                  # summary intact: looks complete until read
    with pytest.raises(BagError, match="damaged"):
        list(r.raw_messages())
    r = BagReader(bad, verify=True)
    assert not r.complete and f"at byte {victim.chunk_start_offset}" in r.damage
    ref = list(BagReader(path).raw_messages())
    got = list(r.raw_messages())
    assert 0 < len(got) < len(ref) and got == ref[:len(got)]
    rep = repair(bad, tmp_path / "fixed.mcap")
    assert rep.messages == len(got) and rosbags_read(tmp_path / "fixed.mcap")[3] == len(got)


def test_repair_of_a_complete_bag_keeps_everything(tmp_path):
    path = _reference_bag(tmp_path)
    out = tmp_path / "copy.mcap"
    rep = repair(path, out, compression=None)
    assert rep.was_complete and rep.damage is None and rep.messages == 1800
    a, b = BagReader(path), BagReader(out)
    assert list(a.raw_messages()) == list(b.raw_messages())
    assert b.metadata()[:-1] == a.metadata() and b.metadata()[-1][0] == "repair"
    assert b.chunk_count == a.chunk_count
    assert b.definition(F64) == a.definition(F64)
    with pytest.raises(ValueError):
        repair(path, path)
