"""A live view of a learning run in Foxglove, through Foxglove's own SDK (``foxglove-sdk``).

:class:`LiveView` serves a Foxglove WebSocket server (``foxglove.start_server``) on which,
after every episode, it

* publishes the episode's record on ``/episode`` (JSON, schema ``ballcup_ros.Episode``): index,
  kind, return, success, miss distance, t_c, the rim-crossing point, attempts, and the learning
  curve so far (the returns and catches of every learning episode);
* replays the episode's scene in the background at ``rate_hz`` (30 Hz) frames of its own time
  line, at ``speed`` times real time: ``/joint_states`` (``foxglove.JointStates``), ``/tf``
  (``foxglove.FrameTransforms``: ``world`` -> every link of the arm and ``cup_anchor``, by
  Pinocchio forward kinematics of the measured joints) and ``/scene`` (``foxglove.SceneUpdate``:
  the ball, the cup, the string, the arm as a line through its link origins; once per episode
  the ball's path and the rim-crossing point).

It is off the control path: :meth:`LiveView.episode` only copies the finished episode's
arrays and hands them to a worker thread, which does everything else (forward kinematics on
a model of its own, encoding, sending). Every episode's record goes out on ``/episode`` at
once; the replay shows one episode at a time to its end, then the newest one that finished
meanwhile (the learner, at about 2x real time over the simulated graph, finishes episodes
faster than a real-time replay: then about every second or third episode is replayed). A
client that subscribes late gets the last record and the replayed episode's path again. The
learner's results are the same with it on, bit for bit.

Clients may only subscribe: the server advertises no capability (no client publishing, no
services, no parameters, no connection graph). The Foxglove WebSocket protocol has no
authentication: bind to localhost (the default) unless the network is trusted.

``foxglove`` is imported only when a LiveView is made, so the package imports without it.
"""
from __future__ import annotations

import ipaddress
import json
import sys
import threading
import time
from typing import Callable, Optional

import numpy as np

from ballcup_ros.common.params import Param, ParameterError, in_range

__all__ = ["LiveView", "from_parameters", "layout", "EPISODE_SCHEMA", "TOPICS", "PARAMETERS"]

#: the live view's parameters, part of the learner's and the replay's schemas (their defaults
#: in config/learner.yaml and config/replay.yaml)
PARAMETERS = [
    Param("live_view", bool, "serve the episodes to Foxglove (foxglove-sdk WebSocket server, see "
          "ballcup_ros.ros.live_view)"),
    Param("live_view.port", int, "TCP port of the live view, 0 = a free one (logged)", in_range(0, 65535)),
    Param("live_view.host", str, "address the live view binds to (beyond localhost: no authentication)"),
]

#: the topics a LiveView serves, and their schema names
TOPICS = {"/episode": "ballcup_ros.Episode", "/scene": "foxglove.SceneUpdate",
          "/tf": "foxglove.FrameTransforms", "/joint_states": "foxglove.JointStates"}

_NUM = {"type": ["number", "null"]}
#: JSON schema of the ``/episode`` messages
EPISODE_SCHEMA = {
    "title": "ballcup_ros.Episode",
    "type": "object",
    "properties": {
        "index": {"type": "integer", "description": "0-based learning episode (-1: an evaluation)"},
        "kind": {"type": "string", "description": "explore (fed to the optimizer) or evaluate"},
        "return": {"type": "number", "description": "rim reward at the first downward crossing"},
        "success": {"type": "boolean", "description": "ball in the cup throughout the last 0.5 s"},
        "miss_distance": dict(_NUM, description="m, in-plane ball to rim centre at t_c"),
        "t_c": dict(_NUM, description="s, first downward rim crossing"),
        "crossing_point": {"type": ["array", "null"], "items": {"type": "number"},
                           "description": "m, world: the ball centre at t_c"},
        "rejected": {"type": ["string", "null"]},
        "attempts": {"type": "integer"},
        "wall_time": {"type": "number", "description": "s spent on the episode"},
        "duration": dict(_NUM, description="s of the episode's record"),
        "returns": {"type": "array", "items": {"type": "number"},
                    "description": "learning curve: the return of every learning episode so far"},
        "successes": {"type": "array", "items": {"type": "boolean"}},
        "best_return": _NUM,
        "first_catch": {"type": ["integer", "null"], "description": "0-based index of the first catch"},
        "run": {"type": "object"},
    },
}

_LOCALHOST = {"localhost", "ip6-localhost"}


def _is_loopback(host: str) -> bool:
    if host.lower() in _LOCALHOST:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _quat_z_to(axis: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the shortest rotation taking +z onto the unit vector ``axis``."""
    a = np.asarray(axis, dtype=float)
    a = a / (np.linalg.norm(a) or 1.0)
    c = float(a[2])
    if c < -1.0 + 1e-9:
        return 1.0, 0.0, 0.0, 0.0
    v = np.cross([0.0, 0.0, 1.0], a)
    s = np.sqrt(2.0 * (1.0 + c))
    return float(v[0] / s), float(v[1] / s), float(v[2] / s), float(s / 2.0)


def _quat_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        return ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
    q = [0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    w = (m[k, j] - m[j, k]) / s
    return float(q[0]), float(q[1]), float(q[2]), float(w)


def _float_or_none(x) -> Optional[float]:
    return None if x is None else float(x)


class _Episode:
    """What the worker needs of one finished episode: copies, never the learner's objects."""

    def __init__(self, summary: dict, record, crossing_point):
        self.summary = summary
        self.crossing = None if crossing_point is None else np.array(crossing_point, dtype=float)
        if record is None or len(record) == 0:
            self.t = None
            return
        self.t = np.array(record.t, dtype=float)
        self.q, self.qd = np.array(record.q, dtype=float), np.array(record.qd, dtype=float)
        self.effort = np.array(record.effort, dtype=float)
        self.ball, self.cup = np.array(record.ball_pos, dtype=float), np.array(record.cup_pos, dtype=float)
        self.axis = np.array(record.cup_axis, dtype=float)


class LiveView:
    """A Foxglove WebSocket server showing the learning run (see the module docstring).

    Parameters
    ----------
    host : str
        Address to bind to; anything but localhost logs a warning (the protocol has no
        authentication).
    port : int
        TCP port, 0 = a free one (:attr:`port` tells which).
    robot : RobotDescription, optional
        The arm (joint names, link frames by forward kinematics) and its cup; default the
        shipped one.
    ball_radius : float
        m, the ball drawn in the scene.
    rate_hz : float
        Frames per second of the background replay of each episode (joint states, transforms,
        scene).
    speed : float
        Episode time per wall-clock time of the replay (1 = real time).
    run : dict, optional
        Facts of the run added to every ``/episode`` message (seed, algorithm, ...).
    returns, successes : sequence, optional
        The learning curve before the first episode (a resumed run).
    info, warn : callable, optional
        Where the start-up line (the URL) and warnings go; default stderr.
    name : str
        The server's name, as the Foxglove app shows it.

    Raises
    ------
    ParameterError
        ``live_view.port`` when the port is in use, ``live_view.host`` when the address
        cannot be bound, ``live_view`` when ``foxglove-sdk`` is not installed.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, *, robot=None, ball_radius: float = 0.02,
                 rate_hz: float = 30.0, speed: float = 1.0, run: Optional[dict] = None,
                 returns=(), successes=(), info: Optional[Callable[[str], None]] = None,
                 warn: Optional[Callable[[str], None]] = None, name: str = "ballcup_ros learner"):
        if not rate_hz > 0 or not speed > 0:
            raise ValueError(f"rate_hz and speed must be > 0, got {rate_hz!r}, {speed!r}")
        self.info = info or (lambda m: print(f"[live_view] {m}", file=sys.stderr, flush=True))
        self.warn = warn or (lambda m: print(f"[live_view] warning: {m}", file=sys.stderr, flush=True))
        self.host, self.rate_hz, self.speed = str(host), float(rate_hz), float(speed)
        self.ball_radius = float(ball_radius)
        self.run_info = dict(run or {})
        self.returns = [float(r) for r in returns]
        self.successes = [bool(s) for s in successes]
        self.failures = 0
        try:
            import foxglove
            from foxglove import channels, messages
        except ImportError as exc:
            raise ParameterError("live_view", True, "false, or the foxglove-sdk package installed "
                                 f"(pip install foxglove-sdk; {exc})") from None
        self._fg, self._m = foxglove, messages
        self._model_setup(robot)
        self._context = foxglove.Context()
        self._cond = threading.Condition()
        self._pending: list[_Episode] = []              # records to publish
        self._next_replay: Optional[_Episode] = None   # the newest episode not yet replayed
        self._latest: Optional[_Episode] = None        # the last record published
        self._shown: Optional[_Episode] = None         # the episode replayed last
        self._resend = False
        self._stopping = False
        self._idle = threading.Event()                 # nothing to publish, no episode replaying
        self._idle.set()
        listener = self._listener()
        try:
            self.server = foxglove.start_server(
                name=str(name), host=self.host, port=int(port), capabilities=[],
                server_listener=listener, context=self._context)
        except RuntimeError as exc:   # FoxgloveError: Failed to bind port: ...
            text = str(exc)
            if "in use" in text.lower() or "os error 98" in text:
                raise ParameterError("live_view.port", int(port),
                                     f"a free TCP port on {self.host} (port {port} is in use: {text})") from None
            raise ParameterError("live_view.host", self.host,
                                 f"an address of this machine to bind to ({text})") from None
        self.port = int(self.server.port)
        self._episode_ch = foxglove.Channel(
            "/episode", schema=foxglove.Schema(name=EPISODE_SCHEMA["title"], encoding="jsonschema",
                                               data=json.dumps(EPISODE_SCHEMA).encode()),
            message_encoding="json", context=self._context)
        self._scene_ch = channels.SceneUpdateChannel("/scene", context=self._context)
        self._tf_ch = channels.FrameTransformsChannel("/tf", context=self._context)
        self._js_ch = channels.JointStatesChannel("/joint_states", context=self._context)
        shown = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"ws://{shown}:{self.port}"
        self.info(f"live view (Foxglove WebSocket) on {self.url}")
        if not _is_loopback(self.host):
            self.warn(f"live view bound to {self.host}: the Foxglove WebSocket protocol has no "
                      "authentication, anyone who can reach this port sees the run")
        self._thread = threading.Thread(target=self._work, name="live_view", daemon=True)
        self._thread.start()

    # -- set-up ----------------------------------------------------------------------------
    def _model_setup(self, robot) -> None:
        import pinocchio as pin

        from ballcup_ros.robot.dynamics import InverseDynamics
        dyn = InverseDynamics(robot)
        self._pin = pin
        self.joint_names = list(dyn.robot.joint_names)
        self.cup = dyn.robot.cup
        self._model = pin.Model(dyn.model)         # a copy of its own: nothing shared with control
        self._data = self._model.createData()
        self._frames = [(f.name, i) for i, f in enumerate(self._model.frames)
                        if (f.type == pin.FrameType.BODY and f.name != "world") or f.name == "cup_anchor"]

    def _listener(self):
        from foxglove.websocket import ServerListener
        view = self

        class _Listener(ServerListener):
            def on_subscribe(self, client, channel) -> None:       # a late client: send the latest again
                if channel.topic in ("/episode", "/scene"):
                    with view._cond:
                        view._resend = True
                        view._cond.notify_all()
        return _Listener()

    # -- the learner's side ----------------------------------------------------------------
    def episode(self, ep, record) -> None:
        """Show one finished episode: copies what it needs and returns at once.

        Parameters
        ----------
        ep : EpisodeLog
            The learning loop's log of the episode (``index``, ``kind``, ``reward``, ``success``,
            ``miss_distance``, ``t_c``, ``result.score.crossing``).
        record : EpisodeRecord or None
            Its record (None for a rejected movement: only ``/episode`` is published).
        """
        try:
            item = self._snapshot(ep, record)
        except Exception as exc:  # noqa: BLE001 - the view never stops the learner
            self._failed(exc)
            return
        with self._cond:
            self._pending.append(item)
            if item.t is not None:
                self._next_replay = item
            self._idle.clear()
            self._cond.notify_all()

    def wait_idle(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until every episode handed over is published and the last
        one's replay has ended (the replay's end of playback); True when it has."""
        return self._idle.wait(timeout)

    def _snapshot(self, ep, record) -> _Episode:
        score = getattr(getattr(ep, "result", None), "score", None)
        crossing = getattr(score, "crossing", None)
        point = getattr(crossing, "point", None)
        if ep.kind == "explore":
            self.returns.append(float(ep.reward))
            self.successes.append(bool(ep.success))
        first = next((i for i, s in enumerate(self.successes) if s), None)
        summary = {
            "index": int(ep.index), "kind": str(ep.kind), "return": float(ep.reward),
            "success": bool(ep.success), "miss_distance": _float_or_none(ep.miss_distance),
            "t_c": _float_or_none(ep.t_c),
            "crossing_point": None if point is None else [float(v) for v in point],
            "rejected": ep.rejected, "attempts": int(ep.attempts), "wall_time": float(ep.wall_time),
            "duration": None if record is None or len(record) == 0 else float(record.t[-1] - record.t[0]),
            "returns": list(self.returns), "successes": list(self.successes),
            "best_return": max(self.returns) if self.returns else None, "first_catch": first,
            "run": self.run_info,
        }
        return _Episode(summary, record, point)

    def close(self) -> None:
        """Stop the replay and the server (idempotent)."""
        with self._cond:
            if self._stopping:
                return
            self._stopping = True
            self._cond.notify_all()
        self._thread.join(timeout=5.0)
        try:
            self.server.stop()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _failed(self, exc: BaseException) -> None:
        self.failures += 1
        if self.failures == 1:
            self.warn(f"live view: {type(exc).__name__}: {exc} (the run goes on; further errors not shown)")

    # -- the worker ------------------------------------------------------------------------
    def _work(self) -> None:
        """Publish each episode's record at once; replay one episode at a time to its end, then
        the newest that arrived meanwhile (the ones in between are only on ``/episode``)."""
        period = 1.0 / self.rate_hz
        playing, k, next_at = None, 0, 0.0
        while True:
            with self._cond:
                while not (self._stopping or self._pending or self._resend
                           or (playing is None and self._next_replay is not None)
                           or (playing is not None and time.monotonic() >= next_at)):
                    self._cond.wait(None if playing is None else max(0.0, next_at - time.monotonic()))
                if self._stopping:
                    return
                records, self._pending = self._pending, []
                resend, self._resend = self._resend, False
                start = None
                if playing is None and self._next_replay is not None:
                    start, self._next_replay = self._next_replay, None
            try:
                for item in records:
                    self._episode_ch.log(item.summary, log_time=time.time_ns())
                    self._latest = item
                if resend and self._latest is not None:
                    self._episode_ch.log(self._latest.summary, log_time=time.time_ns())
                    if self._shown is not None:
                        self._publish_static(self._shown)
                if start is not None:
                    self._shown = start
                    self._publish_static(start)
                    playing, k, next_at = start, 0, time.monotonic()
                if playing is not None and time.monotonic() >= next_at:
                    done = self._publish_frame(playing, k)
                    k += 1
                    next_at += period
                    if done:
                        playing = None
            except Exception as exc:  # noqa: BLE001
                self._failed(exc)
                playing = None
            with self._cond:
                if playing is None and not self._pending and self._next_replay is None:
                    self._idle.set()

    def _now(self):
        ns = time.time_ns()
        return ns, self._m.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _publish_static(self, item: _Episode) -> None:
        """The replayed episode's ball path and rim-crossing point (``/scene``)."""
        ns, stamp = self._now()
        m = self._m
        step = max(1, len(item.t) // 400)
        path = m.SceneEntity(
            timestamp=stamp, frame_id="world", id="ball_path",
            metadata=[m.KeyValuePair(key="episode", value=str(item.summary["index"]))],
            lines=[m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=0.004,
                                   points=[m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                                           for p in item.ball[::step]],
                                   color=m.Color(r=0.3, g=0.6, b=1.0, a=0.7))])
        entities, deletions = [path], []
        if item.crossing is not None:
            c = item.crossing
            s = item.summary
            label = ", ".join(part for part in (
                None if s["t_c"] is None else f"t_c {s['t_c']:.3f} s",
                None if s["miss_distance"] is None else f"miss {100 * s['miss_distance']:.1f} cm",
                f"return {s['return']:.3f}") if part)
            pose = m.Pose(position=m.Vector3(x=float(c[0]), y=float(c[1]), z=float(c[2])),
                          orientation=m.Quaternion(w=1.0))
            entities.append(m.SceneEntity(
                timestamp=stamp, frame_id="world", id="crossing",
                spheres=[m.SpherePrimitive(pose=pose, size=m.Vector3(x=0.015, y=0.015, z=0.015),
                                           color=m.Color(r=1.0, g=0.1, b=0.1, a=1.0))],
                texts=[m.TextPrimitive(pose=pose, billboard=True, font_size=14.0, scale_invariant=True,
                                       color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0), text=label)]))
        else:
            deletions.append(m.SceneEntityDeletion(timestamp=stamp, id="crossing"))
        self._scene_ch.log(m.SceneUpdate(deletions=deletions, entities=entities), log_time=ns)

    def _publish_frame(self, item: _Episode, k: int) -> bool:
        """Frame ``k`` of the replay (joint states, transforms, scene); True after the last."""
        t_want = item.t[0] + k * self.speed / self.rate_hz
        i = min(int(np.searchsorted(item.t, t_want)), len(item.t) - 1)
        m, pin = self._m, self._pin
        ns, stamp = self._now()
        self._js_ch.log(m.JointStates(timestamp=stamp, joints=[
            m.JointState(name=name, position=float(item.q[i, j]), velocity=float(item.qd[i, j]),
                         effort=float(item.effort[i, j])) for j, name in enumerate(self.joint_names)]),
            log_time=ns)
        pin.framesForwardKinematics(self._model, self._data, item.q[i])
        transforms, origins = [], []
        for name, fid in self._frames:
            oMf = self._data.oMf[fid]
            p = oMf.translation
            x, y, z, w = _quat_from_matrix(oMf.rotation)
            transforms.append(m.FrameTransform(
                timestamp=stamp, parent_frame_id="world", child_frame_id=name,
                translation=m.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                rotation=m.Quaternion(x=x, y=y, z=z, w=w)))
            origins.append(m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])))
        self._tf_ch.log(m.FrameTransforms(transforms=transforms), log_time=ns)
        ball, rim, axis = item.ball[i], item.cup[i], item.axis[i]
        axis = axis / (np.linalg.norm(axis) or 1.0)
        centre = rim - axis * (self.cup.height / 2.0)
        anchor = rim - axis * self.cup.height
        qx, qy, qz, qw = _quat_z_to(axis)
        d = 2.0 * self.ball_radius
        od = 2.0 * self.cup.outer_radius
        self._scene_ch.log(m.SceneUpdate(entities=[
            m.SceneEntity(timestamp=stamp, frame_id="world", id="ball", spheres=[m.SpherePrimitive(
                pose=m.Pose(position=m.Vector3(x=float(ball[0]), y=float(ball[1]), z=float(ball[2])),
                            orientation=m.Quaternion(w=1.0)),
                size=m.Vector3(x=d, y=d, z=d), color=m.Color(r=1.0, g=0.55, b=0.0, a=1.0))]),
            m.SceneEntity(timestamp=stamp, frame_id="world", id="cup", cylinders=[m.CylinderPrimitive(
                pose=m.Pose(position=m.Vector3(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
                            orientation=m.Quaternion(x=qx, y=qy, z=qz, w=qw)),
                size=m.Vector3(x=od, y=od, z=float(self.cup.height)), bottom_scale=1.0, top_scale=1.0,
                color=m.Color(r=0.8, g=0.8, b=0.85, a=0.6))]),
            m.SceneEntity(timestamp=stamp, frame_id="world", id="string", lines=[m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineStrip, thickness=0.002,
                points=[m.Point3(x=float(anchor[0]), y=float(anchor[1]), z=float(anchor[2])),
                        m.Point3(x=float(ball[0]), y=float(ball[1]), z=float(ball[2]))],
                color=m.Color(r=0.9, g=0.9, b=0.6, a=1.0))]),
            m.SceneEntity(timestamp=stamp, frame_id="world", id="arm", lines=[m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineStrip, thickness=0.03, points=origins,
                color=m.Color(r=0.4, g=0.4, b=0.45, a=1.0))]),
        ]), log_time=ns)
        return i >= len(item.t) - 1


def from_parameters(params: dict, *, robot=None, run: Optional[dict] = None, returns=(), successes=(),
                    info=None, warn=None, speed: float = 1.0,
                    name: str = "ballcup_ros learner") -> Optional[LiveView]:
    """The learner's (or the replay's) live view from its validated parameters (``live_view``,
    ``live_view.port``, ``live_view.host``), or None when ``live_view`` is false. The ball's radius
    is the shipped sim's (``config/sim.yaml``), the embedded sim's. Raises ParameterError (see
    :class:`LiveView`)."""
    if not params.get("live_view"):
        return None
    from ballcup_ros.common.params import load_defaults
    radius = float(load_defaults("sim").get("ball.radius", 0.02))
    return LiveView(params["live_view.host"], params["live_view.port"], robot=robot, ball_radius=radius,
                    run=run, returns=returns, successes=successes, info=info, warn=warn, speed=speed,
                    name=name)


def layout(joint_names=None) -> dict:
    """The Foxglove layout of the live view (``docs/foxglove_layout.json``), built with the
    SDK's own layout types (``foxglove.layouts``): a 3D panel (``/scene``, ``/tf``, fixed frame
    ``world``), the learning curve (``/episode.returns`` against the episode index), return and
    miss distance per episode, the joint positions (``/joint_states``) and the last ``/episode``.

    Parameters
    ----------
    joint_names : sequence of str, optional
        The joints to plot; default the shipped arm's.
    """
    import foxglove.layouts as fl

    if joint_names is None:
        from ballcup_ros.robot.description import robot_description
        joint_names = robot_description().joint_names
    three_d = fl.ThreeDeePanel(title="scene", config=fl.ThreeDeeConfig(
        fixed_frame="world", follow_tf="world", follow_mode="follow-none",
        camera_state=fl.ThreeDeeCameraState(distance=2.5, perspective=True, phi=70.0, theta_offset=-90.0,
                                            target=(0.6, 0.0, 1.0), fovy=45.0, near=0.01),
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id="world", size=4.0, divisions=20.0)},
        topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    curve = fl.PlotPanel(title="learning curve (return per learning episode)", config=fl.PlotConfig(
        x_axis_val="index", paths=[fl.PlotSeries(value="/episode.returns[:]", label="return")]))
    per_episode = fl.PlotPanel(title="last episodes", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value="/episode.return", label="return", timestamp_method="receiveTime"),
        fl.PlotSeries(value="/episode.miss_distance", label="miss distance (m)",
                      timestamp_method="receiveTime")]))
    joints = fl.PlotPanel(title="joint positions (replay)", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"/joint_states.joints[{i}].position", label=name, timestamp_method="receiveTime")
        for i, name in enumerate(joint_names)]))
    record = fl.RawMessagesPanel(title="episode record", config=fl.RawMessagesConfig(topic_path="/episode"))
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=curve), fl.SplitItem(proportion=1, content=per_episode),
        fl.SplitItem(proportion=1, content=joints), fl.SplitItem(proportion=1, content=record)])
    content = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=side)])
    return json.loads(fl.Layout(content=content).to_json())
