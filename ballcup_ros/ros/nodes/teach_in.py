"""``teach_in`` - kinesthetic teach-in: the arm in gravity compensation, the operator moves it,
the motion is recorded to an MCAP demonstration bag.

Subscribes (recorded as they arrive, CDR bytes as received; QoS stream)
  /joint_states               sensor_msgs/JointState        required: without it nothing is written
  /ball/pose                  geometry_msgs/PoseStamped     recorded when present (motion capture)
  /cup/pose                   geometry_msgs/PoseStamped     recorded when present
Services used
  /<torque_node>/set_parameters  rcl_interfaces/srv/SetParameters  ``mode`` := gravity_comp at the
                              start, := restore_mode at the end (also after Ctrl-C or an error)
  /sim/reset                  std_srvs/Trigger              optional: called whenever no /joint_states
                              have come for 0.5 s, before or during the recording (then every 2 s
                              until they do): a lockstep sim waits for a command before it publishes,
                              and stalls if a command is lost while discovery is still under way
Parameters (``--ros-args -p name:=value``)
  output        str    the bag to write (default ``demonstration.mcap``); written as
                       ``<output>.partial`` and renamed when complete
  duration      float  s of recording (node clock); 0 (default) = on the console: Enter to
                       start, Enter to stop
  topics        str[]  default [/joint_states, /ball/pose, /cup/pose]
  torque_node   str    node whose ``mode`` is switched (default ``torque``); "" = do not switch
                       (the arm is back-drivable by other means)
  restore_mode  str    mode set again at the end (default ``computed``)
  timeout       float  s to wait for /joint_states and for the parameter service (default 10)

The bag: profile ros2, zstd chunks, a ``"bag"`` metadata record (tool, parameters, joint
names) and a ``"teach_in"`` record at the end (message counts, start and stop stamps, and the
torque node's health of the recording: ``health``, JSON).

Health: at the end the recording's joint-state stamps are announced on /dmp/done (kind
``teach_in``) and the torque node's /torque/health of them is awaited (where a torque node
publishes it). A recording whose gravity compensation ran late or on stale states on more than
5 % of its ticks (realtime; ballcup_ros.ros.logic.tick_health) is a tracking fault: nothing
written, exit 1, the reason named.
Read it with ``ros2 run ballcup_ros fit --ros-args -p bag:=<output>``.

Exit status: 0 recorded; 1 no /joint_states, no parameter service, mode refused; 2 bad
parameters. On failure no bag is left behind.

usage: ros2 run ballcup_ros teach_in [--ros-args -p output:=demo.mcap -p duration:=5.0]
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping

import rclpy
from rcl_interfaces.msg import Parameter, ParameterDescriptor, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ballcup_ros.common.params import Param, ParameterError, in_range, non_negative, validate
from ballcup_ros.io.bag import BagWriter
from ballcup_ros.robot.description import robot_description
from ballcup_ros.ros.dds import apply_dds_defaults
from ballcup_ros.ros.interfaces import DMP_DONE, JOINT_STATES, TORQUE_HEALTH, message_class, motion_done
from ballcup_ros.ros.logic.tick_health import is_tracking_fault
from ballcup_ros.ros.nodes._ros import _wants_help, qos, stamp_to_ns, stray_arguments
from ballcup_ros.ros.recording import TopicRecorder

DEFAULT_TOPICS = ["/joint_states", "/ball/pose", "/cup/pose"]
#: share of late or stale ticks of a realtime recording beyond which it is a tracking fault
MAX_LATE_SHARE = 0.05
#: the recording's motion id on /dmp/done (no dmp node counts this far)
TEACH_IN_MOTION_ID = (1 << 41) + os.getpid()
#: message types of the topics recorded by default
KNOWN_TYPES = {"/joint_states": "sensor_msgs/msg/JointState",
               "/ball/pose": "geometry_msgs/msg/PoseStamped",
               "/cup/pose": "geometry_msgs/msg/PoseStamped"}

SCHEMA = [
    Param("output", str, "path of the MCAP bag to write"),
    Param("duration", float, "s of recording; 0 = start and stop on the console", non_negative),
    Param("topics", "str[]", "topics to record"),
    Param("torque_node", str, "node whose mode is switched to gravity_comp, '' = none"),
    Param("restore_mode", str, "mode set at the end", lambda v: None if v in ("computed", "gravity_comp")
          else "computed or gravity_comp"),
    Param("timeout", float, "s", in_range(0.1, 600.0)),
]
DEFAULTS = {"output": "demonstration.mcap", "duration": 0.0, "topics": DEFAULT_TOPICS,
            "torque_node": "torque", "restore_mode": "computed", "timeout": 10.0}


class TeachInError(RuntimeError):
    """The teach-in cannot go on (no joint states, no parameter service, mode refused)."""
class BagRecorder(TopicRecorder):
    """Records topics of a node's graph into an MCAP bag file, as CDR bytes: the project's
    :class:`~ballcup_ros.ros.recording.TopicRecorder` with a bag file of its own, opened by
    :meth:`start` under a temporary name and renamed when :meth:`stop` keeps it.

    Used by ``teach_in`` and by ``make_demo`` (which streams a synthetic demonstration
    through the same recorder), so both write the same bag.

    Parameters
    ----------
    node : rclpy.node.Node
        Node that owns the subscriptions.
    topics : iterable of str
        Topics to record; types from :data:`KNOWN_TYPES` or ``types``.
    types : mapping, optional
        ``{topic: "pkg/msg/Type"}`` for topics not in :data:`KNOWN_TYPES`.
    stamp_log_time : callable, optional
        ``() -> int`` ns used as each message's log time (default: the node's clock).
    """

    def __init__(self, node, topics: Iterable[str] = DEFAULT_TOPICS,
                 types: Mapping[str, str] | None = None,
                 stamp_log_time: Callable[[], int] | None = None):
        known = dict(KNOWN_TYPES, **dict(types or {}))
        topics = list(topics)
        for topic in topics:
            if topic not in known:
                raise ParameterError("topics", topics,
                                     f"topics of known types ({', '.join(sorted(known))}), "
                                     f"{topic!r} is not one")
        # the demonstration as the robot published it: a non-finite sample is the fit's to name
        super().__init__(node, {topic: known[topic] for topic in topics},
                         stamp_log_time or (lambda: node.get_clock().now().nanoseconds),
                         screen_nonfinite=False)
        self._path: Path | None = None
        self._final: Path | None = None

    @property
    def recording(self) -> bool:
        return self.writer is not None

    def start(self, path, metadata: Mapping[str, str]) -> None:
        """Open ``<path>.partial`` and record from now on."""
        self._final = Path(path)
        self._path = self._final.with_name(self._final.name + ".partial")
        if self._final.parent and not self._final.parent.exists():
            raise TeachInError(f"output directory {self._final.parent} does not exist")
        for topic in self.counts:
            self.counts[topic] = 0
        self.writer = BagWriter(self._path, compression="zstd", metadata=dict(metadata))

    def stop(self, metadata: Mapping[str, str] | None = None, *, keep: bool = True,
             records: Mapping[str, Mapping[str, str]] | None = None) -> Path | None:
        """Stop recording; with ``keep`` close the bag and rename it to its final name
        (after writing ``records`` ``{name: {key: value}}`` and ``metadata`` as a
        ``"teach_in"`` record), else delete it."""
        with self._lock:
            writer, self.writer = self.writer, None
        if writer is None:
            return None
        try:
            if keep:
                for name, values in (records or {}).items():
                    writer.write_metadata(name, dict(values))
                if metadata:
                    writer.write_metadata("teach_in", dict(metadata))
                writer.close()
                os.replace(self._path, self._final)
                return self._final
            writer.close()
        except BaseException:
            keep = False
            raise
        finally:
            if not keep:            # the writer's bag folder (metadata.yaml + its .mcap), or a file
                if self._path.is_dir():
                    shutil.rmtree(self._path, ignore_errors=True)
                else:
                    self._path.unlink(missing_ok=True)
        return None


def set_mode(node, executor, torque_node: str, mode: str, timeout: float) -> None:
    """Set ``mode`` of ``torque_node`` through its ``set_parameters`` service; TeachInError
    if the service is absent or the node refuses."""
    name = f"/{torque_node.strip('/')}/set_parameters"
    client = node.create_client(SetParameters, name)
    try:
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise TeachInError(f"no service {name} after {timeout:.1f} s: is the "
                                   f"'{torque_node}' node running? (torque_node:='' skips the switch)")
            executor.spin_once(timeout_sec=0.05)
        req = SetParameters.Request()
        req.parameters = [Parameter(name="mode", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=mode))]
        future = client.call_async(req)
        while not future.done():
            if time.monotonic() > deadline:
                raise TeachInError(f"{name} did not answer within {timeout:.1f} s")
            executor.spin_once(timeout_sec=0.05)
        result = future.result().results[0]
        if not result.successful:
            raise TeachInError(f"{torque_node} refused mode={mode}: {result.reason}")
    finally:
        node.destroy_client(client)


class LockstepKick:
    """A lockstep sim publishes only after a reset or a step, and stalls if one command is
    lost (its subscription not yet matched to the torque node's publisher). Whenever no
    /joint_states have come for ``quiet`` s, call /sim/reset (where it exists), and again
    every ``every`` s while they stay away: it publishes the state, and in gravity_comp the
    torque node answers every state, so the sim runs. Without /sim/reset (a real arm) it
    does nothing."""

    def __init__(self, node, quiet: float = 0.5, every: float = 2.0):
        self.client = node.create_client(Trigger, "/sim/reset")
        self.node = node
        self.quiet, self.every = quiet, every
        self._last_state = time.monotonic()
        self._last_call = None
        self.calls = 0

    def saw_state(self) -> None:
        self._last_state = time.monotonic()

    def __call__(self) -> None:
        now = time.monotonic()
        if now - self._last_state < self.quiet:
            return
        if self._last_call is not None and now - self._last_call < self.every:
            return
        if self.client.service_is_ready():
            self.client.call_async(Trigger.Request())
            self._last_call = now
            self.calls += 1

    def close(self) -> None:
        self.node.destroy_client(self.client)


def _read_parameters(node) -> dict:

    values = {}
    for p in SCHEMA:
        desc = ParameterDescriptor(description=p.description, dynamic_typing=True)
        values[p.name] = node.declare_parameter(p.name, DEFAULTS[p.name], desc).value
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    known = {p.name for p in SCHEMA} | {"use_sim_time"}
    for name in overrides:
        if name not in known:
            raise ParameterError(name, overrides[name].value,
                                 "a parameter of teach_in: " + ", ".join(sorted(known - {"use_sim_time"})))
    out = validate(SCHEMA, values)
    if not out["output"]:
        raise ParameterError("output", out["output"], "a file path")
    return out


class _Console:
    """Enter presses read by a background thread, so the executor keeps spinning."""

    def __init__(self):
        self.presses = 0
        self.closed = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for _line in sys.stdin:
            self.presses += 1
        self.closed = True


def _wait_for_states(executor, got: dict, timeout: float, stop, kick) -> None:
    """Spin until the first /joint_states (kicking a lockstep sim); TeachInError after timeout."""
    deadline = time.monotonic() + timeout
    while got["js"] == 0:
        if time.monotonic() > deadline:
            raise TeachInError(f"no /joint_states within {timeout:.1f} s: is the robot (or the "
                               "sim node) running on this ROS domain?")
        if stop():
            raise KeyboardInterrupt
        kick()
        executor.spin_once(timeout_sec=0.05)


def _wait_for_start(executor, stop, out, kick):
    """With a console: wait for the first Enter and return the console; None without one."""
    console = _Console()
    print("[teach_in] press Enter to START recording (Ctrl-C to abort)", file=out, flush=True)
    while console.presses < 1:
        if console.closed:
            raise TeachInError("the console closed before the start (use -p duration:=S "
                               "for unattended recording)")
        if stop():
            raise KeyboardInterrupt
        kick()
        executor.spin_once(timeout_sec=0.05)
    return console


def _record_until_done(node, executor, console, duration: float, stop, kick) -> None:
    """Spin while recording: until the second Enter (console) or for ``duration`` s."""
    t0 = node.get_clock().now().nanoseconds
    while True:
        if stop():
            raise KeyboardInterrupt
        kick()
        executor.spin_once(timeout_sec=0.02)
        if console is not None:
            if console.presses >= 2 or console.closed:
                return
        elif node.get_clock().now().nanoseconds - t0 >= duration * 1e9:
            return


class RecordingHealth:
    """The torque node's /torque/health of the recording: its joint-state stamps announced on
    /dmp/done at the end (the endpoints made at the start, so they have matched by then)."""

    def __init__(self, node):
        self.node, self.reports = node, []
        node.create_subscription(String, TORQUE_HEALTH, self._keep, qos("state"))
        self.pub = node.create_publisher(String, DMP_DONE, qos("state"))

    def _keep(self, msg):
        try:
            h = json.loads(msg.data)
        except ValueError:
            return
        if isinstance(h, dict) and h.get("motion_id") == TEACH_IN_MOTION_ID:
            self.reports.append(h)

    def __call__(self, executor, got: dict, timeout: float = 2.0):
        """The health of the recording's first to last joint state (raw CDR in ``got``), or None
        (no torque node reports it)."""
        if "first" not in got or not self.node.count_publishers(self.node.resolve_topic_name(TORQUE_HEALTH)):
            return None
        cls = message_class(KNOWN_TYPES[JOINT_STATES])
        first, last = (deserialize_message(got[k], cls).header.stamp for k in ("first", "last"))
        self.pub.publish(String(data=motion_done("teach_in", TEACH_IN_MOTION_ID, stamp_to_ns(first), stamp_to_ns(last))))
        deadline = time.monotonic() + timeout
        while not self.reports and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        return self.reports[0] if self.reports else None


def record(node, executor, params: dict, stop: Callable[[], bool],
           out=sys.stdout) -> Path:
    """The teach-in proper on an existing node and executor; returns the bag's path.

    Raises TeachInError (nothing written) when it cannot record.
    """
    recorder = BagRecorder(node, params["topics"])
    got = {"js": 0}
    if JOINT_STATES not in recorder.types:
        raise ParameterError("topics", params["topics"], "a list that includes /joint_states")

    kick = LockstepKick(node)
    recording_health = RecordingHealth(node)

    def count_js(data):
        got["js"] += 1
        kick.saw_state()
        if recorder.recording:       # the recording's first and last joint states, for its health
            got.setdefault("first", data)
            got["last"] = data
    node.create_subscription(message_class(KNOWN_TYPES[JOINT_STATES]), JOINT_STATES, count_js,
                             qos("stream"), raw=True)
    torque, timeout = params["torque_node"], params["timeout"]
    switched, path = False, None
    try:
        if torque:
            set_mode(node, executor, torque, "gravity_comp", timeout)
            switched = True
            print(f"[teach_in] {torque}: mode = gravity_comp - the arm can be moved by hand", file=out)
        _wait_for_states(executor, got, timeout, stop, kick)
        console = _wait_for_start(executor, stop, out, kick) if params["duration"] <= 0 else None
        meta = {"tool": "teach_in", "output": str(params["output"]),
                "topics": ",".join(params["topics"]), "duration": repr(params["duration"]),
                "torque_node": torque, "joint_names": ",".join(robot_description().joint_names),
                "command": " ".join(sys.argv)}
        recorder.start(params["output"], meta)
        t0 = node.get_clock().now().nanoseconds
        print("[teach_in] RECORDING - move the arm; press Enter to STOP" if console is not None else
              f"[teach_in] RECORDING for {params['duration']:.2f} s", file=out, flush=True)
        _record_until_done(node, executor, console, params["duration"], stop, kick)
        t1 = node.get_clock().now().nanoseconds
        counts = dict(recorder.counts)
        if counts.get(JOINT_STATES, 0) == 0:
            raise TeachInError("no /joint_states were received while recording: nothing written")
        health = recording_health(executor, got)
        fault = is_tracking_fault(health, MAX_LATE_SHARE)
        if fault is not None:
            raise TeachInError(f"the recording is a {fault}: the arm's gravity compensation did not keep up; "
                               "nothing written - check the host's load and record again")
        path = recorder.stop({"start_ns": str(t0), "stop_ns": str(t1), "health": json.dumps(health),
                              **{f"messages{t}": str(n) for t, n in counts.items()}})
        missing = [t for t, n in counts.items() if n == 0]
        print(f"[teach_in] wrote {path}: " + ", ".join(f"{t} {n}" for t, n in counts.items())
              + (f" (not present: {', '.join(missing)})" if missing else ""), file=out, flush=True)
        return path
    finally:
        kick.close()
        if path is None:
            recorder.stop(keep=False)
        if switched:
            try:
                set_mode(node, executor, torque, params["restore_mode"], timeout)
                print(f"[teach_in] {torque}: mode = {params['restore_mode']}", file=out, flush=True)
            except TeachInError as exc:
                print(f"[teach_in] warning: could not restore the mode: {exc}", file=sys.stderr)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if _wants_help(argv):
        print(__doc__)
        return 0
    stray = stray_arguments("teach_in", argv)
    if stray:
        print(stray, file=sys.stderr)
        return 2
    apply_dds_defaults()

    rclpy.init(args=["teach_in", *argv], signal_handler_options=SignalHandlerOptions.NO)
    stop = {"flag": False}

    def on_signal(_signum, _frame):
        stop["flag"] = True
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = executor = None
    try:
        node = rclpy.create_node("teach_in")
        try:
            params = _read_parameters(node)
        except ParameterError as exc:
            print(f"[teach_in] error: {exc}", file=sys.stderr)
            return 2
        executor = EventsExecutor()
        executor.add_node(node)
        try:
            record(node, executor, params, lambda: stop["flag"])
        except ParameterError as exc:
            print(f"[teach_in] error: {exc}", file=sys.stderr)
            return 2
        except TeachInError as exc:
            print(f"[teach_in] error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("[teach_in] interrupted: nothing written", file=sys.stderr)
            return 130
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)


if __name__ == "__main__":
    sys.exit(main())
