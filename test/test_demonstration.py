"""The synthetic demonstration: IK reaches the planned cup path, the plan catches on the
planner's (imperfect) model of the toy, the generator is deterministic under its seed, and the
shipped bag is exactly what its saved plan and seed regenerate, recorded like a teach-in."""
import json

import numpy as np
import pytest

from ballcup_ros.imitation import demonstration as dm
from ballcup_ros.common import resources
from ballcup_ros.io.bag import BagReader

BAG = resources.data_path("demonstration.mcap")
PLAN = resources.data_path("demonstration_plan.json")


@pytest.fixture(scope="module")
def saved():
    return json.loads(PLAN.read_text())


@pytest.fixture(scope="module")
def demo(saved):
    plan = dm.CupPlan.from_dict(saved["plan"])
    return dm.demonstration_from_plan(plan, saved["seed"],
                                      {"string": {"length": saved["believed_string_length"]}},
                                      noise_amplitude=saved["noise_amplitude"])


def test_ik_reaches_the_planned_cup_path(demo):
    import mujoco

    from ballcup_ros.sim.simulator import BallCupSim
    assert demo.ik.within_limits
    assert demo.ik.position_error.max() < 1e-5            # m, Pinocchio's rim frame on the plan
    assert demo.ik.orientation_error.max() < 1e-5         # rad, opening kept as at the start
    # independently, MuJoCo's rim site at the IK postures is on the plan too
    sim = BallCupSim()
    m, d = sim.model, sim.data
    site = m.site("cup_rim").id
    t = demo.reference.t
    p, _, _ = demo.plan.sample(t - dm.REST_BEFORE)
    err = []
    for k in range(0, len(t), 25):
        d.qpos[:7] = demo.ik.q[k]
        mujoco.mj_kinematics(m, d)
        err.append(np.linalg.norm(d.site_xpos[site] - p[k]))
    assert max(err) < 1e-5
    # the path moves in the x-z plane in front of the robot, within the arm's speeds
    assert np.ptp(p[:, 0]) > 0.1 and np.ptp(p[:, 2]) > 0.1 and np.ptp(p[:, 1]) < 1e-9
    from ballcup_ros.robot.description import joint_limits
    assert np.all(np.abs(demo.reference.qd).max(axis=0) < joint_limits().velocity)


def test_the_movement_is_human_like(demo):
    plan = demo.plan
    assert 2.0 <= plan.end_time <= dm.MOVE_DURATION          # a ~3 s movement
    ref = demo.reference
    rest = ref.t < dm.REST_BEFORE
    np.testing.assert_allclose(ref.q[rest], np.broadcast_to(ref.q[0], ref.q[rest].shape), rtol=0, atol=1e-12)
    after = ref.t > dm.REST_BEFORE + plan.end_time
    assert np.abs(ref.q[after] - ref.q[-1]).max() < 1e-12    # at rest after it
    _, v, a = plan.sample(np.linspace(0, plan.end_time, 500))
    assert np.linalg.norm(a, axis=1).max() <= dm.MAX_CUP_ACCELERATION
    noise = demo.reference.q - demo.ik.q
    assert 0.0 < np.abs(noise).max() < 10 * demo.noise["amplitude"]


def test_the_plan_catches_on_the_planners_model_and_misses_on_the_nominal_toy(saved):
    plan = dm.CupPlan.from_dict(saved["plan"])
    believed = dm.PlannerToy({"string": {"length": saved["believed_string_length"]}}).simulate(plan)
    assert believed.success and believed.miss_distance < 0.02
    nominal = dm.PlannerToy().simulate(plan)
    assert saved["nominal_string_length"] == 0.40
    assert not nominal.success


def test_the_arm_tracks_the_demonstration_within_its_torque_limits(demo, saved):
    from ballcup_ros.sim.simulator import BallCupSim
    tr = dm.track_direct(demo.reference, sim=BallCupSim(dm.nominal_recording_config(saved["seed"])))
    assert tr.clipped == 0
    assert tr.max_torque_ratio.max() < 0.8
    p, _, _ = demo.plan.sample(tr.record.t - dm.REST_BEFORE)
    assert np.linalg.norm(tr.record.cup_pos - p, axis=1).max() < 0.01      # m


def test_the_shipped_bag_is_what_its_plan_and_seed_regenerate(demo, saved):
    """The bag was streamed through sim + torque + teacher (ROS); the same reference run
    directly on the same seeded sim gives the same joint states (bit for bit until the
    ball's first impacts, then to 1e-9 rad)."""
    from ballcup_ros.sim.simulator import BallCupSim
    r = BagReader(BAG)
    assert r.topics() == {"/joint_states": "sensor_msgs/msg/JointState",
                          "/ball/pose": "geometry_msgs/msg/PoseStamped",
                          "/cup/pose": "geometry_msgs/msg/PoseStamped"}
    meta = r.metadata("bag")[0][1]
    assert meta["synthetic"] == "true" and meta["tool"] == "make_demo"
    assert meta["seed"] == str(saved["seed"])
    assert float(meta["believed_string_length"]) == saved["believed_string_length"]
    assert "make_demo" in meta["command"] and "--seed" in meta["command"]
    q = np.array([m.position for _, _, _, m in r.messages(["/joint_states"])])
    names = {tuple(m.name) for _, _, _, m in r.messages(["/joint_states"])}
    assert names == {tuple(f"wam_j{i}" for i in range(1, 8))}
    tr = dm.track_direct(demo.reference, sim=BallCupSim(dm.nominal_recording_config(saved["seed"])))
    assert q.shape == tr.record.q.shape
    np.testing.assert_allclose(q, tr.record.q, rtol=0, atol=1e-8)


def test_generator_is_deterministic_under_its_seed():
    a = dm.optimise_plan(5, max_evals=24, restarts=1, threads=1)
    b = dm.optimise_plan(5, max_evals=24, restarts=1, threads=2)
    assert a[1]["x"] == b[1]["x"] and a[1]["cost"] == b[1]["cost"]
    c = dm.optimise_plan(6, max_evals=24, restarts=1, threads=1)
    assert c[1]["x"] != a[1]["x"]


def test_variability_is_seeded(saved):
    plan = dm.CupPlan.from_dict(saved["plan"])
    d1, d2 = dm.demonstration_from_plan(plan, 7), dm.demonstration_from_plan(plan, 7)
    np.testing.assert_array_equal(d1.reference.q, d2.reference.q)
    d3 = dm.demonstration_from_plan(plan, 8)
    assert np.abs(d3.reference.q - d1.reference.q).max() > 1e-4
    np.testing.assert_array_equal(d3.ik.q, d1.ik.q)          # the same plan, other variability


def test_noise_is_smooth_seeded_and_zero_outside_the_movement():
    t = np.arange(0, 4.5, 0.002)
    a = dm.smooth_noise(np.random.default_rng(1), t, 0.002, 0.1, 0.5, 3.5)
    b = dm.smooth_noise(np.random.default_rng(1), t, 0.002, 0.1, 0.5, 3.5)
    np.testing.assert_array_equal(a, b)
    assert np.all(a[(t <= 0.5) | (t >= 3.5)] == 0.0)
    assert np.sqrt(np.mean(a[(t > 1.0) & (t < 3.0)] ** 2)) == pytest.approx(0.002, rel=0.5)
    assert np.abs(np.diff(a, axis=0)).max() < 1e-4          # smooth at 2 ms
