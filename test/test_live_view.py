"""The learner's live view (ballcup_ros.ros.live_view): a Foxglove WebSocket server of
foxglove-sdk, read here by a plain WebSocket client (the ``websockets`` package) speaking the
Foxglove WebSocket protocol: serverInfo, advertise, subscribe, binary messageData frames."""
from __future__ import annotations

import asyncio
import json
import re
import socket
import struct
import time

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from ballcup_ros.common.params import ParameterError  # noqa: E402
from ballcup_ros.learning.loop import EpisodeLog  # noqa: E402
from ballcup_ros.robot.description import robot_description  # noqa: E402
from ballcup_ros.ros.live_view import TOPICS, LiveView, layout  # noqa: E402
from ballcup_ros.task.episode import DirectRobot, default_dmp, evaluate  # noqa: E402

#: the subprotocols a Foxglove client offers: foxglove-sdk 0.30 answers foxglove.sdk.v1, older
#: servers (and the ROS bridge) foxglove.websocket.v1
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
#: what a client may not do on the live view
FORBIDDEN = {"clientPublish", "parameters", "parametersSubscribe", "services", "connectionGraph", "assets"}


@pytest.fixture(scope="module")
def recorded():
    """One episode of the direct path (the shipped DMP) and its log, as the learner has them."""
    record = DirectRobot().run(default_dmp())
    result = evaluate(record, robot_description().cup)
    ep = EpisodeLog(index=0, params=None, reward=result.reward, success=result.success, t_c=result.t_c,
                    miss_distance=result.miss_distance, kind="explore", attempts=1, wall_time=0.2,
                    result=result)
    return ep, record


class Session:
    """A Foxglove WebSocket client: connected, serverInfo and advertise read, every channel
    subscribed; :meth:`collect` gathers ``{topic: [payload, ...]}``."""

    def __init__(self, ws):
        self.ws, self.info, self.channels, self.status = ws, None, {}, []
        self.by_sub = {}

    @classmethod
    async def open(cls, url: str, timeout: float = 10.0) -> "Session":
        ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout)
        self = cls(ws)
        deadline = time.monotonic() + timeout
        while self.info is None or len(self.channels) < len(TOPICS):
            msg = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
            self._control(msg)
        subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(self.channels.values())]
        self.by_sub = {i: c["topic"] for i, c in enumerate(self.channels.values())}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        return self

    def _control(self, msg) -> None:
        if isinstance(msg, bytes):
            return
        data = json.loads(msg)
        if data["op"] == "serverInfo":
            self.info = data
        elif data["op"] == "advertise":
            self.channels.update({c["topic"]: c for c in data["channels"]})
        elif data["op"] == "status":
            self.status.append(data)

    async def collect(self, until, timeout: float) -> dict:
        """Messages by topic until ``until(got)`` is true; fails after ``timeout`` s."""
        got: dict = {}
        deadline = time.monotonic() + timeout
        while not until(got):
            left = deadline - time.monotonic()
            if left <= 0:
                pytest.fail(f"timeout; got {({k: len(v) for k, v in got.items()})}")
            try:
                msg = await asyncio.wait_for(self.ws.recv(), left)
            except asyncio.TimeoutError:
                continue
            if isinstance(msg, bytes):
                opcode, sub, log_time = struct.unpack_from("<BIQ", msg)
                assert opcode == 1, opcode                      # messageData
                got.setdefault(self.by_sub[sub], []).append((log_time, msg[13:]))
            else:
                self._control(msg)
        return got

    async def close(self) -> None:
        await self.ws.close()


def _run(coro):
    return asyncio.run(coro)


def test_a_client_sees_the_channels_and_receives_scene_and_episode(recorded):
    ep, record = recorded
    warnings = []
    with LiveView(port=0, speed=20.0, run={"seed": 0}, warn=warnings.append, info=lambda m: None) as view:
        assert view.port > 0 and view.url == f"ws://127.0.0.1:{view.port}"
        assert not warnings                                        # localhost: no warning

        async def client():
            s = await Session.open(view.url)
            assert s.ws.subprotocol in SUBPROTOCOLS
            assert s.info["capabilities"] == []                    # subscribe only
            assert {t: c["schemaName"] for t, c in s.channels.items()} == TOPICS
            assert s.channels["/episode"]["encoding"] == "json"
            assert s.channels["/scene"]["encoding"] == "protobuf"
            await asyncio.sleep(0.2)                               # the subscription reaches the server
            view.episode(ep, record)
            got = await s.collect(lambda g: len(g.get("/joint_states", [])) >= 5 and "/episode" in g
                                  and len(g.get("/scene", [])) >= 3 and "/tf" in g, timeout=20)
            await s.close()
            return got
        got = _run(client())
    (log_time, payload), = got["/episode"]
    msg = json.loads(payload)
    assert msg["index"] == 0 and msg["kind"] == "explore" and msg["return"] == ep.reward
    assert msg["success"] == ep.success and msg["t_c"] == ep.t_c and msg["miss_distance"] == ep.miss_distance
    assert msg["returns"] == [ep.reward] and msg["run"] == {"seed": 0}
    assert msg["crossing_point"] == pytest.approx(list(ep.result.score.crossing.point))
    assert abs(log_time - time.time_ns()) < 60e9
    # protobuf bodies of the well-known schemas: the entity ids and frame names are in them
    scene = b"".join(p for _, p in got["/scene"])
    for entity in (b"ball_path", b"crossing", b"ball", b"cup", b"string", b"arm"):
        assert entity in scene, entity
    _, js = got["/joint_states"][0]
    assert all(name.encode() in js for name in robot_description().joint_names)
    _, tf = got["/tf"][0]
    assert b"cup_anchor" in tf and b"forearm_link" in tf and b"world" in tf


def test_a_client_may_not_publish(recorded):
    with LiveView(port=0, info=lambda m: None) as view:
        async def client():
            s = await Session.open(view.url)
            await s.ws.send(json.dumps({"op": "advertise", "channels": [
                {"id": 1, "topic": "/dmp/weights", "encoding": "json", "schemaName": "x"}]}))
            await s.ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": "a", "value": 1}]}))
            deadline = time.monotonic() + 3
            while len(s.status) < 2 and time.monotonic() < deadline:
                try:
                    s._control(await asyncio.wait_for(s.ws.recv(), 0.5))
                except asyncio.TimeoutError:
                    pass
            await s.close()
            return s
        s = _run(client())
    assert not FORBIDDEN & set(s.info["capabilities"])
    assert s.status and all(st["level"] == 2 for st in s.status), s.status      # errors


def test_a_late_client_gets_the_last_episode(recorded):
    ep, record = recorded
    with LiveView(port=0, speed=50.0, info=lambda m: None) as view:
        view.episode(ep, record)
        time.sleep(0.3)

        async def client():
            s = await Session.open(view.url)
            got = await s.collect(lambda g: "/episode" in g, timeout=10)
            await s.close()
            return got
        got = _run(client())
    assert json.loads(got["/episode"][0][1])["return"] == ep.reward


def test_a_port_in_use_is_a_parameter_error_naming_it():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(ParameterError) as err:
            LiveView(port=port, info=lambda m: None)
    assert err.value.name == "live_view.port" and str(port) in str(err.value)


def test_binding_beyond_localhost_warns_that_there_is_no_authentication():
    warnings = []
    with LiveView(host="0.0.0.0", port=0, warn=warnings.append, info=lambda m: None):
        pass
    (warning,) = warnings
    assert "no authentication" in warning


def test_the_shipped_foxglove_layout_is_the_live_views():
    path = __import__("pathlib").Path(__file__).resolve().parents[1] / "docs" / "foxglove_layout.json"
    shipped = json.loads(path.read_text())
    assert shipped == layout()
    text = path.read_text()
    assert all(f'"{topic}' in text for topic in ("/scene", "/episode", "/joint_states"))


@pytest.mark.ros
def test_the_learner_serves_its_episodes(spawn, tmp_path):
    """One episode of seed 3 with the live view on: a client receives it, and the return is the
    golden direct-path figure bit for bit (the view is off the control path; the golden run has
    no catch)."""
    golden = json.loads((__import__("pathlib").Path(__file__).parent / "golden" / "golden.json").read_text())
    out = tmp_path / "runs"
    child = spawn.exe("learner", "--ros-args", "-p", "episodes:=1", "-p", "evaluate_final:=false",
                      "-p", "seed:=3", "-p", "record:=false", "-p", "live_view:=true", "-p", "catch.mode:=none",
                      "-p", "live_view.port:=0", "-p", f"output_dir:={out}")
    port = int(child.wait_for(r"live view \(Foxglove WebSocket\) on ws://127\.0\.0\.1:(\d+)", 40).group(1))

    async def client():
        s = await Session.open(f"ws://127.0.0.1:{port}")
        got = await s.collect(lambda g: "/episode" in g, timeout=50)
        await s.close()
        return got
    got = _run(client())
    msg = json.loads(got["/episode"][0][1])
    assert msg["index"] == 0 and msg["kind"] == "explore" and msg["run"]["seed"] == 3
    assert child.wait(timeout=30) == 0, child.output()
    (history,) = out.glob("*/history.json")
    returns = json.loads(history.read_text())["returns"]
    assert returns == [msg["return"]] == golden["learn_power_30_seed3"]["returns"][:1]


@pytest.mark.ros
def test_the_replay_serves_the_episode_it_plays(spawn, tmp_path, recorded):
    """``replay -p live_view:=true``: a client receives the played episode's recorded return
    (0.5, written into the bag), its rim crossing as scored from the bag's poses, and the
    arm's joint states."""
    from _bags import write_episode_bag
    from ballcup_ros.task.episode import default_dmp
    ep, record = recorded
    dmp = default_dmp()
    bag = write_episode_bag(tmp_path / "one.mcap", record, dmp.weights, dmp)
    child = spawn.exe("replay", "--ros-args", "-p", f"bag:={bag}", "-p", "live_view:=true",
                      "-p", "live_view.port:=0", "-p", "start_delay:=2.0", "-p", "rate:=0.5")
    port = int(child.wait_for(r"live view \(Foxglove WebSocket\) on ws://127\.0\.0\.1:(\d+)", 40).group(1))

    async def client():
        s = await Session.open(f"ws://127.0.0.1:{port}")
        got = await s.collect(lambda g: "/episode" in g and len(g.get("/joint_states", [])) >= 5, timeout=40)
        await s.close()
        return got
    got = _run(client())
    msg = json.loads(got["/episode"][0][1])
    assert msg["return"] == 0.5 and msg["kind"] == "explore" and msg["run"]["bag"] == str(bag)
    expected = ep.result.score.crossing.point
    assert msg["crossing_point"] == pytest.approx(list(expected), abs=1e-6)
    assert child.wait(timeout=60) == 0, child.output()


@pytest.mark.ros
def test_the_replay_refuses_live_view_with_video(spawn, tmp_path, recorded):
    from _bags import write_episode_bag
    from ballcup_ros.task.episode import default_dmp
    ep, record = recorded
    dmp = default_dmp()
    bag = write_episode_bag(tmp_path / "one.mcap", record, dmp.weights, dmp)
    child = spawn.run([*spawn_argv_of("replay"), "--ros-args", "-p", f"bag:={bag}", "-p", "live_view:=true",
                       "-p", f"video:={tmp_path / 'v'}"], timeout=60)
    assert child.returncode == 2, child.output()
    assert "parameter 'live_view'" in child.stderr(), child.output()


@pytest.mark.ros
def test_the_learner_exits_2_on_a_port_in_use(spawn, tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        child = spawn.run([*spawn_argv_of(), "--ros-args", "-p", "live_view:=true",
                           "-p", f"live_view.port:={port}", "-p", f"output_dir:={tmp_path / 'runs'}"],
                          timeout=60)
    assert child.returncode == 2, child.output()
    assert re.search(rf"parameter 'live_view.port' = {port}", child.stderr()), child.output()


def spawn_argv_of(executable: str = "learner"):
    import sys
    return [sys.executable, "-m", "ballcup_ros", executable]


def test_the_live_view_speaks_foxglove_sdk_v1_and_refuses_a_client_offering_only_the_old_name():
    """What the README says of the protocol: ``foxglove.sdk.v1`` accepted, a client offering only
    ``foxglove.websocket.v1`` (older Lichtblick or Foxglove Studio) refused with HTTP 400."""
    with LiveView(port=0, speed=20.0, run={"seed": 0}, warn=lambda m: None, info=lambda m: None) as view:
        async def client():
            ws = await websockets.connect(view.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10)
            chosen = ws.subprotocol
            await ws.close()
            try:
                await websockets.connect(view.url, subprotocols=["foxglove.websocket.v1"], open_timeout=10)
            except websockets.exceptions.InvalidStatus as exc:
                return chosen, exc.response.status_code
            return chosen, None
        chosen, status = _run(client())
    assert chosen == "foxglove.sdk.v1" and status == 400
