"""RosRobot - the episode over ROS 2 topics: the transport twin of ``episode.DirectRobot``.

It talks to whatever robot graph is running: the project's ``sim``/``dmp``/``torque`` nodes
(composed in the same process or not) or a real arm's driver plus motion capture plus the
``dmp`` and ``torque`` nodes. It is not a node itself: it adds its subscriptions, publisher
and clients to a node it is given and drives the executor it is given with ``spin_once``,
so a learner can run episodes as plain sequential code without threads.

Uses
  /joint_states, /ball/pose, /cup/pose (subscribed, keep last 1000, reliable or best effort:
  ``qos_choice``, ``auto`` = what the publishers found offer), /dmp/reference (QoS stream),
  /dmp/done (QoS state), /dmp/weights (published, QoS latched), /sim/reset (optional),
  /dmp/start, /dmp/goto_start, /dmp/stop (on an aborted episode)

Time: the episode is assembled by stamps (:func:`ballcup_ros.task.timeline.assemble_record`):
the joint states' stamps, from any clock, are its rows; ball and cup poses at their own rate
are interpolated onto them (or the cup comes from ``cup_from_q``, the kinematics of the
measured joints). The record's ``info`` holds per stream ``gaps`` (missing samples),
``longest_gap``, ``rates_hz``, and per pose stream ``stale_samples``, ``max_sample_age`` and
``clock_skew`` (s between its stamps and the joint states' clock); ``max_gap`` is the longest
gap of any stream. ``info["health"]`` is the torque node's /torque/health of the movement
(:mod:`ballcup_ros.ros.logic.tick_health`: late and stale ticks, safety stops, guard
interventions), None where no torque node reports it (another controller).

Faults: during an episode, no /joint_states for ``data_timeout`` s (wall clock) raises
:class:`RobotLost` (the sim or driver died; the active motion is stopped with /dmp/stop);
samples with non-finite values or unknown joints are dropped (counted in the record's
``info["rejected_samples"]``) and count as gaps; a malformed /dmp/done is ignored (counted);
a movement the ``dmp`` node refuses raises :class:`ballcup_ros.robot.safety.TrajectoryRejected`;
stamps running backwards, a stream without samples or pose stamps further than
``max_clock_skew`` from the joint states' clock raise :class:`RobotError`.
"""
from __future__ import annotations

import json
import time
from typing import Callable, Optional

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ballcup_ros.common.gc_pause import collection_paused
from ballcup_ros.io.monitor import SilenceDetector
from ballcup_ros.robot.joint_map import JointStateMapper
from ballcup_ros.robot.safety import TrajectoryRejected, Violation
from ballcup_ros.task.catch.settings import catch_settings
from ballcup_ros.ros.interfaces import (
    BALL_POSE, CUP_POSE, DMP_EXPECTED_PERCEPTION, DMP_REFERENCE, DMP_WEIGHTS, NO_STATE_YET, JOINT_STATES, START_NO_CATCH,
    START_NO_EXPECTED_YET, TORQUE_HEALTH, catch_hash,
    START_NO_PERCEPTION,
    policy_hash, weights_hash)
from ballcup_ros.ros.clients.stream_decoding import KEYS, JointSample, decode_chunk
from ballcup_ros.ros.logic.policy_message import expected_layout, policy_layout
from ballcup_ros.ros.nodes._ros import publishers_reliability, qos, resolve_sensor_qos
from ballcup_ros.task.episode import EpisodeRecord
from ballcup_ros.task.timeline import Stream, StreamFault, assemble_record, check_monotonic, pose_rows

__all__ = ["RosRobot", "RobotTimeout", "RobotError", "RobotLost", "StartRefused", "Interrupted"]

#: joint states taken outside an episode after which a wait writes the streams to the bag
#: (an operator's long pause between episodes must not pile up bytes: ~40 s at 500 Hz)
IDLE_FLUSH = 20000


class RobotTimeout(RuntimeError):
    """The robot did not answer within the timeout (no joint states, no service, no done)."""
class RobotError(RuntimeError):
    """The robot answered, but not as expected (a service failed, stale weights, a gap)."""
#: a movement's first state may be this much (stamp time, ns) after the reset's in realtime
STALE_START_NS = 1_000_000_000
#: s an episode's /dmp/start is asked again while the dmp node has had no /joint_states
NO_STATE_WAIT = 10.0
#: s to wait after a movement for the torque node's /torque/health of it (it follows the
#: movement's last tick; only waited for when a torque node publishes it)
HEALTH_WAIT = 2.0


class StartRefused(RuntimeError):
    """The dmp node refuses this kind of movement as configured (not a fault to retry)."""


class _DmpWithoutState(RuntimeError):
    """/dmp/start refused: the dmp node has had no /joint_states yet (ask again)."""


class RobotLost(RobotError):
    """No /joint_states for ``data_timeout`` s during an episode: the robot (sim or driver) is gone."""
class Interrupted(Exception):
    """``should_stop()`` became true while waiting (SIGINT/SIGTERM in the learner)."""
class RosRobot:
    """Run episodes over topics.

    Parameters
    ----------
    node : rclpy.node.Node
        Node to attach the subscriptions, publisher and clients to.
    executor : rclpy executor
        Spun with ``spin_once`` while waiting (it must contain ``node``).
    joint_names : list of str
        The arm's joints, in the order of the recorded arrays.
    n_basis : int
        Basis functions per joint of the DMP the ``dmp`` node runs.
    dt : float
        Control period (s), to know the stamp of the final state.
    confirm_reset : callable, optional
        Called (no arguments) on a robot without ``/sim/reset`` after ``goto_start``: ask
        the operator to untangle and settle the ball; must return when done.
    data_timeout : float
        s (wall clock) without /joint_states during an episode before :class:`RobotLost`.
    """

    def __init__(self, node, executor, joint_names, n_basis: int, dt: float = 0.002,
                 confirm_reset: Optional[Callable[[], None]] = None,
                 data_timeout: float = 0.5, qos_choice: Optional[dict] = None,
                 max_sample_age: Optional[dict] = None, cup_source: str = "mocap",
                 cup_from_q: Optional[Callable[[np.ndarray], tuple]] = None, max_clock_skew: float = 0.05):

        self.node, self.executor = node, executor
        self.joint_names = list(joint_names)
        self.n_basis = n_basis
        self.dt_ns = int(round(dt * 1e9))
        self.confirm_reset = confirm_reset
        self.should_stop: Optional[Callable[[], bool]] = None   # checked while waiting
        self._mapper = JointStateMapper(self.joint_names)
        self.max_age_ns = {k: int(round(v * 1e9)) for k, v in
                           {"ball": 0.05, "cup": 0.05, **(max_sample_age or {})}.items()}
        if cup_source not in ("auto", "mocap", "kinematics"):
            raise ValueError(f"cup_source must be auto, mocap or kinematics, got {cup_source!r}")
        if cup_source != "mocap" and cup_from_q is None:
            raise ValueError(f"cup_source {cup_source!r} needs cup_from_q (the cup's forward kinematics)")
        self.cup_source, self.cup_from_q = cup_source, cup_from_q
        self.max_clock_skew_ns = int(round(max_clock_skew * 1e9))
        self._js: list[tuple[int, JointSample]] = []     # (stamp ns, sample) in arrival order
        self._last_js: Optional[tuple[int, JointSample]] = None  # kept when an episode's are dropped
        self._decoded: dict[str, list] = {"ball": [], "cup": [], "ref": []}
        #: wall-clock arrival times (ns) of the kept samples, parallel to _js and _decoded
        self._arrivals: dict[str, list] = {"joint_states": [], "ball": [], "cup": [], "ref": []}
        self._newest_js_ns = -1                 # the largest /joint_states stamp since the reset
        self.last_rejection: Optional[str] = None
        self._done: list[dict] = []
        self._done_wake = None                  # Future completed by the next /dmp/done
        self._latest_js_ns: Optional[int] = None
        self.js_silence = SilenceDetector(data_timeout)
        self._js_arrived = 0                    # /joint_states messages taken (the callback counts)
        self._probed_arrivals = self._acceptable_count = 0   # the silence watch's look at them
        self._js_accepted = 0                   # of them decoded and accepted
        self._watching = False                  # an episode's motion is active: watch silence
        self._sim_robot = False                 # /sim/reset has answered once: it is a sim
        self.no_state_wait = NO_STATE_WAIT      # s of asking /dmp/start again while the dmp node has no state
        #: CatchSettings the dmp node must run (its /dmp/start names them); None: not checked
        self.expected_catch = None
        self.faults = dict(rejected_joint_states=0, rejected_poses=0, rejected_references=0,
                           bad_done=0, robot_lost=0, stopped_motions=0, stale_starts=0, stateless_starts=0, stale_events=0,
                           foreign_movements=0, bad_health=0, no_health=0)
        self._faults_at_reset = dict(self.faults)
        self._trigger = Trigger
        self._qos_choice = {JOINT_STATES: "auto", BALL_POSE: "auto", CUP_POSE: "auto", **(qos_choice or {})}
        if cup_source == "kinematics" and self._qos_choice[CUP_POSE] == "auto":
            self._qos_choice[CUP_POSE] = "best_effort"      # not used; recorded if published
        self._settled = False                   # auto QoS and cup source final (first robot wait)
        #: the QoS each sensor topic is subscribed with: {topic: (profile, why)}
        self.sensor_qos = resolve_sensor_qos(node, self._qos_choice)
        # every stream is kept as the CDR bytes it arrived in, (arrival ns, bytes), while the
        # episode runs (no Python message objects in the control loop) and decoded when wanted:
        # the joint states when a wait looks at them, the rest after the episode. The same bytes
        # go into the bag (attach_recorder): one subscription per stream for both.
        self._raw: dict[str, list] = {"js": [], "ball": [], "cup": [], "ref": []}
        self._undecoded = dict.fromkeys(self._raw, 0)   # per stream, the first entry not decoded
        self._types = {"js": JointState, "ball": PoseStamped, "cup": PoseStamped, "ref": JointTrajectory}
        self._topics = {"js": JOINT_STATES, "ball": BALL_POSE, "cup": CUP_POSE, "ref": DMP_REFERENCE}
        self.recorder = None
        self._log_ns = 0                        # log time carried from the last flush
        self._sensor_subs: dict = {}
        for topic in (JOINT_STATES, BALL_POSE, CUP_POSE):
            self._subscribe(topic)
        self._reference_sub = node.create_subscription(JointTrajectory, DMP_REFERENCE, self._raw_keeper("ref"),
                                                       qos("stream"), raw=True)
        self._cup_choice = cup_source
        node.create_subscription(String, "/dmp/done", self._on_done, qos("state"))
        self._health: dict[int, dict] = {}      # motion_id -> /torque/health (the last few)
        node.create_subscription(String, TORQUE_HEALTH, self._on_health, qos("state"))
        self.weights_pub = node.create_publisher(Float64MultiArray, DMP_WEIGHTS, qos("latched"))
        self.expected_pub = node.create_publisher(Float64MultiArray, DMP_EXPECTED_PERCEPTION, qos("latched"))
        self._expected: Optional[np.ndarray] = None     # the expected perception last sent
        self._expected_msg: Optional[Float64MultiArray] = None
        self._weights_msg = Float64MultiArray()
        self.reset_client = node.create_client(Trigger, "/sim/reset")
        self.start_client = node.create_client(Trigger, "/dmp/start")
        self.goto_client = node.create_client(Trigger, "/dmp/goto_start")
        self.stop_client = node.create_client(Trigger, "/dmp/stop")
        self.torque_status_client = node.create_client(Trigger, "/torque/status")

    # -- plumbing ------------------------------------------------------------------------
    def _subscribe(self, topic: str) -> None:
        """(Re)create the subscription of a sensor topic with its profile in :attr:`sensor_qos`."""
        old = self._sensor_subs.pop(topic, None)
        if old is not None:
            self.node.destroy_subscription(old)
        profile = self.sensor_qos[topic][0]
        # no QoS event handlers: a subscription replaced after the QoS is settled must leave no
        # event behind in the executor (the choice of QoS is logged by the learner instead)
        quiet = SubscriptionEventCallbacks(use_default_callbacks=False)
        key = {JOINT_STATES: "js", BALL_POSE: "ball", CUP_POSE: "cup"}[topic]
        self._sensor_subs[topic] = self.node.create_subscription(
            self._types[key], topic, self._raw_keeper(key), profile, raw=True, event_callbacks=quiet)

    def _choose_cup_source(self) -> None:
        if self._cup_choice == "auto":
            self.cup_source = "mocap" if publishers_reliability(self.node, CUP_POSE) else "kinematics"

    def settle_sensor_qos(self, wait: float = 2.0, final: bool = True) -> list[str]:
        """Look again at the ``auto`` topics that had no publisher when this client was made (a
        driver or mocap started after the learner) and resubscribe those whose publishers offer
        another reliability; decide an ``auto`` cup source. With ``final`` the choice is then
        fixed for the life of the client (the recorder subscribes alike after it). Returns the
        topics resubscribed."""
        if self._settled:
            return []
        pending = {t: "auto" for t, c in self._qos_choice.items()
                   if c == "auto" and "no publisher" in self.sensor_qos[t][1]}
        changed = []
        if pending:
            for topic, value in resolve_sensor_qos(self.node, pending, wait).items():
                before = self.sensor_qos[topic][0].reliability
                self.sensor_qos[topic] = value
                if value[0].reliability != before:
                    self._subscribe(topic)
                    changed.append(topic)
        if final:
            self._choose_cup_source()
            self._settled = True
        return changed

    def _raw_keeper(self, key):
        buf = self._raw[key]
        now = time.monotonic_ns                 # arrival order and intervals: never stepped by NTP
        if key != "js":
            def keep(data: bytes):
                buf.append((now(), data))
            return keep

        def keep_state(data: bytes):
            buf.append((now(), data))
            self._js_arrived += 1
        return keep_state

    # -- decoding (after the episode, or when a wait looks) -------------------------------------
    def _decode(self, keys) -> None:
        """Decode what ``keys``' streams took since the last look (rclpy's deserialization,
        :func:`~ballcup_ros.ros.clients.stream_decoding.decode_chunk`): accepted samples to
        ``_js`` / ``_decoded``, the rest counted in :attr:`faults`."""
        for key in keys:
            chunks, first = self._raw[key], self._undecoded[key]
            if first == len(chunks):
                continue
            samples = decode_chunk(key, [data for _, data in chunks[first:]], self.joint_names, self._mapper)
            if key == "js":
                self._take_states(samples, chunks, first)
            else:
                out, arrivals = self._decoded[key], self._arrivals[key]
                for i, sample in enumerate(samples):
                    if isinstance(sample, str):
                        self.faults["rejected_references" if key == "ref" else "rejected_poses"] += 1
                        continue
                    out.append((sample.stamp_ns, sample))
                    arrivals.append(chunks[first + i][0])
            self._undecoded[key] = len(chunks)

    def _take_states(self, samples, chunks, first) -> None:
        arrivals = self._arrivals["joint_states"]
        for i, sample in enumerate(samples):
            if isinstance(sample, str):
                self.faults["rejected_joint_states"] += 1
                self.last_rejection = sample
                continue
            ns = sample.stamp_ns
            self._js.append((ns, sample))
            arrivals.append(chunks[first + i][0])
            self._latest_js_ns = ns
            if ns > self._newest_js_ns:
                self._newest_js_ns = ns
            self._js_accepted += 1

    def _acceptable_arrivals(self) -> int:
        """The /joint_states counter as the silence watch reads it: it moves on only while the
        newest state taken is one the episode could use (a driver streaming unknown joints or
        NaN is as silent as one streaming nothing). One message decoded per look (~0.1 s)."""
        n = self._js_arrived
        if n != self._probed_arrivals:
            self._probed_arrivals = n
            newest = self._raw["js"][-1][1] if self._raw["js"] else None
            if newest is None or not isinstance(decode_chunk("js", [newest], self.joint_names, self._mapper)[0], str):
                self._acceptable_count = n
        return self._acceptable_count

    def _decode_states(self) -> None:
        """Decode the /joint_states taken since the last look."""
        if self._undecoded["js"] < len(self._raw["js"]):
            self._decode(("js",))

    def decode_pending(self) -> None:
        """Decode every stream's messages taken since the last decoding (done after each
        episode and by the waits that look at a stream; bad samples are counted in
        :attr:`faults` when decoded)."""
        self._decode_raw()

    def _decode_raw(self) -> None:
        """Decode every stream's messages taken since the last decoding."""
        self._decode(KEYS)

    @property
    def latest_js_ns(self) -> Optional[int]:
        """Stamp (ns) of the last accepted /joint_states, or None before the first."""
        self._decode_states()
        return self._latest_js_ns

    @property
    def newest_js_ns(self) -> int:
        """The largest /joint_states stamp (ns) since the reset (-1: none yet)."""
        self._decode_states()
        return self._newest_js_ns

    # -- recording ------------------------------------------------------------------------
    def attach_recorder(self, recorder) -> None:
        """Record this client's streams, as they arrived, through ``recorder`` (a deferred
        :class:`~ballcup_ros.ros.recording.TopicRecorder`): the bytes taken for the episode are
        the ones written, at :meth:`flush_recording`."""
        self.recorder = recorder

    @property
    def stream_subscriptions(self) -> dict:
        """``{topic: Subscription}`` of the streams this client takes (raw), as a recorder
        shares them (:class:`~ballcup_ros.ros.recording.TopicRecorder` ``shared=``)."""
        return {**self._sensor_subs, DMP_REFERENCE: self._reference_sub}

    def flush_recording(self, keep_samples: bool = True) -> int:
        """Write what every stream took since the last flush into the recorder's bag (if one is
        attached and recording), in arrival order, each message's log time the stamp of the last
        joint state accepted by then; and let the bytes go (also when writing fails: nothing is
        written twice). With ``keep_samples`` every stream is decoded first, so the samples stay
        for the episode's record; without, only the joint states the log times need (none
        without a recorder). Returns the messages written."""
        recorder, written = self.recorder, 0
        if keep_samples:
            self._decode_raw()                  # nothing the record may need goes undecoded
        elif recorder is not None:
            self._decode_states()
        try:
            if recorder is not None:
                written = recorder.write_batches({self._topics[k]: chunks for k, chunks in self._raw.items()},
                                                 self._log_times)
        finally:
            for key, chunks in self._raw.items():
                chunks.clear()
                self._undecoded[key] = 0
            if self._js:
                self._log_ns = self._js[-1][0]
        return written

    def _log_times(self, arrivals: np.ndarray) -> np.ndarray:
        """Log time (ns) of messages that arrived at ``arrivals`` (monotonic ns): the stamp of
        the last joint state accepted at or before each (the one before this batch: 0 at first)."""
        js_arr = np.asarray(self._arrivals["joint_states"], dtype=np.int64)
        js_ns = np.asarray([ns for ns, _ in self._js], dtype=np.int64)
        at = np.searchsorted(js_arr, arrivals, side="right") - 1
        out = np.where(at >= 0, js_ns[np.maximum(at, 0)] if len(js_ns) else 0, self._log_ns)
        return out.astype(np.int64)

    def _clear(self) -> None:
        """Forget the samples of the previous episode (written to the bag first)."""
        self.flush_recording(keep_samples=False)
        self._js.clear()
        for buf in (*self._decoded.values(), *self._arrivals.values()):
            buf.clear()
        self._newest_js_ns = -1

    def _on_done(self, msg):
        try:
            done = json.loads(msg.data)
            if not isinstance(done, dict) or not isinstance(done.get("motion_id"), int):
                raise ValueError("no motion_id")
        except ValueError:
            self.faults["bad_done"] += 1
            return
        self._done.append(done)
        if self._done_wake is not None and not self._done_wake.done():
            self._done_wake.set_result(True)

    def _on_health(self, msg):
        try:
            health = json.loads(msg.data)
            key = int(health["motion_id"])
        except (ValueError, KeyError, TypeError):
            self.faults["bad_health"] += 1
            return
        self._health[key] = health
        while len(self._health) > 8:
            self._health.pop(next(iter(self._health)))

    def movement_health(self, motion_id: int, timeout: float = HEALTH_WAIT) -> Optional[dict]:
        """The torque node's /torque/health of motion ``motion_id`` (waited for up to ``timeout``
        s where a torque node publishes it), or None: no torque node reports it."""
        if motion_id not in self._health and self.node.count_publishers(
                self.node.resolve_topic_name(TORQUE_HEALTH)):
            try:
                self.spin_until(lambda: motion_id in self._health, timeout, "the torque node's /torque/health")
            except RobotTimeout:
                self.faults["no_health"] += 1
        return self._health.get(motion_id)

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str,
                   wake=None) -> None:
        """Spin the executor until ``condition()``; RobotTimeout naming ``what`` after ``timeout`` s.

        ``wake``: optional rclpy Future that a callback completes when ``condition`` may have
        become true; until then the executor spins in C++ (0.1 s at a time) rather than
        coming back to Python after every event (~10 % faster over a lockstep episode)."""
        deadline = time.monotonic() + timeout
        while not condition():
            if self.should_stop is not None and self.should_stop():
                raise Interrupted(f"interrupted while waiting for {what}")
            self.js_silence.observe(self._acceptable_arrivals())
            if not self._watching and len(self._raw["js"]) > IDLE_FLUSH:
                self.flush_recording()          # a long wait between episodes: bytes to the bag
            if self._watching and self.js_silence.silent():
                # this process may itself have been held up (a loaded machine): take what is
                # queued before concluding that the robot went quiet
                self.executor.spin_until_future_complete(Future(), timeout_sec=0.1)
                self.js_silence.observe(self._acceptable_arrivals())
            if self._watching and self.js_silence.silent():
                self._watching = False
                self.faults["robot_lost"] += 1
                raise RobotLost(f"no /joint_states for {self.js_silence.silence():.2f} s "
                                f"(data_timeout {self.js_silence.timeout} s) while waiting for {what}; "
                                f"last stamp {self.latest_js_ns} ns, {len(self._js)} states this episode")
            if time.monotonic() > deadline:
                raise RobotTimeout(f"timed out after {timeout:.1f} s waiting for {what}")
            try:
                if wake is not None and not wake.done():
                    self.executor.spin_until_future_complete(wake, timeout_sec=0.1)
                else:
                    self.executor.spin_once(timeout_sec=0.05)
            except InvalidHandle:
                # an event queued for a subscription destroyed meanwhile (a resubscription with
                # the publisher's QoS): nothing to deliver
                self.faults["stale_events"] += 1

    def call(self, client, timeout: float = 5.0):
        """Call a Trigger service and spin until its response."""
        if not client.wait_for_service(timeout_sec=0.0):
            self.spin_until(lambda: client.service_is_ready(), timeout, f"service {client.srv_name}")
        future = client.call_async(self._trigger.Request())
        self.spin_until(future.done, timeout, f"the response of {client.srv_name}")
        return future.result()

    # -- the robot -------------------------------------------------------------------------
    def wait_for_robot(self, timeout: float = 10.0) -> None:
        """Wait for a fresh /joint_states (one arriving after this call) and the dmp services;
        RobotTimeout if absent.

        A lockstep sim publishes only after a reset or a step, so where /sim/reset exists
        and no state came within a moment, it is reset (which publishes the state)."""
        self._decode_states()
        count = self._js_accepted
        deadline = time.monotonic() + timeout

        def fresh():
            self._decode_states()
            return self._js_accepted > count
        # a restarted sim's first state is usually published before anyone has matched it,
        # and a killed one's services still look ready for a while: keep asking for a reset
        while True:
            left = deadline - time.monotonic()
            try:
                self.spin_until(fresh, max(0.0, min(left, 0.5)), "/joint_states")
                break
            except RobotTimeout:
                if left <= 0.5:
                    raise RobotTimeout(f"timed out after {timeout:.1f} s waiting for /joint_states"
                                       + self._why_no_states()) from None
            self.settle_sensor_qos(wait=0.0, final=False)   # a best-effort driver started late
            if self.reset_client.service_is_ready():
                try:
                    self.reset(min(2.0, max(0.1, deadline - time.monotonic())), call_timeout=2.0)
                except (RobotTimeout, RobotError):
                    pass                        # not back yet (or a stale service): try again
        for client in (self.start_client, self.goto_client):
            self.spin_until(client.service_is_ready, timeout, f"service {client.srv_name}")
        self.settle_sensor_qos()
        others = self.other_publishers()
        if others:      # a process just ended lingers in discovery for a while: warn, not refuse
            self.node.get_logger().warn(others[2:])

    def _why_no_states(self) -> str:
        """What is known about absent joint states: rejected ones, or a QoS that cannot match."""
        if self.faults["rejected_joint_states"]:
            return (f"; {self.faults['rejected_joint_states']} /joint_states were rejected, the last "
                    f"because: {self.last_rejection}")
        topic = self.node.resolve_topic_name(JOINT_STATES)
        offered = publishers_reliability(self.node, JOINT_STATES)
        if offered and "reliable" not in offered and self.sensor_qos[JOINT_STATES][1].startswith("reliable"):
            return (f"; {topic} is published best effort but subscribed reliable: set "
                    "qos.joint_states:=best_effort on the learner, torque and dmp")
        return "" if offered else f"; nobody publishes {topic}"

    @property
    def has_sim_reset(self) -> bool:
        return self.reset_client.service_is_ready()

    def reset(self, timeout: float = 30.0, call_timeout: float = 5.0) -> dict:
        """Bring the robot to the start: /sim/reset where it exists, else goto_start and the
        operator's confirmation. Returns the reset's facts (JSON of the sim's reply)."""
        self._clear()
        self._faults_at_reset = dict(self.faults)
        if self.has_sim_reset or self._wait_service(self.reset_client, 30.0 if self._sim_robot else 0.2):
            reply = self.call(self.reset_client, call_timeout)
            if not reply.success:
                raise RobotError(f"/sim/reset failed: {reply.message}")
            info = json.loads(reply.message)
            self._sim_robot = True
            start = info["episode_start_ns"]
            # any state at or after the reset's stamp (the reset state itself may be lost on
            # a lossy link; the buffer was cleared above, and stamps never run backwards)
            self.spin_until(lambda: self.newest_js_ns >= start, timeout, "the state after /sim/reset")
            return info
        motion = self._goto_start(timeout)
        if self.confirm_reset is not None:
            self.confirm_reset()
        return {"goto_start": motion}

    def _goto_start(self, timeout: float) -> dict:
        """/dmp/goto_start, waited until done; its reply (JSON: motion_id, duration, ...)."""
        reply = self.call(self.goto_client)
        deadline = time.monotonic() + 5.0
        while not reply.success and reply.message == NO_STATE_YET and time.monotonic() < deadline:
            # the dmp node has not had a state yet (just started, or not matched to the driver)
            self._pause(0.1)
            reply = self.call(self.goto_client)
        if not reply.success:
            raise RobotError(f"/dmp/goto_start failed: {reply.message}")
        motion = json.loads(reply.message)
        self._wait_done(motion["motion_id"], timeout + motion["duration"])
        return motion

    def torque_timing(self, timeout: float = 5.0) -> Optional[str]:
        """The torque node's timing (``realtime`` or ``lockstep``, its /torque/status), or None
        where no torque node answers (another controller)."""
        if not self._wait_service(self.torque_status_client, timeout):
            return None
        reply = self.call(self.torque_status_client, timeout)
        return json.loads(reply.message).get("timing")

    def hold_start(self, seconds: float, timeout: float = 30.0) -> list[dict]:
        """Go to the movement's start and hold it there (/dmp/goto_start motions, each its
        minimum duration and settle time once there) until ``seconds`` s of ticks are covered;
        the motions' /torque/health records ([] where no torque node reports them)."""
        healths, covered = [], 0.0
        while covered < seconds:
            health = self.movement_health(self._goto_start(timeout)["motion_id"])
            if health is None:
                return healths
            healths.append(health)
            covered += (health["last_stamp_ns"] - health["first_stamp_ns"]) * 1e-9
        return healths

    def _pause(self, seconds: float) -> None:
        """Spin for ``seconds`` (messages keep coming in)."""
        resume = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= resume, seconds + 1.0, "a pause before asking again")

    def _wait_service(self, client, seconds: float) -> bool:
        try:
            self.spin_until(client.service_is_ready, seconds, client.srv_name)
            return True
        except RobotTimeout:
            return False

    def _wait_done(self, motion_id: int, timeout: float) -> dict:
        def found():
            return any(d["motion_id"] == motion_id for d in self._done)
        self._done_wake = Future()              # completed by _on_done
        try:
            self.spin_until(found, timeout, f"/dmp/done of motion {motion_id}", wake=self._done_wake)
        finally:
            self._done_wake = None
        done = next(d for d in self._done if d["motion_id"] == motion_id)
        self._done = [d for d in self._done if d["motion_id"] != motion_id]
        return done

    def send_weights(self, weights: np.ndarray) -> str:
        """Publish the weights (n_joints, n_basis), or a coupled DMP's weights and gains
        (n_joints, n_basis + 6 n_gain_basis, :func:`ballcup_ros.ros.logic.policy_message.policy_rows`);
        returns their hash as the dmp node computes it."""
        w = np.ascontiguousarray(weights, dtype=np.float64)
        n = len(self.joint_names)
        coupled = w.ndim == 2 and w.shape[0] == n and w.shape[1] > self.n_basis and (w.shape[1] - self.n_basis) % 6 == 0
        if w.shape != (n, self.n_basis) and not coupled:
            raise ValueError(f"weights must have shape ({n}, {self.n_basis}), or ({n}, {self.n_basis} + 6 "
                             f"n_gain_basis) with coupling gains, got {w.shape}")
        self._weights_msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c)
                                        for a, b, c in policy_layout(n, w.shape[1], coupled)]
        self._weights_msg.data = w.ravel().tolist()
        self.weights_pub.publish(self._weights_msg)
        if coupled and np.any(w[:, self.n_basis:]):     # gains all 0 run as the plain DMP
            return policy_hash(w, self._expected)
        return weights_hash(w)

    @property
    def expected_perception(self) -> Optional[np.ndarray]:
        """The expected perception last sent (n_ticks, 6), or None."""
        return self._expected

    def send_expected_perception(self, expected: np.ndarray) -> None:
        """Publish a coupled DMP's expected features (n_ticks, 6) (latched: sent once)."""
        e = np.ascontiguousarray(expected, dtype=np.float64)
        if e.ndim != 2 or e.shape[1] != 6:
            raise ValueError(f"expected perception must have shape (n_ticks, 6), got {e.shape}")
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in expected_layout(*e.shape)]
        msg.data = e.ravel().tolist()
        self.expected_pub.publish(msg)
        self._expected, self._expected_msg = e.copy(), msg

    def run(self, weights: np.ndarray, timeout: float = 60.0, reset_info: Optional[dict] = None) -> EpisodeRecord:
        """One episode with ``weights``: reset, send, start, collect until done (see
        :meth:`_run`), with Python's garbage collector held off until the record is assembled
        (:func:`ballcup_ros.common.gc_pause.collection_paused`) and nothing of the episode's
        messages kept afterwards: their bytes are written to the recorder's bag, if one is
        attached, when the record is assembled (also for a try that failed)."""
        with collection_paused():
            try:
                return self._run(weights, timeout, reset_info)
            finally:
                self._forget_messages()

    def _forget_messages(self) -> None:
        """Write the episode's bytes to the bag and drop its messages (the record holds
        arrays); keep the last state."""
        self.flush_recording()
        if self._js:
            self._last_js = self._js[-1]
            self._js.clear()
        for buf in (*self._decoded.values(), *self._arrivals.values()):
            buf.clear()

    def _run(self, weights: np.ndarray, timeout: float = 60.0, reset_info: Optional[dict] = None) -> EpisodeRecord:
        """One episode with ``weights``: reset, send, start, collect until done.

        ``reset_info``: what :meth:`reset` returned when the caller has just brought the robot to
        the start itself (the first try then starts from there; a retry resets again).

        Raises
        ------
        RobotLost
            No /joint_states for ``data_timeout`` s during the movement (the motion is
            stopped with /dmp/stop where the dmp node still answers).
        RobotTimeout, RobotError
            The robot did not answer, or not as expected.
        TrajectoryRejected
            The dmp node refused the movement (a limit); the robot did not move.
        """
        stale, stateless_until = 0, time.monotonic() + self.no_state_wait
        while True:
            if reset_info is None:
                reset_info = self.reset()
            digest = self.send_weights(weights)
            try:
                start_info = self._start_with(digest, timeout=5.0)
            except _DmpWithoutState:
                # the dmp node's subscription has not matched the robot's publisher yet (or missed
                # the reset's state): a lockstep sim publishes its state again at the next reset
                if time.monotonic() > stateless_until:
                    raise RobotError(f"/dmp/start refused for {self.no_state_wait:g} s: the dmp node has "
                                     "had no /joint_states (is its qos.joint_states the driver's?)") from None
                self.faults["stateless_starts"] += 1
                self._pause(0.1)
                reset_info = None if self.has_sim_reset else reset_info
                continue
            expected = reset_info.get("episode_start_ns")
            first = start_info["first_stamp_ns"]
            # DDS does not order the reset state and the /dmp/start request: the dmp node may
            # start on an older state (e.g. a dead sim's last one). Its first state must be the
            # reset's (lockstep) or a little later (realtime: the sim runs on): else stop, restart
            if expected is None or expected <= first <= expected + STALE_START_NS or stale == 2:
                break
            stale += 1
            reset_info = None
            self.faults["stale_starts"] += 1
            if self.stop_motion():
                try:
                    self._wait_done(start_info["motion_id"], 2.0)
                except RobotTimeout:
                    pass
        self._check_catch(start_info)
        self.js_silence.arm()
        self._watching = True
        try:
            done = self._wait_done(start_info["motion_id"], timeout)
            if "aborted" in done:
                raise RobotError(f"the dmp node aborted the movement: {done['aborted']}")
            # the state the last command produced: the first one stamped after the last answered
            done_last = done["last_stamp_ns"]
            self.spin_until(lambda: self.newest_js_ns > done_last, 5.0, "the final state of the episode")
            last = min(ns for ns, _ in self._js if ns > done_last)
            health = self.movement_health(start_info["motion_id"])
        except RobotError:
            self._watching = False
            self.stop_motion()
            raise
        finally:
            self._watching = False
        self._decode_raw()
        try:
            return self._record(done["first_stamp_ns"], last,
                                dict(reset=reset_info, start=start_info, done=done, health=health))
        except StreamFault as exc:
            raise RobotError(f"episode data unusable: {exc}") from None

    def _check_catch(self, start_info: dict) -> None:
        """StartRefused (the movement stopped at once) when the dmp node runs another catch than
        :attr:`expected_catch`: the policy learned is the DMP *and* its catch."""
        if self.expected_catch is None:
            return
        want = catch_hash(self.expected_catch)
        got = start_info.get("catch", catch_hash(catch_settings("none")))   # a dmp node without catch.*
        if got != want:
            self.stop_motion()
            raise StartRefused(f"the dmp node runs another catch ({got}) than this learner ({want}: catch.mode "
                               f"{self.expected_catch.mode}); start the dmp node with the learner's catch.* "
                               "parameters")

    def stop_motion(self, timeout: float = 1.0) -> bool:
        """Abort the dmp node's active motion (/dmp/stop), best effort; True when one was stopped."""
        try:
            if not self.stop_client.service_is_ready():
                return False
            reply = self.call(self.stop_client, timeout)
        except (RobotTimeout, RobotError):
            return False
        if reply.success:
            self.faults["stopped_motions"] += 1
        return bool(reply.success)

    def _start_with(self, digest: str, timeout: float) -> dict:
        """Call /dmp/start until the dmp node runs the weights with ``digest`` (not stale ones).

        A movement under another name (our weights not there yet, or another publisher of
        /dmp/weights or /dmp/expected_perception on this domain - a second learner, a leftover
        process - whose latched message reached the dmp node after ours) is let run out; ours are
        published again and the start asked again, three times at most; ``timeout`` s of
        asking, the foreign movements' time not counted."""
        deadline = time.monotonic() + timeout
        foreign = 0
        while True:
            # let the latched weights arrive before asking
            self.executor.spin_once(timeout_sec=0.0)
            reply = self.call(self.start_client)
            if not reply.success:
                refused = _refusal(reply.message)
                if refused is None and reply.message == NO_STATE_YET:
                    raise _DmpWithoutState(reply.message)
                if refused is None and reply.message.startswith(START_NO_EXPECTED_YET) and time.monotonic() < deadline:
                    self.executor.spin_once(timeout_sec=0.05)   # the latched perception is on its way
                    continue
                if refused is None and reply.message.startswith(START_NO_CATCH):
                    raise StartRefused(f"/dmp/start refused: {reply.message}")
                if refused is None and reply.message.startswith(START_NO_PERCEPTION):
                    raise StartRefused(f"/dmp/start refused: {reply.message}; run the dmp node with "
                                       "coupling.perception:=true to learn a coupled DMP")
                if refused is None:
                    raise RobotError(f"/dmp/start failed: {reply.message}")
                if refused.get("weights_hash") == digest:
                    raise TrajectoryRejected([Violation(**v) for v in refused.get("violations", [])])
                if time.monotonic() > deadline:   # refused stale weights, ours never came
                    raise RobotError(f"/dmp/start refused weights {refused.get('weights_hash')}, "
                                     f"ours ({digest}) did not arrive{self.other_publishers()}")
                self.executor.spin_once(timeout_sec=0.05)
                continue
            info = json.loads(reply.message)
            if info["weights_hash"] == digest:
                return info
            foreign += 1
            self.faults["foreign_movements"] += 1
            waited = time.monotonic()
            self._wait_done(info["motion_id"], 60.0)
            deadline += time.monotonic() - waited
            if foreign == 3 or time.monotonic() > deadline:
                raise RobotError(f"/dmp/start runs weights {info['weights_hash']}, not {digest}"
                                 + self.other_publishers())
            self._publish_again()

    def _publish_again(self) -> None:
        """Publish the last expected perception and weights once more (latched: the dmp node
        keeps the newest it received)."""
        if self._expected_msg is not None:
            self.expected_pub.publish(self._expected_msg)
        self.weights_pub.publish(self._weights_msg)

    def other_publishers(self) -> str:
        """Who else publishes the dmp node's latched inputs on this domain ('' when nobody)."""
        found = []
        for topic in (DMP_WEIGHTS, DMP_EXPECTED_PERCEPTION):
            infos = self.node.get_publishers_info_by_topic(self.node.resolve_topic_name(topic))
            if len(infos) > 1:      # ours is one of them
                names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos})
                found.append(f"{len(infos)} publishers of {topic} ({', '.join(names)})")
        if not found:
            return ""
        return "; " + ", ".join(found) + ": is another learner or client running on this ROS_DOMAIN_ID?"

    def _record(self, first_ns: int, last_ns: int, info: dict) -> EpisodeRecord:
        """The episode from ``first_ns`` to ``last_ns`` (stamps of its first and last joint
        states) assembled by time (:func:`ballcup_ros.task.timeline.assemble_record`): the
        joint states' stamps are the time line, ball, cup and reference are resampled onto it.

        Raises StreamFault for stamps running backwards or a stream without samples."""
        js_all = Stream("joint_states", [ns for ns, _ in self._js], np.arange(len(self._js))[:, None])
        check_monotonic(js_all, first_ns)
        js = js_all.window(first_ns, last_ns)
        q, qd, eff = self._joint_arrays([self._js[int(i)][1] for i in js.values[:, 0]])
        ball, cup, refs = (self._decoded[k] for k in ("ball", "cup", "ref"))
        if not ball:
            raise StreamFault(f"no ball poses in the episode (is the motion capture publishing on "
                              f"{self.node.resolve_topic_name(BALL_POSE)}, with a QoS this subscription "
                              f"matches: {self.sensor_qos_names()}?)")
        if self.cup_source == "mocap" and not cup:
            raise StreamFault(f"no cup poses in the episode on {self.node.resolve_topic_name(CUP_POSE)} "
                              "(cup_source:=kinematics takes the cup from the measured joints)")
        info.update(transport="ros", first_stamp_ns=first_ns, last_stamp_ns=last_ns,
                    rejected_samples={k: v - self._faults_at_reset.get(k, 0) for k, v in self.faults.items()
                                      if k.startswith("rejected_")})
        info["clock_skew"] = self._clock_skew(first_ns, last_ns, use_cup=self.cup_source != "kinematics")
        return assemble_record(
            js.stamps, q, qd, eff,
            ball=Stream("ball", [ns for ns, _ in ball], pose_rows([m.position for _, m in ball])),
            cup=None if self.cup_source == "kinematics" else Stream(
                "cup", [ns for ns, _ in cup], pose_rows([m.position for _, m in cup],
                                                       [m.orientation for _, m in cup])),
            refs=Stream("ref", [ns for ns, _ in refs], np.array([m.positions for _, m in refs])
                        .reshape(-1, len(self.joint_names))),
            first_ns=first_ns, last_ns=last_ns, period_ns=self.dt_ns, max_age_ns=self.max_age_ns,
            cup_from_q=self.cup_from_q, info=info, since_ns=info.get("reset", {}).get("episode_start_ns"))

    def _clock_skew(self, first_ns: int, last_ns: int, use_cup: bool) -> dict:
        """How far (s) each pose stream's stamps run ahead of the joint states' clock: the median
        of (arrival - stamp) of the joint states minus that of the poses, over the episode (minus
        the latency difference, a few ms, when both are stamped on one time base). StreamFault beyond
        ``max_clock_skew``: the poses would be lined up with the wrong joint states."""
        def median_offset(stamps, arrivals):
            st, ar = np.asarray(stamps, dtype=np.int64), np.asarray(arrivals, dtype=np.int64)
            inside = (st >= first_ns) & (st <= last_ns)
            return float(np.median(ar[inside] - st[inside])) if inside.any() else None
        js = median_offset([ns for ns, _ in self._js], self._arrivals["joint_states"])
        out = {}
        for key in ("ball", "cup") if use_cup else ("ball",):
            offset = median_offset([ns for ns, _ in self._decoded[key]], self._arrivals[key])
            if js is None or offset is None:
                continue
            skew = js - offset                  # > 0: the poses' stamps run ahead
            out[key] = round(skew * 1e-9, 6)
            if abs(skew) > self.max_clock_skew_ns:
                raise StreamFault(
                    f"the {key} poses' stamps are {skew * 1e-9:+.3f} s off the joint states' clock "
                    f"(median arrival minus stamp, beyond max_clock_skew {self.max_clock_skew_ns * 1e-9} s): "
                    "stamp motion capture and joint states on one time base (synchronise the hosts' "
                    "clocks, e.g. with chrony, or stamp with the same host's clock)")
        return out

    def start_observation(self, timeout: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
        """The robot's state now, after :meth:`reset`: the latest joint positions (n_joints,) rad
        and ball position (3,) m (waits up to ``timeout`` s for a ball pose since the reset)."""
        def ball_seen():
            self._decode_raw()
            return bool(self._decoded["ball"])
        self.spin_until(lambda: self.latest_js_ns is not None and bool(self._js), timeout, "/joint_states")
        self.spin_until(ball_seen, timeout, "/ball/pose")
        q, _ = self._mapper(self._js[-1][1].name, self._js[-1][1].position, self._js[-1][1].velocity)
        return np.asarray(q, dtype=float), np.array(self._decoded["ball"][-1][1].position, dtype=float)

    def latest_state(self) -> Optional[JointSample]:
        """The last accepted /joint_states (since the last reset, or the last of the last
        episode), or None: its stamp and fields (``name``, ``position``, ``velocity``,
        ``effort``)."""
        self._decode_states()
        if self._js:
            return self._js[-1][1]
        return self._last_js[1] if self._last_js is not None else None

    def sensor_qos_names(self) -> dict:
        """``{topic: why}`` of the QoS each sensor topic is subscribed with."""
        return {t: why for t, (_, why) in self.sensor_qos.items()}

    def _joint_arrays(self, msgs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, qd, eff = [], [], []
        n = len(self.joint_names)
        for m in msgs:
            a, b = self._mapper(m.name, m.position, m.velocity)
            q.append(a)
            qd.append(b)
            e = np.asarray(m.effort, dtype=float)
            eff.append(e[self._mapper._index] if e.size == len(m.name) else np.full(n, np.nan))
        return np.array(q), np.array(qd), np.array(eff)



def _refusal(message: str) -> Optional[dict]:
    """The JSON of a /dmp/start refusal for a limit ({"rejected": true, ...}), else None."""
    try:
        data = json.loads(message)
    except ValueError:
        return None
    return data if isinstance(data, dict) and data.get("rejected") is True else None
