"""Safety limits and data-health checks of the core (no ROS graph): limits against the URDF as
Pinocchio reads it, trajectories that touch a limit at a known joint and time, the reference
guard, rejected movements on the direct path and in the learning loop, gap and silence
detection, the non-finite screen of serialized messages against decoding."""
import math

import numpy as np
import pytest

from ballcup_ros.motion.dmp import DMP
from ballcup_ros.task.episode import DirectRobot, default_dmp
from ballcup_ros.learning.loop import LearningLoop
from ballcup_ros.io.monitor import SilenceDetector, gap_summary, may_hold_nonfinite, may_hold_nonfinite_each
from ballcup_ros.robot.description import joint_limits
from ballcup_ros.robot.safety import (PostureJump, ReferenceGuard, SafetyLimits, StateGuard, TrajectoryRejected,
                                check_dmp, check_trajectory)


@pytest.fixture(scope="module")
def limits():
    return SafetyLimits.from_urdf(margin=0.05)


def test_limits_are_the_urdf_limits_as_pinocchio_reads_them(limits):
    import pinocchio as pin

    from ballcup_ros.common import resources
    model = pin.buildModelFromUrdf(str(resources.urdf_path()))
    np.testing.assert_allclose(limits.lower, model.lowerPositionLimit + 0.05)
    np.testing.assert_allclose(limits.upper, model.upperPositionLimit - 0.05)
    np.testing.assert_allclose(limits.velocity, model.velocityLimit)
    np.testing.assert_allclose(limits.effort, model.effortLimit)
    assert list(limits.names) == [model.names[i] for i in range(1, model.njoints)]


def _line(limits, joint, peak, n=501, dt=0.002):
    """Start posture, joint ``joint`` moving as a half sine up to ``peak`` (rad) at the middle."""
    t = np.arange(n) * dt
    q0 = (limits.lower + limits.upper) / 2
    s = np.sin(np.pi * t / t[-1])
    q = np.tile(q0, (n, 1))
    q[:, joint] = q0[joint] + (peak - q0[joint]) * s
    qd = np.gradient(q, dt, axis=0)
    return t, q, qd


def test_a_trajectory_touching_a_limit_is_named_at_its_joint_and_time(limits):
    j = 3
    t, q, qd = _line(limits, j, limits.upper[j] + 0.01)
    (v,) = [v for v in check_trajectory(t, q, qd, limits) if v.kind == "position"]
    assert v.joint == limits.names[j] and v.limit == limits.upper[j]
    assert v.value == pytest.approx(limits.upper[j] + 0.01)
    assert v.t == pytest.approx(t[-1] / 2)
    t, q, qd = _line(limits, j, limits.upper[j] - 0.01)
    assert [v for v in check_trajectory(t, q, qd, limits) if v.kind == "position"] == []


def test_velocity_limit_analytic(limits):
    # q = A sin(w t): peak speed A w; just above and just below the limit of joint 0
    j, w = 0, 2 * np.pi
    t = np.arange(0, 1.0, 0.001)
    for factor, expect in ((1.01, 1), (0.99, 0)):
        a = factor * limits.velocity[j] / w
        q = np.zeros((len(t), 7))
        qd = np.zeros((len(t), 7))
        q[:, j], qd[:, j] = a * np.sin(w * t), a * w * np.cos(w * t)
        found = [v for v in check_trajectory(t, q, qd, limits) if v.kind == "velocity"]
        assert len(found) == expect


def test_non_finite_reference_is_a_violation(limits):
    t, q, qd = _line(limits, 1, 0.0)
    q[10, 2] = np.nan
    (v,) = check_trajectory(t, q, qd, limits)
    assert v.kind == "non-finite" and v.joint == limits.names[2]


def test_the_shipped_dmp_is_within_every_limit(limits):
    from ballcup_ros.robot.dynamics import InverseDynamics
    check_dmp(default_dmp(), limits, dynamics=InverseDynamics())


def test_weights_that_drive_a_joint_past_its_limit_are_rejected(limits):
    dmp = default_dmp()
    w = dmp.weights.copy()
    w[4] += 3000.0                       # joint 5 (effort limit 5 N m) pushed hard
    dmp.weights = w
    with pytest.raises(TrajectoryRejected) as info:
        check_dmp(dmp, limits)
    assert any(v.joint == "wam_j5" for v in info.value.violations)
    assert "wam_j5" in str(info.value)


def test_feed_forward_torque_limit(limits):
    """A movement within position and velocity limits whose acceleration needs more torque
    than the joint has: rejected only when the dynamics are checked."""
    from ballcup_ros.robot.dynamics import InverseDynamics
    idyn = InverseDynamics()
    n, dt = 1001, 0.002
    t = np.arange(n) * dt
    q = np.tile(limits.lower + (limits.upper - limits.lower) / 2, (n, 1))
    qd, qdd = np.zeros_like(q), np.zeros_like(q)
    j = 6                                   # the wrist's last joint: 2 N m
    qdd[:, j] = 2.5 * limits.effort[j] / 0.0005   # far beyond what its inertia allows
    assert [v for v in check_trajectory(t, q, qd, limits, qdd=qdd)] == []
    kinds = {(v.joint, v.kind) for v in check_trajectory(t, q, qd, limits, qdd=qdd, dynamics=idyn)}
    assert ("wam_j7", "torque") in kinds


def test_reference_guard_stops_short_of_the_limits(limits):
    guard = ReferenceGuard(limits)
    q_ok = (limits.lower + limits.upper) / 2
    zero = np.zeros(7)
    out = guard(q_ok, zero, zero)
    assert out[3] is None and out[0] is q_ok and guard.guarded == 0
    q_bad = q_ok.copy()
    q_bad[1] = limits.upper[1] + 1.0
    q_bad[5] = limits.lower[5] - 1.0
    qd = np.full(7, 0.1)
    qd[0] = 10 * limits.velocity[0]
    qdd = np.ones(7)
    q2, qd2, qdd2, why = guard(q_bad, qd, qdd)
    assert q2[1] == limits.upper[1] and q2[5] == limits.lower[5]
    assert qd2[1] == qd2[5] == 0.0 and qdd2[1] == qdd2[5] == 0.0       # stopped joints stand
    assert qd2[0] == limits.velocity[0] and qdd2[0] == 1.0
    np.testing.assert_array_equal(q2[[0, 2, 3, 4, 6]], q_bad[[0, 2, 3, 4, 6]])
    assert "wam_j2" in why and "wam_j6" in why and "wam_j1 velocity" in why
    assert guard.guarded == 1


def test_direct_robot_refuses_an_unsafe_movement_without_moving(limits):
    robot = DirectRobot()
    dmp = default_dmp()
    w = dmp.weights.copy()
    w[1] += 5000.0
    dmp.weights = w
    robot.sim.reset()
    steps = robot.sim.steps
    with pytest.raises(TrajectoryRejected):
        robot.run(dmp)
    assert robot.sim.steps == steps


class _Robot:
    """The direct path, with a position limit pulled in on joint 1 so that about half of the
    explored movements break it."""

    def __init__(self, limit):
        import dataclasses
        base = SafetyLimits.from_urdf()
        self.inner = DirectRobot(limits=dataclasses.replace(base, upper=np.r_[limit, base.upper[1:]]),
                                 settle_time=0.2)
        self.runs = 0

    def run(self, dmp):
        self.runs += 1
        return self.inner.run(dmp)


def test_rejected_episodes_score_zero_and_are_fed_to_the_optimizer():
    from ballcup_ros.learning.policy_search import make_optimizer
    dmp = DMP(7, 5, 0.4, 0.002)
    dmp.start = dmp.goal = np.array(default_dmp().start)
    t, q, _, _ = dmp.rollout()
    robot = _Robot(limit=float(q[:, 0].max()) + 1e-3)
    sigma = np.zeros(dmp.n_weights)
    sigma[:5] = 200.0                                 # explore joint 1 only
    opt = make_optimizer("power", dmp.weights_flat, np.random.default_rng(3), sigma=sigma, n_best=3)
    told = []
    tell = opt.tell
    opt.tell = lambda p, r: (told.append(r), tell(p, r))[1]
    loop = LearningLoop(robot, dmp, opt, robot.inner.cup_geometry)
    logs = [loop.step() for _ in range(8)]
    rejected = [l for l in logs if l.rejected]
    assert 0 < len(rejected) < len(logs)
    assert all(l.reward == 0.0 and not l.success and "wam_j1" in l.rejected for l in rejected)
    assert len(told) == len(logs) and all(told[i] == 0.0 for i, l in enumerate(logs) if l.rejected)
    assert all(l.attempts == 1 for l in logs)          # a rejection is not retried


def test_gap_summary_analytic():
    dt = 2_000_000
    first, last = 10 * dt, 30 * dt                     # 21 ticks
    present = [first + k * dt for k in range(21) if k not in (5, 6, 7, 12)]
    g = gap_summary(present, first, last, dt)
    assert g.missing == 4
    assert g.max_gap == pytest.approx(4 * dt * 1e-9)   # from tick 4 to tick 8
    full = gap_summary([first + k * dt for k in range(21)], first, last, dt)
    assert full.missing == 0 and full.max_gap == pytest.approx(dt * 1e-9)
    assert gap_summary([], first, last, dt).missing == 21


def test_silence_detector_with_an_injected_clock():
    now = [100.0]
    det = SilenceDetector(0.5, clock=lambda: now[0])
    assert det.silent() and det.silence() == math.inf
    det.note()
    now[0] += 0.4
    assert not det.silent()
    now[0] += 0.2
    assert det.silent() and det.silence() == pytest.approx(0.6)
    det.arm()
    assert not det.silent() and det.count == 1


def test_silence_detector_fed_by_a_message_counter():
    """A callback only counts; a look that sees the counter changed is a message at that time."""
    now = [10.0]
    det = SilenceDetector(0.5, clock=lambda: now[0])
    det.observe(0)                              # nothing yet: still never heard
    assert det.silent() and det.silence() == math.inf
    det.observe(3)
    now[0] += 0.4
    det.observe(3)                              # no new message: silence goes on
    assert not det.silent()
    now[0] += 0.2
    det.observe(3)
    assert det.silent() and det.silence() == pytest.approx(0.6)
    det.observe(4)
    assert not det.silent() and det.count == 2


def _messages():
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    names = [f"wam_j{i}" for i in range(1, 8)]
    js = JointState(name=names, position=[0.1] * 7, velocity=[-0.2] * 7, effort=[3.0] * 7)
    js.header.frame_id = "base"
    pose = PoseStamped()
    pose.header.frame_id = "world"
    pose.pose.orientation.w = 1.0
    ref = JointTrajectory(joint_names=names, points=[JointTrajectoryPoint(
        positions=[0.5] * 7, velocities=[0.0] * 7, accelerations=[1.0] * 7)])
    cmd = Float64MultiArray(data=[1.0] * 7)
    w = Float64MultiArray(data=[2.0] * 14)
    w.layout.dim = [MultiArrayDimension(label="joints", size=7, stride=14),
                    MultiArrayDimension(label="basis", size=2, stride=2)]
    return [js, pose, ref, cmd, w]


def _float_slots(msg, path=()):
    """(path, setter) of every float in ``msg``."""
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if isinstance(value, float):
            yield path + (name,), (lambda m, n=name: m), name
        elif hasattr(value, "get_fields_and_field_types"):
            yield from ((p, (lambda m, n=name, g=g: g(getattr(m, n))), leaf)
                        for p, g, leaf in _float_slots(value, path + (name,)))
        elif name == "points":
            for i in range(len(value)):
                yield from ((p, (lambda m, i=i, g=g: g(m.points[i])), leaf)
                            for p, g, leaf in _float_slots(value[i], path + (name, i)))
        else:
            try:
                n = len(value)
            except TypeError:
                continue
            if n and isinstance(value[0], float):
                for i in range(n):
                    yield path + (name, i), (lambda m: m), (name, i)


def _zero_padding(data: bytes, cls) -> bytes:
    """``data`` (a serialized ``cls``) with its padding bytes set to 0.

    rclpy's serializer writes no padding: the alignment bytes of CDR hold whatever the buffer
    held before (heap leftovers - the bits of an earlier message's NaN among them). A byte is
    padding when flipping it leaves the decoded message as it was; no layout is written down."""
    from rclpy.serialization import deserialize_message
    original = deserialize_message(data, cls)
    out = bytearray(data)
    for i in range(4, len(data)):
        flipped = bytearray(data)
        flipped[i] ^= 0xFF
        try:
            same = deserialize_message(bytes(flipped), cls) == original
        except Exception:  # noqa: BLE001 - a length or a header byte: not padding
            same = False
        if same:
            out[i] = 0
    return bytes(out)


def _serialized_after_nan(msg) -> list[bytes]:
    """``msg`` serialized right after (and so into the freed buffer of) a message of NaNs of
    each size near its own, as earlier tests of the suite leave them: one result per size."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray
    n = len(serialize_message(msg)) // 8
    out = []
    for size in range(max(1, n - 8), n + 8):
        serialize_message(Float64MultiArray(data=[float("nan")] * size))
        out.append(serialize_message(msg))
    return out


def test_nonfinite_screen_never_misses_and_decoding_confirms():
    """A NaN or inf in any float slot of every recorded message type is flagged by the cheap
    screen; the clean messages are not (their padding zeroed: rclpy leaves it as the buffer
    held it); decoding (message_is_finite) agrees on all."""
    import copy

    from rclpy.serialization import deserialize_message, serialize_message

    from ballcup_ros.ros.nodes._ros import message_is_finite
    tried = 0
    for clean in _messages():
        data = serialize_message(clean)
        assert not may_hold_nonfinite(_zero_padding(data, type(clean))), type(clean).__name__
        assert message_is_finite(deserialize_message(data, type(clean)))
        for path, owner_of, leaf in list(_float_slots(clean)):
            for bad in (float("nan"), float("inf"), -float("inf")):
                msg = copy.deepcopy(clean)
                owner = owner_of(msg)
                if isinstance(leaf, tuple):
                    arr = list(getattr(owner, leaf[0]))
                    arr[leaf[1]] = bad
                    setattr(owner, leaf[0], arr)
                else:
                    setattr(owner, leaf, bad)
                data = serialize_message(msg)
                assert may_hold_nonfinite(data), (type(clean).__name__, path)
                assert not message_is_finite(deserialize_message(data, type(clean))), path
                tried += 1
    assert tried > 100


def test_padding_left_by_the_serializer_holds_what_the_buffer_held():
    """The cause of a clean message flagged in the suite's order: serialized after a buffer of
    NaNs was freed, the clean JointState's alignment padding holds NaN bits, so the screen says
    'maybe' - which it may (a True is confirmed by decoding) - while the same message with its
    padding zeroed screens clean."""
    from rclpy.serialization import deserialize_message

    from ballcup_ros.ros.nodes._ros import message_is_finite
    clean = _messages()[0]
    flagged = 0
    for data in _serialized_after_nan(clean):
        flagged += may_hold_nonfinite(data)
        assert message_is_finite(deserialize_message(data, type(clean)))
        assert not may_hold_nonfinite(_zero_padding(data, type(clean)))
    assert flagged > 0


@pytest.mark.ros
def test_the_recorder_keeps_a_clean_message_whose_padding_holds_nan_bits(tmp_path):
    """A clean message the screen flags for its padding is decoded, found finite and written:
    the recorder drops only what decoding confirms."""
    import rclpy
    from rclpy.context import Context
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions

    from ballcup_ros.io.bag import BagReader, BagWriter
    from ballcup_ros.ros.recording import TopicRecorder
    clean = _messages()[0]
    data = next(d for d in _serialized_after_nan(clean) if may_hold_nonfinite(d))
    with_nan = _messages()[0]
    with_nan.position = [float("nan")] + [0.1] * 6
    bad = serialize_message(with_nan)
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("padding_probe", context=ctx)
        writer = BagWriter(tmp_path / "bag")
        recorder = TopicRecorder(node, {"/joint_states": "sensor_msgs/msg/JointState"}, lambda: 0,
                                 writer=writer, deferred=True)
        written = recorder.write_batches({"/joint_states": [(1, data), (2, bad)]}, lambda a: a)
        writer.close()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert written == 1 and recorder.dropped == {"/joint_states": 1}
    assert BagReader(tmp_path / "bag").message_count("/joint_states") == 1


def test_batch_screen_answers_as_the_single_message_screen():
    """may_hold_nonfinite_each over a recorder's batch (several types and lengths, clean and
    with NaN/inf in any slot, a big-endian and a non-CDR header, a too short message) flags
    exactly what may_hold_nonfinite flags message by message."""
    import copy

    from rclpy.serialization import serialize_message
    batch = []
    for clean in _messages():
        batch.append(serialize_message(clean))
        for k, (path, owner_of, leaf) in enumerate(_float_slots(clean)):
            if k % 3:
                continue
            msg = copy.deepcopy(clean)
            owner = owner_of(msg)
            if isinstance(leaf, tuple):
                arr = list(getattr(owner, leaf[0]))
                arr[leaf[1]] = float("nan") if k % 2 else -float("inf")
                setattr(owner, leaf[0], arr)
            else:
                setattr(owner, leaf, float("inf"))
            batch.append(serialize_message(msg))
            batch.append(serialize_message(clean))
    big_nan = b"\x00\x00\x00\x00" + b"\x7f\xf8" + b"\x00" * 6
    big_clean = b"\x00\x00\x00\x00" + b"\x3f\xf0" + b"\x00" * 6
    batch += [big_nan, big_clean, b"\x00\x03\x00\x00" + b"\x00" * 8, b"\x00\x01"]
    expected = np.array([may_hold_nonfinite(d) for d in batch])
    assert expected.sum() > 10 and (~expected).sum() > 10
    np.testing.assert_array_equal(may_hold_nonfinite_each(batch), expected)
    assert may_hold_nonfinite_each([]).shape == (0,)


def test_state_guard_trips_beyond_a_limit_and_resumes_at_rest_inside(limits):
    guard = StateGuard(limits, resume_fraction=0.1)
    urdf = joint_limits()
    q = (urdf.lower + urdf.upper) / 2
    slow = np.zeros(7)
    assert guard(q, slow) is None
    fast = slow.copy()
    fast[2] = 1.01 * urdf.velocity[2]
    assert "wam_j3 speed" in guard(q, fast) and guard.trips == 1
    half = slow.copy()
    half[2] = 0.5 * urdf.velocity[2]
    assert guard(q, half) is not None                    # still moving: stays tripped
    assert guard(q, slow) is None                        # at rest inside: resumes
    out = q.copy()
    out[3] = urdf.upper[3] + 0.01
    assert "wam_j4 position" in guard(out, slow)
    assert guard(out, slow) is not None and guard.trips == 2   # at rest, but outside
    assert guard(q, slow) is None


def test_posture_jump_tells_a_teleport_from_the_fastest_motion_within_the_limits(limits):
    """A state that moved each joint at twice its velocity limit over the time since the last
    one is still motion; 0.1 rad in 2 ms on the slowest joint (25 x its limit) is a jump;
    a lost state (10 ms) allows ten times the displacement."""
    jump = PostureJump(limits)
    q = np.zeros(7)
    assert not jump(0, q)                                   # the first state: nothing to compare
    fast = q + 1.9 * limits.velocity * 0.002                # just under 2 x the limit for 2 ms
    assert not jump(2_000_000, fast)
    moved = fast.copy()
    moved[1] += 0.1
    assert jump(4_000_000, moved)
    assert not jump(14_000_000, moved + 1.9 * limits.velocity * 0.010)
    assert not jump(16_000_000, moved + 1.9 * limits.velocity * 0.010 + 0.015)   # noise, within tolerance
    with pytest.raises(ValueError, match="tolerance"):
        PostureJump(limits, tolerance=0.0)
