"""Fault injection over the real graph: bad input on every subscribed topic (table-driven, one
graph), bad values of every parameter of every node, unsafe movements refused, limits held.

Each row of a table is one fault; the tests report how many they injected into the session's
figures (``ballcup_ros figures`` at the end of the run, copied into docs/reliability.md).
"""
import json
import math
import re
import time

import numpy as np
import pytest

from ballcup_ros.motion.dmp import DMP
from ballcup_ros.task.episode import DirectRobot
from ballcup_ros.robot.description import joint_limits

from _graph import ComposedGraph, dmp_file, graph, swing_dmp  # noqa: F401 (fixtures)

pytestmark = pytest.mark.ros

NAMES = [f"wam_j{i}" for i in range(1, 8)]
NAN, INF = float("nan"), float("inf")


# -- messages of every subscribed topic ---------------------------------------------------------

def _js(names=NAMES, pos=None, vel=None, stamp_ns=None):
    from sensor_msgs.msg import JointState
    n = len(names)
    msg = JointState(name=list(names), position=[0.1] * n if pos is None else list(pos),
                     velocity=[0.0] * n if vel is None else list(vel))
    if stamp_ns is not None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def _ref(pos=None, vel=None, acc=None, names=(), n_points=1, stamp_ns=None):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    pts = [JointTrajectoryPoint(positions=[0.1] * 7 if pos is None else list(pos),
                                velocities=[0.0] * 7 if vel is None else list(vel),
                                accelerations=[0.0] * 7 if acc is None else list(acc))
           for _ in range(n_points)]
    msg = JointTrajectory(joint_names=list(names), points=pts)
    if stamp_ns is not None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def _weights(values, labels=("joints", "basis"), sizes=(7, 31), offset=0):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray(data=list(values))
    msg.layout.dim = [MultiArrayDimension(label=l, size=s, stride=s) for l, s in zip(labels, sizes)]
    msg.layout.data_offset = offset
    return msg


def _cmd(values):
    from std_msgs.msg import Float64MultiArray
    return Float64MultiArray(data=list(values))


def _pose(x=0.0, w=1.0):
    from geometry_msgs.msg import PoseStamped
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.orientation.w = x, w
    return msg


def _done(text):
    from std_msgs.msg import String
    return String(data=text)


seven = [0.0] * 7
REVERSED = list(reversed(NAMES))

#: (topic, message, {counter: increase}) - counters: "sim.rejected", "torque.<stat>",
#: "dmp.<stat>", "client.<fault>"; every bad /joint_states is seen by torque, dmp and the client
BAD = [
    ("/effort_controller/commands", _cmd([NAN] + seven[1:]), {"sim.rejected": 1}),
    ("/effort_controller/commands", _cmd([INF] * 7), {"sim.rejected": 1}),
    ("/effort_controller/commands", _cmd([-INF] + seven[1:]), {"sim.rejected": 1}),
    ("/effort_controller/commands", _cmd([]), {"sim.rejected": 1}),
    ("/effort_controller/commands", _cmd([0.0] * 3), {"sim.rejected": 1}),
    ("/effort_controller/commands", _cmd([0.0] * 9), {"sim.rejected": 1}),
    *[("/joint_states", msg, {"torque.rejected_states": 1, "dmp.rejected_states": 1,
                              "client.rejected_joint_states": 1}) for msg in (
        _js(pos=[NAN] + seven[1:]),
        _js(vel=[0.0] * 6 + [INF]),
        _js(pos=[-INF] * 7),
        _js(pos=[0.1] * 6),                                      # 7 names, 6 positions
        _js(vel=[0.0] * 8),                                      # 7 names, 8 velocities
        _js(names=[f"joint_{c}" for c in "abcdefg"]),            # unknown joints
        _js(names=NAMES[:6], pos=[0.1] * 6, vel=[0.0] * 6),      # a joint missing
        _js(names=[], pos=[], vel=[]),                           # empty
        _js(names=NAMES[:6] + ["wam_j1"], pos=[0.1] * 7),        # a joint twice, wam_j7 missing
    )],
    # the client records a reference's positions (the record's q_ref): it rejects those too
    *[("/dmp/reference", msg, {"torque.rejected_references": 1, **({"client.rejected_references": 1}
                                                                   if client_rejects else {})})
      for msg, client_rejects in (
        (_ref(pos=[NAN] * 7), True),
        (_ref(vel=[INF] + seven[1:]), False),
        (_ref(acc=[0.0] * 6 + [-INF]), False),
        (_ref(pos=[0.1] * 5), True),
        (_ref(acc=[0.0] * 8), False),
        (_ref(n_points=0), True),
        (_ref(n_points=2), True),
        (_ref(names=[f"joint_{c}" for c in "abcdefg"]), False),
        (_ref(names=NAMES[:6]), False),
    )],
    *[("/dmp/weights", msg, {"dmp.rejected_weights": 1}) for msg in (
        _weights([NAN] + [0.0] * 216),
        _weights([INF] * 217),
        _weights([0.0] * 217, labels=("basis", "joints")),
        _weights([0.0] * 210, sizes=(7, 30)),
        _weights([0.0] * 216),                                   # one value short
        _weights([0.0] * 218, offset=1),
        _weights([0.0] * 217, labels=("joints",), sizes=(7,)),
    )],
    ("/dmp/done", _done("{not json"), {"client.bad_done": 1}),
    ("/dmp/done", _done("[1, 2]"), {"client.bad_done": 1}),
    ("/dmp/done", _done('{"motion_id": "seven"}'), {"client.bad_done": 1}),
]

#: the throttled error each node logs, per topic
LOGGED = ["/effort_controller/commands rejected: non-finite torque",
          "/effort_controller/commands rejected: expected 7 torques",
          "/joint_states rejected: non-finite position or velocity",
          "/joint_states rejected: joints ['wam_j1', 'wam_j2', 'wam_j3', 'wam_j4', 'wam_j5', 'wam_j6', 'wam_j7'] missing",
          "/dmp/reference rejected: non-finite values",
          "/dmp/reference rejected: expected one trajectory point",
          "/dmp/reference rejected: unknown joint names",
          "/dmp/weights rejected: layout must be dims joints=7 x basis=31"]


def _counters(graph):
    out = {"sim.rejected": graph.node("sim").stats["rejected"]}
    out.update({f"torque.{k}": v for k, v in graph.node("torque").stats.items()})
    out.update({f"dmp.{k}": v for k, v in graph.node("dmp").stats.items()})
    graph.robot.decode_pending()        # the client decodes its streams when it looks at them
    out.update({f"client.{k}": v for k, v in graph.robot.faults.items()})
    return out


def _wait(graph, condition, seconds=5.0):
    end = time.monotonic() + seconds
    while not condition() and time.monotonic() < end:
        graph.executor.spin_once(timeout_sec=0.01)
    return condition()


def test_bad_input_on_every_subscribed_topic(graph, dmp_file, capfd, figures):
    """Every row: the right node rejects it and counts it (one throttled error per topic),
    nothing changes; afterwards the graph runs an episode bit for bit like the direct path and
    no non-finite torque ever reached the arm."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    from trajectory_msgs.msg import JointTrajectory

    from ballcup_ros.ros.nodes._ros import qos
    client = graph.client
    types = {"/effort_controller/commands": Float64MultiArray, "/joint_states": JointState,
             "/dmp/reference": JointTrajectory, "/dmp/weights": Float64MultiArray,
             "/dmp/done": String, "/ball/pose": PoseStamped, "/cup/pose": PoseStamped}
    pubs = {t: client.create_publisher(typ, t, qos("latched") if t == "/dmp/weights" else qos("state"))
            for t, typ in types.items()}
    commands = []
    client.create_subscription(Float64MultiArray, "/effort_controller/commands",
                               lambda m: commands.append(np.array(m.data)), qos("stream"))
    graph.spin(0.5)
    dmp_node = graph.node("dmp")
    seq0 = dmp_node.weights_seq
    t0 = time.monotonic()
    for topic, msg, expect in BAD:
        before = _counters(graph)
        pubs[topic].publish(msg)
        ok = _wait(graph, lambda: all(_counters(graph)[k] - before[k] >= n for k, n in expect.items()))
        after = _counters(graph)
        assert ok, (topic, msg, {k: after[k] - before[k] for k in expect})
        changed = {k: after[k] - before[k] for k in after if after[k] != before[k]}
        assert changed == expect, (topic, changed)
    elapsed = time.monotonic() - t0
    assert dmp_node.weights_seq == seq0                     # no bad weights were taken
    err = capfd.readouterr().err
    for text in LOGGED:
        assert text in err, text
    # throttled: at most one line per second per node, topic and kind of fault
    for pattern in (r"\[sim\]: /effort_controller/commands rejected: non-finite",
                    r"\[torque\]: /joint_states rejected: non-finite",
                    r"\[dmp\]: /joint_states rejected: non-finite",
                    r"\[torque\]: /dmp/reference rejected: non-finite",
                    r"\[dmp\]: /dmp/weights rejected: layout"):
        assert 1 <= len(re.findall(pattern, err)) <= 1 + math.ceil(elapsed), pattern
    for name in ("sim", "torque", "dmp"):                    # all still answer
        assert graph.status(f"/{name}/status" if name != "dmp" else "/sim/status")
    # poses with non-finite numbers never enter an episode record
    robot = graph.robot
    before = robot.faults["rejected_poses"]
    pubs["/ball/pose"].publish(_pose(x=NAN))
    pubs["/cup/pose"].publish(_pose(w=INF))
    pubs["/ball/pose"].publish(_pose(x=0.5))
    graph.spin(0.3)
    robot.decode_pending()
    assert robot.faults["rejected_poses"] - before == 2
    assert all(math.isfinite(m.position[0] + m.orientation[3]) for _, m in robot._decoded["ball"])
    # the graph is unchanged: an episode equals the direct path's bit for bit
    dmp = DMP.load(dmp_file)
    rec = robot.run(dmp.weights)
    np.testing.assert_array_equal(rec.q, DirectRobot().run(dmp).q)
    graph.spin(0.2)
    bad_sent = sum(1 for _, m, _ in BAD if isinstance(m, Float64MultiArray) and len(m.data) == 7
                   and not np.all(np.isfinite(m.data)))
    assert sum(1 for c in commands if not np.all(np.isfinite(c))) == bad_sent  # only ours
    assert np.all(np.isfinite(graph.node("sim").sim.data.qpos))
    for pub in pubs.values():
        client.destroy_publisher(pub)
    figures["bad messages injected (topics)"] = len(BAD) + 3


def test_joints_in_another_order_are_mapped_by_name(graph):
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from ballcup_ros.ros.nodes._ros import qos
    client = graph.client
    js_pub = client.create_publisher(JointState, "/joint_states", qos("state"))
    ref_pub = client.create_publisher(JointTrajectory, "/dmp/reference", qos("state"))
    graph.spin(0.3)
    torque, dmp = graph.node("torque"), graph.node("dmp")
    q = np.linspace(0.1, 0.7, 7)
    stamp = 10 ** 15 + 2_000_000                   # far from the sim's stamps
    # reversed, and with an extra joint the arm does not have (a gripper): ignored
    names = REVERSED + ["gripper"]
    js_pub.publish(_js(names=names, pos=list(q[::-1]) + [9.0], vel=[0.0] * 8, stamp_ns=stamp))
    assert _wait(graph, lambda: torque.join.state(stamp) is not None and dmp.latest[0] == stamp)
    np.testing.assert_array_equal(torque.join.state(stamp)[0], q)
    np.testing.assert_array_equal(dmp.latest[2], q)
    ref_pub.publish(_ref(pos=q[::-1], names=REVERSED, stamp_ns=stamp + 2_000_000))
    assert _wait(graph, lambda: torque._ref is not None and torque._ref[0] == stamp + 2_000_000)
    np.testing.assert_array_equal(torque._ref[1], q)
    for pub in (js_pub, ref_pub):
        client.destroy_publisher(pub)


def test_reference_beyond_the_limits_is_stopped_short_of_them(graph):
    from trajectory_msgs.msg import JointTrajectory

    from ballcup_ros.ros.nodes._ros import qos
    lim = joint_limits()
    client = graph.client
    pub = client.create_publisher(JointTrajectory, "/dmp/reference", qos("state"))
    graph.spin(0.3)
    torque = graph.node("torque")
    before = torque.stats["guarded"]
    pos = (lim.lower + lim.upper) / 2
    pos[3] = lim.upper[3] + 0.5
    pos[6] = lim.lower[6] - 2.0
    vel = np.zeros(7)
    vel[0] = 5 * lim.velocity[0]
    stamp = 10 ** 15 + 20_000_000
    pub.publish(_ref(pos=pos, vel=vel, stamp_ns=stamp))
    assert _wait(graph, lambda: torque.stats["guarded"] == before + 1)
    _, q, qd, _ = torque._ref
    assert q[3] == pytest.approx(lim.upper[3] - 0.05) and q[6] == pytest.approx(lim.lower[6] + 0.05)
    assert qd[0] == pytest.approx(lim.velocity[0])
    assert np.all(q >= lim.lower) and np.all(q <= lim.upper)
    client.destroy_publisher(pub)


def test_weights_beyond_the_limits_are_refused_before_the_arm_moves(graph, dmp_file):
    from ballcup_ros.robot.safety import TrajectoryRejected
    dmp = DMP.load(dmp_file)
    sim, node = graph.node("sim"), graph.node("dmp")
    graph.robot.reset()
    steps, refused = sim.stats["steps"], node.stats["rejected_movements"]
    for w in (dmp.weights + 1e6, dmp.weights * 0 + np.r_[[0.0] * 31 * 4, [4000.0] * 31, [0.0] * 62].reshape(7, 31)):
        with pytest.raises(TrajectoryRejected) as info:
            graph.robot.run(w)
        assert info.value.violations and all(v.kind in ("position", "velocity", "torque")
                                             for v in info.value.violations)
    assert node.stats["rejected_movements"] == refused + 2
    assert node.motion is None and sim.stats["steps"] == steps     # the arm never moved
    # the next sound movement runs as before
    rec = graph.robot.run(dmp.weights)
    assert rec.info["gaps"] == {"joint_states": 0, "ball": 0, "cup": 0}


def _weights_at_velocity_fraction(dmp, joint: int, lo: float, hi: float):
    """DMP weights whose reference peaks at a speed between ``lo`` and ``hi`` of ``joint``'s
    URDF velocity limit (the joint's weights scaled, found by bisection)."""
    limit = joint_limits().velocity[joint]
    probe = dmp.copy()

    def peak(scale):
        w = dmp.weights.copy()
        w[joint] *= scale
        probe.weights = w
        return np.abs(probe.rollout()[2][:, joint]).max() / limit, w
    a, b = 1.0, 1.0
    while peak(b)[0] < hi:
        b *= 1.5
    for _ in range(60):
        m = 0.5 * (a + b)
        ratio, w = peak(m)
        if lo < ratio < hi:
            return w, ratio
        a, b = (m, b) if ratio < lo else (a, m)
    raise AssertionError("no scale found")


def test_a_reference_beyond_the_velocity_margin_is_refused_below_the_limit(graph, dmp_file):
    """velocity_margin 0.9: a movement whose reference reaches 95 % of a joint's velocity limit
    is refused by the dmp node and, before that, by the learner's limit check; the arm never
    moves. (Tracking overshoots on a real arm then stay below the torque node's safety stop.)"""
    from ballcup_ros.robot.description import robot_description
    from ballcup_ros.robot.safety import TrajectoryRejected
    from ballcup_ros.robot.safety import LimitCheck
    dmp = DMP.load(dmp_file)
    w, ratio = _weights_at_velocity_fraction(dmp, 3, 0.92, 0.98)
    with pytest.raises(TrajectoryRejected) as before_start:
        LimitCheck(dmp, robot_description())(w)
    assert ("wam_j4", "velocity") in {(v.joint, v.kind) for v in before_start.value.violations}
    sim, node = graph.node("sim"), graph.node("dmp")
    graph.robot.reset()
    steps, refused = sim.stats["steps"], node.stats["rejected_movements"]
    with pytest.raises(TrajectoryRejected) as at_start:
        graph.robot.run(w)
    worst = max(abs(v.value) for v in at_start.value.violations if v.kind == "velocity")
    assert worst == pytest.approx(ratio * joint_limits().velocity[3], rel=1e-6)
    assert worst < joint_limits().velocity[3]                 # below the URDF limit, above the margin
    assert node.stats["rejected_movements"] == refused + 1 and sim.stats["steps"] == steps
    LimitCheck(dmp, robot_description())(dmp.weights)         # the shipped DMP passes


def test_limits_hold_over_explored_episodes(graph, dmp_file, figures):
    """Episodes explored with ~8x the learner's exploration (about half of such movements
    would pass a limit): every command within the torque limits, every measured position within
    the position limits, the others refused before they moved."""
    from std_msgs.msg import Float64MultiArray

    from ballcup_ros.learning.loop import exploration_sigma
    from ballcup_ros.ros.nodes._ros import qos
    from ballcup_ros.robot.safety import TrajectoryRejected
    lim = joint_limits()
    dmp = DMP.load(dmp_file)
    commands = []
    sub = graph.client.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                           lambda m: commands.append(np.array(m.data)), qos("stream"))
    rng = np.random.default_rng(11)
    sigma = exploration_sigma(dmp, 250.0)
    ran = refused = 0
    worst_pos = np.inf
    for _ in range(16):
        if ran >= 2 and refused >= 1:
            break
        w = dmp.weights + (rng.standard_normal(dmp.n_weights) * sigma).reshape(7, -1)
        try:
            rec = graph.robot.run(w)
        except TrajectoryRejected:
            refused += 1
            continue
        ran += 1
        worst_pos = min(worst_pos, float(np.min(np.minimum(rec.q - lim.lower, lim.upper - rec.q))))
    graph.spin(0.2)
    graph.client.destroy_subscription(sub)
    tau = np.array(commands)
    assert ran >= 1 and refused >= 1 and len(tau) > 0
    assert np.all(np.abs(tau) <= lim.effort + 1e-9)
    assert worst_pos > 0
    figures["limits: explored episodes run / refused"] = f"{ran} / {refused}"
    figures["limits: max |torque| / limit"] = round(float(np.max(np.abs(tau) / lim.effort)), 3)


# -- every parameter of every node ------------------------------------------------------------

def _bad_values(p):
    """Values of the wrong type, non-finite ones and ones outside what ``p`` allows."""
    kind = p.kind
    if kind is float:
        vals = ["fast", NAN, INF, True]
        vals += [v for v in (-1e9, -1e-6, 0.0, 1e9) if p.check is not None and p.check(v) is not None][:2]
    elif kind is int:
        vals = ["many", 1.5]
        vals += [v for v in (-1, -(10 ** 9), 10 ** 9) if p.check is not None and p.check(v) is not None][:2]
    elif kind is bool:
        vals = ["yes", 1]
    elif kind is str:
        vals = [3]
        if p.check is not None:
            vals.append("no-such-value")
    elif kind == "float[]":
        vals = ["x", [0.1, 0.2], [0.0] * 6 + [NAN], [0.0] * 8]
    elif kind == "str[]":
        vals = ["x", ["a", "b"], [f"j{i}" for i in range(7)]]
    else:
        raise AssertionError(kind)
    return vals


def _bad_files(tmp_path):
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("this: [is not a dmp\n")
    six = tmp_path / "six.yaml"
    DMP(6, 10, 1.0, 0.002).save(six)
    unsafe = tmp_path / "unsafe.yaml"
    d = swing_dmp()
    w = d.weights.copy()
    w[3] += 4000.0
    d.weights = w
    d.save(unsafe)
    return [str(tmp_path / "absent.yaml"), str(tmp_path), str(garbage), str(six), str(unsafe)]


def _node_cases(tmp_path):
    from ballcup_ros.robot.dynamics import TORQUE_SCHEMA
    from ballcup_ros.ros.nodes import dmp_node, learner, relay
    from ballcup_ros.sim.config import SIM_SCHEMA
    files = _bad_files(tmp_path)
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    extra = {
        "dmp_file": files,
        "output_dir": [str(a_file), str(a_file / "below")],
        "input_topic": ["no_slash", "/bad topic"],
        "output_topic": ["no_slash"],
        "start_posture": [[10.0] * 7],
        "joint_names": [list(reversed(NAMES))],
        "physics_timestep": [0.0015],
    }
    cases = []
    for node, schema in (("sim", SIM_SCHEMA), ("torque", TORQUE_SCHEMA), ("dmp", dmp_node.SCHEMA),
                         ("learner", learner.SCHEMA), ("relay", relay.SCHEMA)):
        for p in schema:
            for v in _bad_values(p) + extra.get(p.name, []):
                if p.name == "dmp_file" and p.kind is str and v == 3:
                    continue
                cases.append((node, p.name, v))
        cases.append((node, "no_such_parameter", 1.0))
    return cases


def _make(node, ctx, overrides):
    from ballcup_ros.ros.nodes import dmp_node, learner, relay, sim_node, torque_node
    kw = {"context": ctx, "parameter_overrides": overrides}
    if node == "learner":
        import rclpy
        n = rclpy.create_node("learner", **kw)
        try:
            return learner.validate_parameters(n)
        finally:
            n.destroy_node()
    make = {"sim": sim_node.make_node, "torque": torque_node.make_node, "dmp": dmp_node.make_node,
            "relay": relay.make_node}[node]
    made = make(**kw)
    made.destroy_node()
    return made


def test_every_parameter_rejects_bad_values_naming_it(tmp_path, figures):
    """Each node refuses each bad value at construction, before any publisher exists, with a
    ParameterError naming the parameter, the value and what is allowed."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from ballcup_ros.common.params import ParameterError
    ctx = Context()
    rclpy.init(args=[], context=ctx)
    cases = _node_cases(tmp_path)
    accepted = []
    try:
        for node, name, value in cases:
            try:
                override = Parameter(name, value=value)
            except (TypeError, ValueError):       # rclpy itself refuses it (a mixed list)
                continue
            try:
                _make(node, ctx, [override])
            except ParameterError as exc:
                assert exc.name == name, (node, name, value, str(exc))
                assert "expected" in str(exc) and repr(exc.value)[:20] in str(exc)
                continue
            accepted.append((node, name, value))
    finally:
        rclpy.try_shutdown(context=ctx)
    assert accepted == []
    figures["bad parameter values tried"] = len(cases)


@pytest.mark.parametrize("exe, args, name", [
    ("relay", ["-p", "drop:=1.5"], "drop"),
    ("relay", ["-p", "input_topic:=/joint_states"], "output_topic"),
    ("learner", ["-p", "gap_limit:=-1.0"], "gap_limit"),
    ("sim", ["--params-file", "/nonexistent/sim.yaml"], "params_file"),
    ("dmp", ["-p", "dmp_file:=GARBAGE"], "dmp_file"),
])
def test_bad_parameter_stops_the_executable_with_status_2(spawn, tmp_path, exe, args, name):
    import sys
    args = [a.replace("GARBAGE", str(tmp_path / "g.yaml")) for a in args]
    (tmp_path / "g.yaml").write_text("{]")
    child = spawn.run([sys.executable, "-m", "ballcup_ros", exe, "--ros-args", *args,
                       *(["-p", f"output_dir:={tmp_path / 'runs'}"] if exe == "learner" else [])], timeout=60)
    assert child.returncode == 2, child.output()
    assert f"parameter '{name}'" in child.stderr() and "expected" in child.stderr()
    assert "ready" not in child.stderr() and not (tmp_path / "runs").exists()


# -- 6. a short soak ---------------------------------------------------------------------------

def _bench_soak():
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_soak.py"
    spec = importlib.util.spec_from_file_location("bench_soak", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_short_soak_has_no_failures(free_domain_id, figures):
    """20 episodes direct and 3 over topics (benchmarks/bench_soak.py runs 1000 and 200): none
    fails, none is aborted, memory stays within a generous bound."""
    soak = _bench_soak()
    direct = soak.soak_direct(20)
    topics = soak.soak_topics(3, domain_id=free_domain_id)
    for r in (direct, topics):
        assert r["failures"] == [] and r["completed"] == r["episodes"], r["failures"]
        assert r["aborted_tries"] == 0
        assert r["rss_end_mb"] - r["rss_start_mb"] < 300
    figures["short soak (direct, topics): RSS growth [MB]"] = (
        round(direct["rss_end_mb"] - direct["rss_start_mb"], 1), round(topics["rss_end_mb"] - topics["rss_start_mb"], 1))


def test_a_jump_of_the_measured_posture_is_held_where_it_is_not_dragged_back():
    """The realtime torque node holding a posture (the watchdog, no fresh reference) gets a state
    0.3 rad away, as after a simulator's reset: it holds the posture measured now (the torque
    that holds a posture at rest there), never the computed torque that drags the arm back;
    a reference answering a state from before the jump is dropped, a newer one is tracked."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from ballcup_ros.ros.nodes import torque_node
    ctx = Context()
    rclpy.init(args=[], context=ctx)
    try:
        node = torque_node.make_node(context=ctx, parameter_overrides=[Parameter("timing", value="realtime")])
        sent = []
        node._publish = lambda tau: sent.append(node.ctrl.saturate(np.asarray(tau, dtype=float))[0])
        zero = np.zeros(7)
        a = np.array([0.0, 0.5, 0.0, 1.2, 0.0, 0.3, 0.0])
        b = a.copy()
        b[3] -= 0.3
        node._on_reference(_ref(pos=a, stamp_ns=1_000_000))
        for k in range(1, 200):                           # the reference goes stale: the watchdog holds a
            node._on_state(_js(pos=a, stamp_ns=k * 2_000_000))
        hold_a = node.ctrl.saturate(node.ctrl.computed_torque(a, zero, a, zero, zero, saturate=False))[0]
        np.testing.assert_allclose(sent[-1], hold_a)
        node._on_state(_js(pos=b, stamp_ns=400_000_000))   # teleported
        hold_b = node.ctrl.saturate(node.ctrl.computed_torque(b, zero, b, zero, zero, saturate=False))[0]
        drag = node.ctrl.saturate(node.ctrl.computed_torque(b, zero, a, zero, zero, saturate=False))[0]
        np.testing.assert_allclose(sent[-1], hold_b)
        assert np.abs(drag - hold_b).max() > 10.0            # what holding the old posture would send
        assert node.stats["posture_jumps"] == 1
        node._on_reference(_ref(pos=a, stamp_ns=398_000_000))          # answers a state before the jump
        node._on_state(_js(pos=b, stamp_ns=402_000_000))
        np.testing.assert_allclose(sent[-1], hold_b)
        c = b + 0.01
        node._on_reference(_ref(pos=c, stamp_ns=402_000_000))          # the next movement's
        node._on_state(_js(pos=b, stamp_ns=404_000_000))
        track = node.ctrl.saturate(node.ctrl.computed_torque(b, zero, c, zero, zero, saturate=False))[0]
        np.testing.assert_allclose(sent[-1], track)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
