"""Pinocchio (InverseDynamics) against MuJoCo (BallCupSim's model): two libraries, one URDF."""
import mujoco
import numpy as np
import pytest

from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.sim.simulator import BallCupSim


@pytest.fixture(scope="module")
def pair():
    return BallCupSim(), InverseDynamics()


def random_states(n=20, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield rng.uniform(-1.5, 1.5, 7), rng.uniform(-3, 3, 7), rng.uniform(-10, 10, 7)


def mj_state(sim, q, qd):
    m, d = sim.model, sim.data
    d.qpos[:7], d.qvel[:7] = q, qd
    d.qvel[7:] = 0.0
    mujoco.mj_forward(m, d)
    return m, d


def test_mass_matrix_and_bias_equal_mujoco(pair):
    sim, idyn = pair
    for q, qd, _ in random_states():
        m, d = mj_state(sim, q, qd)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        np.testing.assert_allclose(idyn.mass_matrix(q), full[:7, :7], rtol=0, atol=1e-8)
        np.testing.assert_allclose(idyn.bias(q, qd), d.qfrc_bias[:7], rtol=0, atol=1e-8)
        # the free ball is not coupled to the arm through the mass matrix
        assert not full[:7, 7:].any()


def test_inverse_dynamics_with_damping_equals_mj_inverse(pair):
    sim, idyn = pair
    m = sim.model
    saved = m.opt.disableflags
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT   # no string / contact forces
    try:
        for q, qd, qdd in random_states(seed=1):
            m, d = mj_state(sim, q, qd)
            d.qacc[:] = 0.0
            d.qacc[:7] = qdd
            mujoco.mj_inverse(m, d)
            expected = d.qfrc_inverse[:7]
            got = idyn.rnea(q, qd, qdd) + idyn.damping * qd
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-8)
    finally:
        m.opt.disableflags = saved


def test_armature_is_in_both_models(pair):
    sim, idyn = pair
    np.testing.assert_array_equal(sim.model.dof_armature[:7], idyn.model.armature)
    assert idyn.model.armature.min() > 0
    np.testing.assert_array_equal(sim.model.dof_damping[:7], idyn.damping)


def test_cup_payload_matches(pair):
    sim, idyn = pair
    # total mass: URDF links + cup, the same in both
    mj_mass = sim.model.body_subtreemass[sim.model.body("base_link").id]
    pin_mass = sum(idyn.model.inertias[i].mass for i in range(1, idyn.model.njoints))
    assert pin_mass + 27.55 == pytest.approx(mj_mass, abs=1e-12)


def test_gravity_includes_hanging_ball_weight(pair):
    sim, idyn = pair
    q = np.array(sim.config["start_posture"])
    import pinocchio as pin
    bare = pin.computeGeneralizedGravity(idyn.model, idyn.data, q)
    extra = idyn.gravity(q) - bare
    # virtual work: torques of a vertical force m g at the anchor, by finite differences of
    # the anchor height (MuJoCo's kinematics, independent of Pinocchio's Jacobian)
    m, d = sim.model, sim.data
    site = m.site("cup_anchor").id
    fd = np.zeros(7)
    for i in range(7):
        for sign in (1, -1):
            d.qpos[:7] = q
            d.qpos[i] += sign * 1e-6
            mujoco.mj_kinematics(m, d)
            fd[i] += sign * d.site_xpos[site][2] / 2e-6
    np.testing.assert_allclose(extra, idyn.ball_weight * fd, atol=1e-6)


def test_computed_torque_saturates_and_rejects_bad_input(pair):
    _, idyn = pair
    q = np.zeros(7)
    tau = idyn.computed_torque(q, q, q + 10.0, q, q)
    np.testing.assert_allclose(np.abs(tau), idyn.torque_limits)
    with pytest.raises(ValueError, match="q_ref"):
        idyn.computed_torque(q, q, [np.nan] * 7, q, q)
    with pytest.raises(ValueError, match="qdd_ref"):
        idyn.computed_torque(q, q, q, q, np.zeros(6))
    clipped, n = idyn.saturate(idyn.torque_limits * [2, 0, 0, 0, 0, 0, -3])
    assert n == 2


def test_computed_torque_tracks_reference(pair):
    """Feed-forward from one library, physics from the other: tight tracking."""
    _, idyn = pair
    sim = BallCupSim()
    q0 = sim.q
    amp = np.array([0.2, 0.2, 0.3, -0.3, 0.4, 0.3, 0.5])
    w = 2 * np.pi * 1.0
    errs = []
    for k in range(1000):
        t = k * sim.dt
        # starts at rest, as every reference of the project does
        ref = (q0 + amp * (1 - np.cos(w * t)), amp * w * np.sin(w * t), amp * w * w * np.cos(w * t))
        errs.append(sim.q - ref[0])
        sim.step(idyn.computed_torque(sim.q, sim.qd, *ref))
    rms = np.sqrt(np.mean(np.square(errs)))
    assert rms < 2e-3
