"""What every rclpy shell of the project shares: start-up, parameters, QoS, spinning, shutdown.

* :func:`run` - the ``main`` of every node executable: DDS defaults (loopback), ``--help``,
  rclpy start-up without rclpy's own signal handlers, parameter validation (a bad value
  exits with status 2 before anything runs), an EventsExecutor (5-8x faster than the
  single-threaded one in the lockstep loop, docs/speed_graph.md) driven in slices of 0.1 s
  (``spin_until_future_complete`` with a timeout; its ``spin()`` fired no timers and once
  ignored SIGTERM at 100 % CPU), SIGINT/SIGTERM handled explicitly so
  every node exits within a few seconds, clean destruction.
* :func:`declare_and_validate` - declares a node's parameters from its schema with the
  shipped YAML values as defaults, rejects unknown overrides, validates.
* QoS profiles of the graph's topics (documented in the README).
"""
from __future__ import annotations

import math
import os
import re
import signal
import socket
import sys
import threading
import time
from typing import Any, Callable, Sequence

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from ballcup_ros.common.gc_pause import freeze_startup
from ballcup_ros.common.params import Param, ParameterError, load_defaults, validate
from ballcup_ros.robot.description import MOVED_TO_ROBOT
from ballcup_ros.ros.dds import apply_dds_defaults

__all__ = ["run", "teardown", "stray_arguments", "declare_and_validate", "qos", "QOS_CHOICES", "sensor_profile",
           "publishers_reliability", "resolve_sensor_qos", "Throttle", "stamp_to_ns", "ns_to_stamp",
           "SignalWatch", "message_is_finite"]


def qos(kind: str):
    """QoS profile by role.

    'state'   reliable, keep last 10 - control inputs (a late sample is useless)
    'stream'  reliable, keep last 1000 (2 s at 500 Hz) - publishers of the streamed topics and
              recording subscribers, so a slower recorder in another process loses nothing
    'latched' reliable, transient local, keep last 1 - /dmp/weights
    'sensor'  best effort, keep last 10 - motion capture drivers on a real robot
    """
    if kind == "state":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE)
    if kind == "stream":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE)
    if kind == "latched":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    if kind == "sensor":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.BEST_EFFORT)
    raise ValueError(f"unknown QoS kind {kind!r}")


QOS_CHOICES = ("reliable", "best_effort", "auto")


def sensor_profile(reliability: str):
    """The subscription profile of a sensor stream: keep last 1000 (2 s at 500 Hz), reliable or
    best effort (a best-effort subscription matches publishers of either kind)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort"
                      else ReliabilityPolicy.RELIABLE)


def publishers_reliability(node, topic: str) -> list[str]:
    """The reliability ("reliable" or "best_effort") each publisher of ``topic`` (remaps
    applied) offers, as discovered so far."""
    infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
    return ["best_effort" if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable"
            for i in infos]


def resolve_sensor_qos(node, choice: dict, wait: float = 2.0) -> dict:
    """The profile to subscribe each topic with: ``{topic: (QoSProfile, why)}``.

    ``choice[topic]`` is ``reliable``, ``best_effort`` or ``auto``: the publishers found within
    ``wait`` s decide (best effort if any of them offers only best effort, else reliable:
    lockstep needs every sample); with none found, reliable (what ros2_control's broadcaster
    and the project's sim offer) and ``why`` says so. Other values raise ValueError."""
    for topic, c in choice.items():
        if c not in QOS_CHOICES:
            raise ValueError(f"QoS of {topic} must be one of {', '.join(QOS_CHOICES)}, got {c!r}")
    auto = [t for t, c in choice.items() if c == "auto"]
    found = {t: publishers_reliability(node, t) for t in auto}
    deadline = time.monotonic() + wait
    while any(not v for v in found.values()) and time.monotonic() < deadline:
        time.sleep(0.05)                        # discovery runs in the middleware's threads
        found = {t: v or publishers_reliability(node, t) for t, v in found.items()}
    out = {}
    for topic, c in choice.items():
        if c != "auto":
            out[topic] = (sensor_profile(c), f"{c} (set)")
        elif not found[topic]:
            out[topic] = (sensor_profile("reliable"), "reliable (auto: no publisher found at start-up)")
        else:
            kind = "best_effort" if "best_effort" in found[topic] else "reliable"
            out[topic] = (sensor_profile(kind), f"{kind} (auto: {len(found[topic])} publisher(s) offer "
                                                f"{', '.join(sorted(set(found[topic])))})")
    return out


def descriptor(p: Param):
    """The rclpy ParameterDescriptor of a schema entry: its description, what is allowed in
    words, and the numeric range of an ``in_range`` check (what ``ros2 param describe`` shows)."""
    desc = ParameterDescriptor(description=p.description, additional_constraints=p.constraints(),
                               dynamic_typing=True)
    if p.bounds is not None and p.kind is float:
        desc.floating_point_range = [FloatingPointRange(from_value=float(p.bounds[0]),
                                                        to_value=float(p.bounds[1]), step=0.0)]
    elif p.bounds is not None and p.kind is int:
        desc.integer_range = [IntegerRange(from_value=int(p.bounds[0]), to_value=int(p.bounds[1]), step=0)]
    return desc


def declare_and_validate(node, schema: Sequence[Param], defaults_of: str,
                         extra_checks: Callable[[dict], None] | None = None,
                         defaults: dict[str, Any] | None = None) -> dict[str, Any]:
    """Declare ``schema`` on ``node`` (defaults: ``config/<defaults_of>.yaml``, or the flat
    ``defaults`` when given), validate.

    Returns the flat validated mapping. Raises ParameterError on a bad or unknown value.
    """
    defaults = load_defaults(defaults_of) if defaults is None else defaults
    values = {}
    for p in schema:
        try:
            values[p.name] = node.declare_parameter(p.name, defaults.get(p.name), descriptor(p)).value
        except InvalidParameterValueException:
            value = node._parameter_overrides[p.name].value if p.name in getattr(
                node, "_parameter_overrides", {}) else defaults.get(p.name)
            p.coerce(value)                 # raises ParameterError naming what is allowed
            raise
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    known = {p.name for p in schema} | {"use_sim_time"}
    for name in overrides:
        if name in MOVED_TO_ROBOT and name not in known:
            raise ParameterError(name, overrides[name].value, f"no value here: it moved to {MOVED_TO_ROBOT[name]}")
        if name not in known:
            raise ParameterError(name, overrides[name].value,
                                 "a parameter of node '" + node.get_name() + "': " + ", ".join(sorted(known - {"use_sim_time"})))
    out = validate(schema, values)
    if extra_checks:
        extra_checks(out)
    return out


class Throttle:
    """Let a message through at most once per ``period`` seconds (wall clock), counting all.

    With ``fault`` given, the period applies per kind of fault (its first two words, digits
    and values aside), so each different fault is still named at once."""

    def __init__(self, period: float = 1.0):
        self.period, self.count = period, 0
        self._last: dict = {}

    def __call__(self, fault: str | None = None) -> bool:
        self.count += 1
        key = None if fault is None else tuple(re.findall(r"[A-Za-z_/-]{2,}", str(fault))[:2])
        now = time.monotonic()
        if now - self._last.get(key, -float("inf")) >= self.period:
            self._last[key] = now
            return True
        return False


def message_is_finite(msg) -> bool:
    """True when no float field of the rclpy message ``msg`` (nested, sequences too) is nan/inf."""
    for name in msg.get_fields_and_field_types():
        if not _value_is_finite(getattr(msg, name)):
            return False
    return True


def _value_is_finite(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, (int, str, bytes, bool)) or value is None:
        return True
    if hasattr(value, "get_fields_and_field_types"):
        return message_is_finite(value)
    try:
        items = list(value)
    except TypeError:
        return True
    if items and isinstance(items[0], float):
        return math.isfinite(sum(items))
    return all(_value_is_finite(v) for v in items)


class SignalWatch:
    """SIGINT/SIGTERM that always end the process within ``grace`` seconds.

    A Python signal handler runs only when the main thread gets back to Python; an rclpy call
    stuck in C (stack.md: 2 of 72 idle nodes ignored SIGTERM, a futex wait) would never get
    there. Here the C-level handler writes the signal to a wakeup socket (``signal.set_wakeup_fd``)
    that a daemon thread reads: it sets ``stop``, and if the process has not called
    :meth:`finished` within ``grace`` s of the first signal, or on a second signal after
    ``grace / 2`` s, it writes a note to stderr and ends the process with ``os._exit(status)``.

    Use as a context manager around the node's life; :attr:`stop` is the flag to poll.
    """

    def __init__(self, prog: str, grace: float = 4.0, status: int = 0, on_stop=None):
        self.prog, self.grace, self.status, self.on_stop = prog, grace, status, on_stop
        self.stop = False
        self.signum: int | None = None
        self._done = threading.Event()
        self._first: float | None = None
        self._previous: dict = {}
        self._old_fd = -1
        self._r = self._w = None

    def _handler(self, signum, _frame):
        self._note(signum)

    def _note(self, signum: int) -> None:
        first = self._first is None
        if first:
            self._first = time.monotonic()
            self.signum = signum
        self.stop = True
        if first and self.on_stop is not None:
            try:
                self.on_stop(signum)
            except Exception:  # noqa: BLE001 - a message only
                pass

    def __enter__(self) -> "SignalWatch":
        self._r, self._w = socket.socketpair()
        self._w.setblocking(False)
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)
        self._old_fd = signal.set_wakeup_fd(self._w.fileno(), warn_on_full_buffer=False)
        threading.Thread(target=self._watch, name=f"{self.prog}-signals", daemon=True).start()
        return self

    def _watch(self) -> None:
        self._r.settimeout(0.1)
        while not self._done.is_set():
            try:
                data = self._r.recv(16)
            except socket.timeout:
                data = b""
            except OSError:
                return
            for b in data:
                if b in (signal.SIGINT, signal.SIGTERM):
                    again = self._first is not None
                    self._note(b)
                    if again and time.monotonic() - self._first > self.grace / 2:
                        self._bail("second signal")
            if self._first is not None and time.monotonic() - self._first > self.grace:
                self._bail(f"still running {self.grace:.0f} s after the signal")

    def _bail(self, why: str) -> None:
        if self._done.is_set():
            return
        try:
            os.write(2, f"[{self.prog}] {why}: exiting now\n".encode())
        finally:
            os._exit(self.status)

    def finished(self) -> None:
        """The process is done; the watch no longer ends it."""
        self._done.set()

    def __exit__(self, *exc) -> None:
        self.finished()
        try:
            signal.set_wakeup_fd(self._old_fd)
        except (ValueError, OSError):
            pass
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        for sock in (self._r, self._w):
            try:
                sock.close()
            except OSError:
                pass


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def float64_field(msg, field: str, n: int):
    """Give the float64[] field ``msg.<field>`` ``n`` zeros and return a numpy view (n,) of it.

    Writing the view fills the message in place, for the next publish: one copy, no
    per-element conversion, no new objects in a control loop. The field must not be assigned
    again while the view is used (its buffer is the view's)."""
    import array

    import numpy as np
    setattr(msg, field, array.array("d", bytes(8 * n)))
    return np.frombuffer(getattr(msg, field), dtype=np.float64)


def ns_to_stamp(ns: int, out=None):
    """Integer nanoseconds -> builtin_interfaces/Time (filled into ``out`` when given)."""
    if out is None:
        out = Time()
    out.sec, out.nanosec = divmod(int(ns), 1_000_000_000)
    return out


def init_rclpy(prog: str, argv: Sequence[str]) -> None:
    """``rclpy.init`` without rclpy's signal handlers; ParameterError for arguments rcl cannot
    use (a missing or invalid ``--params-file``, a malformed ``-p``), naming them."""
    try:
        rclpy.init(args=[prog, *argv], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - RCLError and friends: bad command-line arguments
        argv = list(argv)
        detail = str(exc).split(", at ")[0]
        if "--params-file" in argv and argv.index("--params-file") + 1 < len(argv):
            path = argv[argv.index("--params-file") + 1]
            raise ParameterError("params_file", path,
                                 f"a readable ROS 2 parameter YAML file ({detail})") from None
        raise ParameterError("--ros-args", " ".join(argv), f"valid ROS arguments ({detail})") from None


#: rcl's arguments that take a value, and those that stand alone
_ROS_VALUED = ("-p", "--param", "-r", "--remap", "--params-file", "--log-level", "-e", "--enclave",
               "--log-config-file", "--log-file-name")
_ROS_FLAGS = ("--enable-rosout-logs", "--disable-rosout-logs", "--enable-stdout-logs", "--disable-stdout-logs",
              "--enable-external-lib-logs", "--disable-external-lib-logs")


def stray_arguments(prog: str, argv: Sequence[str]) -> str | None:
    """The error for arguments rcl would not take - anything before ``--ros-args`` (other than
    -h/--help), and a bare word among the ROS arguments (rcl would fail on it) - with the
    command as it was probably meant; None when there are none. ``learner episodes:=5`` would
    otherwise run the defaults: rcl ignores what is not a ROS argument."""
    args = list(argv)
    cut = args.index("--ros-args") if "--ros-args" in args else len(args)
    head = [a for a in args[:cut] if a not in ("-h", "--help")]
    tail, meant, unknown, i = [], [], [], 0
    rest = args[cut + 1:]
    while i < len(rest):                      # the ROS arguments: keep what rcl takes
        a = rest[i]
        if a in _ROS_VALUED and i + 1 < len(rest):
            tail += rest[i:i + 2]
            i += 2
            continue
        if a in _ROS_FLAGS or (a.startswith("--") and "=" in a):
            tail.append(a)
        else:
            unknown.append(a)
        i += 1
    misplaced, i = [], 0
    while i < len(head):                      # before --ros-args: what was meant
        a = head[i]
        if a in ("-p", "--param", "-r", "--remap") and i + 1 < len(head) and ":=" in head[i + 1]:
            meant += ["-p" if a in ("-p", "--param") else "-r", head[i + 1]]
            misplaced += head[i:i + 2]
            i += 2
            continue
        if ":=" in a:
            meant += ["-p", a]
            misplaced.append(a)
        else:
            unknown.append(a)
        i += 1
    if not misplaced and not unknown:
        return None
    parts = []
    if misplaced:
        parts.append(f"{' '.join(repr(a) for a in misplaced)}: not a ROS argument (parameters go after "
                     "--ros-args, as -p name:=value)")
    if unknown:
        parts.append(f"{', '.join(repr(a) for a in unknown)}: not an argument of {prog} (python -m "
                     f"ballcup_ros {prog} --help lists its parameters)")
    msg = f"[{prog}] error: " + "; ".join(parts)
    if meant:
        msg += f"; did you mean\n  python -m ballcup_ros {prog} --ros-args " + " ".join([*tail, *meant])
    return msg


def _wants_help(argv: Sequence[str]) -> bool:
    head = list(argv)[: list(argv).index("--ros-args")] if "--ros-args" in argv else list(argv)
    return "-h" in head or "--help" in head


def run(prog: str, doc: str, factories: Sequence[Callable[[], Any]], argv: Sequence[str] | None,
        *, poll: Callable[[], bool] | None = None) -> int:
    """Run nodes made by ``factories`` in one process until SIGINT/SIGTERM.

    Parameters
    ----------
    prog, doc : str
        Executable name and its documentation (printed by ``--help``).
    factories : callables
        Each returns a started rclpy Node (they may raise ParameterError).
    argv : list of str
        Command-line arguments (``--ros-args ...`` included).
    poll : callable, optional
        Called after every executor turn; return False to stop (used by tools that end).

    Returns
    -------
    int
        0 on a clean stop, 2 for bad parameters, 1 for other start-up errors.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if _wants_help(argv):
        print(doc)
        return 0
    stray = stray_arguments(prog, argv)
    if stray:
        print(stray, file=sys.stderr)
        return 2
    apply_dds_defaults()

    try:
        init_rclpy(prog, argv)
    except ParameterError as exc:
        print(f"[{prog}] error: {exc}", file=sys.stderr)
        return 2
    watch = SignalWatch(prog).__enter__()      # SIGINT/SIGTERM: stop; hung for 4 s: exit
    previous: dict = {}
    nodes, executor, status = [], None, 0
    try:
        try:
            for make in factories:
                nodes.append(make())
        except ParameterError as exc:
            print(f"[{prog}] error: {exc}", file=sys.stderr)
            return 2
        executor = EventsExecutor()
        for node in nodes:
            executor.add_node(node)
        freeze_startup()                        # the start-up objects are never scanned again
        never = Future()
        while not watch.stop:
            if poll is None:
                # events for up to 0.1 s in C++, not one Python loop turn per event (the
                # lockstep loop has several events per control step); then look at the flag
                executor.spin_until_future_complete(never, timeout_sec=0.1)
            else:
                executor.spin_once(timeout_sec=0.1)
                if not poll():
                    break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - report, then clean up
        print(f"[{prog}] fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
        status = 1
    finally:
        teardown(nodes, executor, previous)
        watch.__exit__(None, None, None)
    return status


def teardown(nodes, executor, previous_handlers) -> None:
    """Destroy ``nodes``, shut the executor and rclpy down, restore the signal handlers."""
    for node in nodes:
        try:
            node.destroy_node()
        except Exception:  # noqa: BLE001 - keep tearing down
            pass
    if executor is not None:
        executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown()
    for sig, handler in previous_handlers.items():
        signal.signal(sig, handler)
