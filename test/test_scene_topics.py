"""The 3D scene of the sim node (/tf, /tf_static, /robot_description, /scene/markers): the frames
are MuJoCo's body poses, and those agree with Pinocchio's forward kinematics of the same URDF;
the markers' geometry; reading the scene leaves the simulation bit for bit as it is; on the
node, every message of the scene is stamped as a /joint_states and the latched ones reach a
subscriber that joins late."""
import json
import time

import numpy as np
import pinocchio as pin
import pytest

from ballcup_ros.common.params import ParameterError
from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.robot.kinematics import CupKinematics
from ballcup_ros.ros import interfaces
from ballcup_ros.sim.config import load_sim_config
from ballcup_ros.sim.scene import Scene, urdf_link_names
from ballcup_ros.sim.simulator import BallCupSim

POSTURE = np.array([0.4, 0.9, -0.6, 1.2, 0.5, -0.7, 1.1])      # rad, away from every zero
DT_NS = 2_000_000


def quat_matrix(xyzw) -> np.ndarray:
    x, y, z, w = xyzw
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


@pytest.fixture(scope="module")
def sim():
    return BallCupSim()


def test_frames_are_every_urdf_link_and_the_cup(sim):
    scene = Scene(sim)
    links = [n for n in urdf_link_names(sim.robot.urdf_path) if n != "world"]
    assert scene.static_frames == ["base_link"]                  # the fixed mount
    assert sorted(scene.static_frames + scene.frames) == sorted(links + ["cup", "cup_rim"])
    assert scene.frames[-2:] == ["cup", "cup_rim"]


def test_frame_poses_are_mujocos_and_pinocchios_forward_kinematics(sim):
    sim.reset(POSTURE)
    scene = Scene(sim)
    pos, quat = scene.frame_poses()
    m, d = sim.model, sim.data
    dyn = InverseDynamics(sim.robot)
    model, data = dyn.model, dyn.model.createData()
    pin.framesForwardKinematics(model, data, POSTURE)
    for name, p, q in zip(scene.frames, pos, quat):
        assert abs(np.linalg.norm(q) - 1) < 1e-12
        if name == "cup_rim":
            ref_p, ref_r = CupKinematics(dyn).pose(POSTURE)
            np.testing.assert_allclose(p, d.site_xpos[m.site("cup_rim").id], atol=1e-15)
        else:
            body = m.body(name).id
            np.testing.assert_array_equal(p, d.xpos[body])           # MuJoCo's, exactly
            np.testing.assert_array_equal(q, d.xquat[body][[1, 2, 3, 0]])
            oMf = data.oMf[model.getFrameId("cup_anchor" if name == "cup" else name)]
            ref_p, ref_r = oMf.translation, oMf.rotation
        np.testing.assert_allclose(p, ref_p, atol=1e-9, err_msg=name)     # Pinocchio against MuJoCo
        np.testing.assert_allclose(quat_matrix(q), ref_r, atol=1e-9, err_msg=name)
    flange = scene.frames.index("flange")
    assert np.linalg.norm(pos[flange] - pos[0]) > 0.5            # a posture that moved the arm
    spos, squat = scene.static_poses()
    np.testing.assert_allclose(spos[0], [0.0, 0.0, 0.84])        # the URDF's mount
    np.testing.assert_allclose(squat[0], [0.0, 0.0, 0.0, 1.0])


def test_markers_geometry_follows_the_state(sim):
    sim.reset()
    scene = Scene(sim)
    tau = InverseDynamics(sim.robot).gravity(sim.q) + 2.0        # it moves and the ball swings
    for _ in range(150):
        sim.step(tau)
    g = scene.markers()
    np.testing.assert_array_equal(g["ball"], sim.ball_pos)         # string end = ball centre
    np.testing.assert_array_equal(g["anchor"], sim.anchor_pos)     # string start = anchor
    assert scene.ball_radius == sim.config["ball"]["radius"]
    cup = sim.cup_geometry
    np.testing.assert_allclose(g["cup_pos"] - sim.anchor_pos, sim.cup_axis * cup.height / 2, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sim.cup_pos - g["cup_pos"]), cup.height / 2, atol=1e-12)
    np.testing.assert_allclose(quat_matrix(g["cup_quat"]), sim.cup_orientation, atol=1e-12)
    pos, _ = scene.frame_poses()
    arm = g["arm"]
    np.testing.assert_array_equal(arm[0], scene.static_poses()[0][0])        # base_link
    np.testing.assert_array_equal(arm[-2], pos[scene.frames.index("flange")])
    np.testing.assert_array_equal(arm[-1], sim.anchor_pos)
    assert len(arm) == len(scene.links) + 1


def test_ball_radius_comes_from_the_configuration():
    assert Scene(BallCupSim({"ball.radius": 0.03})).ball_radius == 0.03


def test_reading_the_scene_leaves_the_simulation_bit_for_bit():
    def run(read):
        sim = BallCupSim({"perturbation.enabled": True, "seed": 4})
        scene, out = Scene(sim), []
        tau = InverseDynamics(sim.robot).gravity(sim.q) + 1.0
        for k in range(300):
            if read and k % 3 == 0:
                scene.frame_poses(), scene.markers()
            sim.step(tau)
            if k == 100:
                sim.reset()
                if read:
                    scene.markers()                     # right after a reset: stale kinematics
            out.append(np.concatenate([sim.q, sim.qd, sim.ball_pos, sim.cup_pos]))
        return np.array(out)
    np.testing.assert_array_equal(run(True), run(False))


def test_the_scene_topics_and_the_rate_parameter():
    i = interfaces
    assert (i.TF, i.TF_STATIC, i.ROBOT_DESCRIPTION, i.SCENE_MARKERS) == (
        "/tf", "/tf_static", "/robot_description", "/scene/markers")
    assert i.TOPIC_TYPES[i.TF] == i.TOPIC_TYPES[i.TF_STATIC] == "tf2_msgs/msg/TFMessage"
    assert i.TOPIC_TYPES[i.SCENE_MARKERS] == "visualization_msgs/msg/MarkerArray"
    assert {i.ROBOT_DESCRIPTION, i.SCENE_MARKERS} <= set(i.RECORDED)
    has_tf = i.message_available("tf2_msgs/msg/TFMessage")
    assert ({i.TF, i.TF_STATIC} <= set(i.RECORDED)) == has_tf
    assert not set(i.STREAMED) & {i.TF, i.TF_STATIC, i.ROBOT_DESCRIPTION, i.SCENE_MARKERS}
    assert set(i.LATCHED) == {i.DMP_WEIGHTS, i.DMP_EXPECTED_PERCEPTION, i.ROBOT_DESCRIPTION} | ({i.TF_STATIC} if has_tf else set())
    for topic in i.RECORDED:                                     # the recorder can subscribe each
        i.message_class(i.TOPIC_TYPES[topic])
    assert load_sim_config()["scene"]["tf_every"] == 10
    assert load_sim_config({"scene.tf_every": 0})["scene"]["tf_every"] == 0
    with pytest.raises(ParameterError, match="scene.tf_every"):
        load_sim_config({"scene.tf_every": -1})


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.ros
def test_the_sim_node_publishes_the_scene_stamped_as_its_joint_states(free_domain_id):
    from _graph import ComposedGraph
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from visualization_msgs.msg import Marker, MarkerArray

    from ballcup_ros.ros.nodes import sim_node
    from ballcup_ros.ros.nodes._ros import qos

    g = ComposedGraph(["-p", "sim:mode:=realtime"], factories=[sim_node.make_node],
                      domain_id=free_domain_id)
    try:
        sim = g.node("sim")
        js, balls, markers, tfs = {}, {}, [], []
        g.client.create_subscription(JointState, "/joint_states",
                                     lambda m: js.__setitem__(stamp_ns(m), m), qos("stream"))
        g.client.create_subscription(PoseStamped, "/ball/pose",
                                     lambda m: balls.__setitem__(stamp_ns(m), m), qos("stream"))
        g.client.create_subscription(MarkerArray, "/scene/markers", markers.append, qos("stream"))
        if sim_node.TFMessage is not None:
            g.client.create_subscription(sim_node.TFMessage, "/tf", tfs.append, qos("stream"))
        else:
            assert sim.tf_pub is None and sim.tf_static_pub is None
        deadline = time.monotonic() + 8.0
        while len(markers) < 20 and time.monotonic() < deadline:   # looks for listeners every 0.5 s
            g.spin(0.1)
        assert len(markers) >= 20, f"{len(markers)} /scene/markers in 8 s"
        if sim_node.TFMessage is not None:
            assert len(tfs) >= 10

        # a late subscriber still gets the latched robot description (and /tf_static)
        described = []
        g.client.create_subscription(String, "/robot_description", described.append, qos("latched"))
        statics = []
        if sim_node.TFMessage is not None:
            g.client.create_subscription(sim_node.TFMessage, "/tf_static", statics.append, qos("latched"))
        deadline = time.monotonic() + 5.0
        while not described and time.monotonic() < deadline:
            g.spin(0.05)
        assert len(described) == 1
        assert described[0].data == open(sim.sim.robot.urdf_path, encoding="utf-8").read()
        assert "<robot" in described[0].data

        stamps = [stamp_ns(msg.markers[0]) for msg in markers]
        assert set(stamps) <= set(js), "a marker stamp that no /joint_states has"
        assert set(np.diff(stamps)) == {10 * DT_NS}                  # every scene.tf_every = 10 ticks
        radius = sim.sim.config["ball"]["radius"]
        for msg in markers[-5:]:
            cup, ball, string, arm = msg.markers
            assert [m.id for m in msg.markers] == [0, 1, 2, 3]
            assert [m.type for m in msg.markers] == [Marker.CYLINDER, Marker.SPHERE, Marker.LINE_LIST,
                                                      Marker.LINE_STRIP]
            assert {m.header.frame_id for m in msg.markers} == {"world"}
            assert len({stamp_ns(m) for m in msg.markers}) == 1
            assert ball.scale.x == ball.scale.y == ball.scale.z == 2 * radius
            p = balls[stamp_ns(ball)].pose.position                    # /ball/pose of that step
            centre = [p.x, p.y, p.z]
            assert [ball.pose.position.x, ball.pose.position.y, ball.pose.position.z] == centre
            assert [string.points[1].x, string.points[1].y, string.points[1].z] == centre
            anchor = string.points[0]
            assert abs(np.linalg.norm(np.subtract(centre, [anchor.x, anchor.y, anchor.z])) - 0.40) < 2e-3
            assert len(arm.points) == len(sim.scene.links) + 1

        if sim_node.TFMessage is not None:
            assert len(statics) == 1 and [t.child_frame_id for t in statics[0].transforms] == ["base_link"]
            for msg in tfs[-5:]:
                assert [t.child_frame_id for t in msg.transforms] == sim.scene.frames
                assert {t.header.frame_id for t in msg.transforms} == {"world"}
                assert {stamp_ns(t) for t in msg.transforms} <= set(js)
    finally:
        g.close()


@pytest.mark.ros
def test_no_scene_stream_with_tf_every_zero(free_domain_id):
    from _graph import ComposedGraph

    from ballcup_ros.ros.nodes import sim_node

    g = ComposedGraph(["-p", "sim:scene.tf_every:=0"], factories=[sim_node.make_node],
                      domain_id=free_domain_id)
    try:
        sim = g.node("sim")
        assert sim.markers_pub is None and sim.tf_pub is None
        names = dict(g.client.get_topic_names_and_types())
        deadline = time.monotonic() + 3.0
        while "/robot_description" not in names and time.monotonic() < deadline:
            g.spin(0.1)
            names = dict(g.client.get_topic_names_and_types())
        assert "/robot_description" in names and "/scene/markers" not in names
    finally:
        g.close()


@pytest.mark.ros
def test_lockstep_scene_after_a_reset_every_tf_every_steps(free_domain_id):
    from _graph import ComposedGraph
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    from visualization_msgs.msg import MarkerArray

    from ballcup_ros.ros.nodes import sim_node
    from ballcup_ros.ros.nodes._ros import qos

    g = ComposedGraph(["-p", "sim:scene.tf_every:=3"], factories=[sim_node.make_node],
                      domain_id=free_domain_id)
    try:
        js, markers = [], []
        g.client.create_subscription(JointState, "/joint_states", lambda m: js.append(stamp_ns(m)),
                                     qos("stream"))
        g.client.create_subscription(MarkerArray, "/scene/markers",
                                     lambda m: markers.append(stamp_ns(m.markers[0])), qos("stream"))
        commands = g.client.create_publisher(Float64MultiArray, "/effort_controller/commands", qos("state"))
        g.spin(0.5)                                                  # discovery
        start = json.loads(g.robot.call(g.client.create_client(Trigger, "/sim/reset")).message)
        deadline = time.monotonic() + 3.0
        while start["episode_start_ns"] not in markers and time.monotonic() < deadline:
            g.spin(0.02)
        assert start["episode_start_ns"] in markers                  # a reset shows at once
        tau = InverseDynamics().gravity(BallCupSim().q).tolist()
        first = len(js)
        for k in range(12):
            commands.publish(Float64MultiArray(data=tau))
            deadline = time.monotonic() + 2.0
            while len(js) < first + k + 1 and time.monotonic() < deadline:
                g.spin(0.005)
        g.spin(0.1)
        steps = [s for s in js if s > start["episode_start_ns"]]
        assert len(steps) == 12
        after = [s for s in markers if s > start["episode_start_ns"]]
        assert after == steps[2::3]                                  # every 3rd step, its stamp
    finally:
        g.close()


@pytest.mark.ros
def test_tf_is_filled_from_the_scene_with_the_state_stamp(free_domain_id, monkeypatch):
    """The /tf filling on a stand-in publisher: tf2_msgs may be missing (PyPI has no wheel)."""
    import types

    import rclpy
    from rclpy.context import Context

    from ballcup_ros.ros.nodes import sim_node

    sent = []
    ctx = Context()
    rclpy.init(args=["test"], context=ctx, domain_id=free_domain_id)
    try:
        node = sim_node.make_node(context=ctx)
        st = sim_node.ns_to_stamp(7 * DT_NS)
        node._tf_msg = types.SimpleNamespace(transforms=[sim_node._transform(n, st) for n in node.scene.frames])
        node.tf_pub = types.SimpleNamespace(publish=sent.append, get_subscription_count=lambda: 1)
        node.sim.reset(POSTURE)
        stamp = node._publish_state(at_reset=True)
        assert len(sent) == 1
        pos, quat = node.scene.frame_poses()
        for t, p, q in zip(sent[0].transforms, pos, quat):
            assert t.header.frame_id == "world" and stamp_ns(t) == stamp
            tr, r = t.transform.translation, t.transform.rotation
            assert [tr.x, tr.y, tr.z] == p.tolist() and [r.x, r.y, r.z, r.w] == q.tolist()
        assert [t.child_frame_id for t in sent[0].transforms] == node.scene.frames
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
