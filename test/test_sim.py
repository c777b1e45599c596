"""BallCupSim against physics: analytic answers, not the code's own output."""
import math

import numpy as np
import pytest

from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.common.params import ParameterError
from ballcup_ros.sim.simulator import BallCupSim

G = 9.81


@pytest.fixture(scope="module")
def ctrl():
    return InverseDynamics()


@pytest.fixture
def sim():
    return BallCupSim()


def hold(sim, ctrl, seconds, record=None):
    """Hold the arm with gravity torques; optionally record (t, ball, anchor)."""
    out = []
    for _ in range(int(round(seconds / sim.dt))):
        sim.step(ctrl.gravity(sim.q))
        if record is not None:
            out.append((sim.time, sim.ball_pos, sim.anchor_pos))
    return out


def test_ball_hangs_string_length_below_anchor(sim, ctrl):
    hold(sim, ctrl, 1.0)
    rel = sim.ball_pos - sim.anchor_pos
    assert abs(-rel[2] - 0.40) < 3e-3
    assert np.hypot(rel[0], rel[1]) < 1e-3
    assert np.linalg.norm(sim.ball_vel) < 1e-3


def test_small_swing_has_pendulum_period(sim, ctrl):
    length = sim.string_length
    anchor = sim.anchor_pos
    offset = 0.02                                   # m, about 3 degrees
    sim.set_ball(anchor + [0.0, offset, -math.sqrt(length ** 2 - offset ** 2)], [0, 0, 0])
    rec = hold(sim, ctrl, 4.0, record=True)
    t = np.array([r[0] for r in rec])
    y = np.array([r[1][1] - r[2][1] for r in rec])
    # upward zero crossings, interpolated
    idx = np.where((y[:-1] < 0) & (y[1:] >= 0))[0]
    crossings = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    assert len(crossings) >= 3
    period = np.mean(np.diff(crossings))
    expected = 2 * math.pi * math.sqrt(length / G)
    assert abs(period - expected) / expected < 0.03, (period, expected)


def test_slack_ball_falls_at_g(sim, ctrl):
    anchor = sim.anchor_pos
    sim.set_ball(anchor + [0.0, 0.2, 0.0], [0, 0, 0])   # 0.2 m beside the anchor: string slack
    rec = hold(sim, ctrl, 0.2, record=True)              # taut only after ~0.27 s
    t = np.array([r[0] for r in rec])
    z = np.array([r[1][2] for r in rec])
    a = 2 * np.polyfit(t, z, 2)[0]
    assert abs(-a - G) / G < 0.03, a
    assert np.ptp([r[1][1] for r in rec]) < 1e-6        # straight down


def drop(sim, ctrl, lateral):
    axis, rim = sim.cup_axis, sim.cup_pos
    side = np.cross(axis, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    sim.set_ball(rim + 0.10 * axis + lateral * side, [0, 0, 0])
    inside = []
    for _ in range(int(1.5 / sim.dt)):
        sim.step(ctrl.gravity(sim.q))
        inside.append(sim.ball_in_cup())
    return inside


def test_ball_dropped_above_cup_lands_inside(sim, ctrl):
    inside = drop(sim, ctrl, 0.0)
    assert inside[-1] and all(inside[-250:])
    rel = sim.cup_orientation.T @ (sim.ball_pos - sim.anchor_pos)
    assert rel[2] == pytest.approx(sim.cup_geometry.bottom_z + 0.02, abs=3e-3)  # resting on the bottom


def test_ball_dropped_beside_cup_stays_out(sim, ctrl):
    inside = drop(sim, ctrl, 0.10)
    assert not any(inside)


def test_hold_with_gravity_torques_stays_put(sim, ctrl):
    q0 = sim.q
    hold(sim, ctrl, 3.0)
    assert np.max(np.abs(sim.q - q0)) < 1e-3


def swing(sim, ctrl, n=600):
    q0 = sim.q
    amp = np.array([0.1, 0.3, 0.1, -0.4, 0.2, 0.3, 0.5])
    w = 2 * np.pi * 2.0
    out = []
    for k in range(n):
        t = k * sim.dt
        sim.step(ctrl.computed_torque(sim.q, sim.qd, q0 + amp * np.sin(w * t),
                                      amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)))
        out.append(np.concatenate([sim.data.qpos, sim.data.qvel]))
    return np.array(out)


def test_same_inputs_same_trajectory_bit_for_bit(ctrl):
    a = swing(BallCupSim(), ctrl)
    b = swing(BallCupSim(), ctrl)
    assert np.array_equal(a, b)
    s = BallCupSim()
    swing(s, ctrl, 200)
    s.reset()
    assert np.array_equal(swing(s, ctrl), a)        # reset restores the same start


@pytest.mark.parametrize("tau, problem", [
    ([np.nan] + [0.0] * 6, "finite"),
    ([np.inf] + [0.0] * 6, "finite"),
    ([0.0] * 6, "shape"),
    ([0.0] * 8, "shape"),
    ([[0.0] * 7], "shape"),
])
def test_step_rejects_bad_torques_and_keeps_state(sim, tau, problem):
    state = (sim.data.qpos.copy(), sim.data.qvel.copy(), sim.time, sim.steps)
    with pytest.raises(ValueError, match=problem) as err:
        sim.step(tau)
    assert "tau" in str(err.value)
    assert np.array_equal(sim.data.qpos, state[0]) and np.array_equal(sim.data.qvel, state[1])
    assert sim.time == state[2] and sim.steps == state[3]


def test_reset_returns_to_start_at_rest(sim, ctrl):
    swing(sim, ctrl, 300)
    sim.reset()
    assert sim.time == 0.0 and sim.steps == 0
    np.testing.assert_allclose(sim.q, sim.config["start_posture"])
    assert not sim.qd.any() and not sim.ball_vel.any()
    np.testing.assert_allclose(sim.ball_pos, sim.anchor_pos - [0, 0, sim.string_length], atol=1e-12)


def test_torques_beyond_limits_are_clipped(sim):
    sim.step(sim.torque_limits * 10)
    np.testing.assert_allclose(sim.effort, sim.torque_limits)


@pytest.mark.parametrize("override, name", [
    ({"string": {"length": -0.4}}, "string.length"),
    ({"physics_timestep": 0.0015}, "physics_timestep"),
    ({"joint_names": ["a", "b"]}, "joint_names"),
    ({"contact": {"restitution": 1.0}}, "contact.restitution"),
    ({"ball.mass": "heavy"}, "ball.mass"),
    ({"no_such_thing": 1}, "no_such_thing"),
])
def test_bad_configuration_names_the_parameter(override, name):
    with pytest.raises(ParameterError) as err:
        BallCupSim(override)
    assert err.value.name == name and name in str(err.value)


def test_perturbations_are_seeded_and_vary_episodes():
    cfg = {"perturbation": {"enabled": True}}
    a = BallCupSim(cfg, rng=np.random.default_rng(1))
    b = BallCupSim(cfg, rng=np.random.default_rng(1))
    params_a, params_b = [], []
    for _ in range(3):
        a.reset()
        b.reset()
        params_a.append((dict(a.episode_params), a.ball_pos.tolist()))
        params_b.append((dict(b.episode_params), b.ball_pos.tolist()))
    assert params_a == params_b
    assert params_a[0] != params_a[1]
    assert abs(a.episode_params["string_length"] - 0.40) < 0.05
    # the ball starts hanging at the drawn length
    assert np.linalg.norm(a.ball_pos - a.anchor_pos) == pytest.approx(a.string_length, abs=1e-12)
    nominal = BallCupSim()
    nominal.reset()
    assert nominal.episode_params["string_length"] == 0.40


def _poses_over(sim, ctrl, ticks):
    """(true, measured) ball and rim positions (ticks + 1, 6) holding the start posture."""
    from ballcup_ros.task.runner import _alloc
    rec = _alloc(ticks + 1, 7)
    true = np.empty((ticks + 1, 6))
    for i in range(ticks + 1):
        if i:
            sim.step(ctrl.gravity(sim.q))
        sim.write_observation(rec, i)
        true[i] = np.concatenate([sim.ball_pos, sim.cup_pos])
    return true, np.hstack([rec["ball_pos"], rec["cup_pos"]])


def test_measured_poses_are_late_by_the_drawn_delay_and_the_shipped_set_leaves_them_true(ctrl):
    nominal = BallCupSim({"perturbation": {"enabled": True}}, rng=np.random.default_rng(0))
    true, measured = _poses_over(nominal, ctrl, 20)
    assert np.array_equal(true, measured) and "pose_delay_steps" not in nominal.episode_params
    delays = set()
    for seed in range(6):
        sim = BallCupSim({"perturbation": {"enabled": True, "pose_delay_max": 4, "ball_start_std": 0.02}},
                         rng=np.random.default_rng(seed))
        d = sim.episode_params["pose_delay_steps"]
        delays.add(d)
        true, measured = _poses_over(sim, ctrl, 30)
        np.testing.assert_array_equal(measured[d:], true[:len(true) - d])     # d ticks old ...
        np.testing.assert_array_equal(measured[:d + 1], np.tile(true[0], (d + 1, 1)))  # ... the first held
        assert np.array_equal(sim.measured_ball_pos, measured[-1, :3])
    assert len(delays) > 1 and max(delays) <= 4


def test_lost_pose_samples_repeat_the_last_one_and_noise_has_the_given_std(ctrl):
    lossy = BallCupSim({"perturbation": {"enabled": True, "pose_loss": 0.3, "ball_start_std": 0.02}},
                       rng=np.random.default_rng(1))
    true, measured = _poses_over(lossy, ctrl, 400)
    repeated = np.all(np.diff(measured, axis=0) == 0, axis=1)
    moving = np.any(np.diff(true, axis=0) != 0, axis=1)
    assert 0.2 < np.mean(repeated[moving]) < 0.4
    kept = ~np.r_[False, repeated]
    np.testing.assert_array_equal(measured[kept], true[kept])
    noisy = BallCupSim({"perturbation": {"enabled": True, "pose_noise_std": 0.001}}, rng=np.random.default_rng(2))
    true, measured = _poses_over(noisy, ctrl, 400)
    assert np.std(measured - true) == pytest.approx(0.001, rel=0.1)
    assert abs(np.mean(measured - true)) < 2e-4


def test_uniform_perturbations_stay_within_sqrt3_std_with_that_std():
    sim = BallCupSim({"perturbation": {"enabled": True, "distribution": "uniform", "string_length_std": 0.01,
                                       "ball_mass_std": 0.1}}, rng=np.random.default_rng(3))
    lengths, masses = [], []
    for _ in range(400):
        sim.reset()
        lengths.append(sim.episode_params["string_length"] - 0.40)
        masses.append(sim.episode_params["ball_mass"] / 0.02 - 1.0)
    half = math.sqrt(3.0) * 0.01
    assert max(np.abs(lengths)) <= half and max(np.abs(lengths)) > 0.9 * half
    assert np.std(lengths) == pytest.approx(0.01, rel=0.1)
    assert np.std(masses) == pytest.approx(0.1, rel=0.1)
    with pytest.raises(ParameterError, match="distribution"):
        BallCupSim({"perturbation": {"distribution": "cauchy"}})


def test_joint_sensing_noise_only_when_enabled(ctrl):
    quiet = BallCupSim()
    assert np.array_equal(quiet.q, quiet.data.qpos[:7])
    noisy = BallCupSim({"perturbation": {"enabled": True}}, rng=np.random.default_rng(0))
    noisy.step(ctrl.gravity(noisy.q))
    err = noisy.q - noisy.data.qpos[:7]
    assert 0 < np.max(np.abs(err)) < 0.01
