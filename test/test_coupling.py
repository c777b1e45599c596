"""Perceptual coupling (ballcup_ros.motion.coupling, ballcup_ros.task.coupled): the coupling
response against the critically damped system's analytic step response, gains 0 reproducing the
open-loop episode bit for bit, the coupled reference moving the cup towards an offset ball
(kinematics of the reference, Pinocchio), and bad shapes refused."""
from __future__ import annotations

import numpy as np
import pytest

from ballcup_ros.motion.canonical import ALPHA_Z, BETA_Z, TAU_PER_DURATION
from ballcup_ros.motion.coupling import CouplingFilter, CouplingGains
from ballcup_ros.robot.kinematics import CupKinematics
from ballcup_ros.task.coupled import (
    N_FEATURES, CoupledDMPSource, CoupledPolicy, expected_perception, zero_gains)
from ballcup_ros.task.episode import DirectRobot, default_dmp
from ballcup_ros.task.runner import Observation


@pytest.fixture(scope="module")
def nominal():
    """The shipped DMP, its episode on the nominal sim, and the expected features from it."""
    dmp = default_dmp()
    record = DirectRobot().run(dmp)
    n_move = len(dmp.rollout()[0])
    return dmp, record, expected_perception(record, n_move)


def test_the_filter_follows_the_analytic_step_response():
    """A constant input c on dz/dt = tau (alpha (-beta y - z) + c), dy/dt = tau z from rest:
    y(t) = c / (alpha beta) (1 - (1 + w t) exp(-w t)), w = tau alpha / 2 (critically damped)."""
    duration, dt, c = 3.0, 0.002, np.array([1.0, -2.0])
    f = CouplingFilter(2, duration, dt)
    tau = TAU_PER_DURATION / duration
    w = tau * ALPHA_Z / 2
    for k in range(1, 1501):
        f.step(c)
        t = k * dt
        expected = c / (ALPHA_Z * BETA_Z) * (1 - (1 + w * t) * np.exp(-w * t))
        assert np.allclose(f.y, expected, rtol=0, atol=1e-12), (k, f.y, expected)
    y, qd, qdd = f.reference(c)
    t = 1500 * dt
    assert np.allclose(qd, c / (ALPHA_Z * BETA_Z) * w * w * t * np.exp(-w * t), atol=1e-12)


def test_gains_zero_reproduce_the_open_loop_episode_bit_for_bit(nominal):
    dmp, record, expected = nominal
    coupled = DirectRobot().run(CoupledPolicy(dmp, zero_gains(dmp), expected))
    for key in ("t", "q", "qd", "effort", "q_ref", "ball_pos", "cup_pos", "cup_axis"):
        assert np.array_equal(getattr(coupled, key), getattr(record, key)), key
    assert coupled.info["coupling"] == {"active": False, "clipped_ticks": 0}


def test_the_coupled_reference_moves_the_cup_towards_an_offset_ball(nominal):
    """Gains mapping the ball's position error through the pseudo-inverse of the cup's
    Jacobian: with the ball held 3 cm off its expected place relative to the cup, the
    reference's cup (Pinocchio forward kinematics) moves that way - what closes the miss."""
    dmp, record, expected = nominal
    kin = CupKinematics()
    n_move = len(expected)
    k_mid = n_move // 3
    q_open = dmp.rollout()[1]
    jac, _ = kin.jacobian_and_drift(q_open[k_mid], np.zeros(7))
    pinv = np.linalg.pinv(jac[:3])                       # (7, 3): cup displacement -> joints
    gains = CouplingGains(7, N_FEATURES, 5)
    k = np.zeros(gains.shape)
    k[:, :3, :] = 2000.0 * pinv[:, :, None]
    gains.gains = k
    source = CoupledDMPSource(CoupledPolicy(dmp, gains, expected))
    source.begin(q_open[0])
    offset = np.array([0.03, 0.0, 0.0])
    cup = record.cup_pos
    refs = []
    for i in range(k_mid + 1):
        ball = cup[i] + expected[i, :3] + offset
        obs = Observation(q=q_open[i], qd=np.zeros(7), ball_pos=ball, cup_pos=cup[i], cup_axis=record.cup_axis[i])
        refs.append(source.tick(obs)[0])
    moved = kin.pose(refs[-1])[0] - kin.pose(q_open[k_mid])[0]
    assert moved @ offset / np.linalg.norm(offset) > 0.005                   # > 5 mm towards the ball
    assert moved @ offset / (np.linalg.norm(moved) * np.linalg.norm(offset)) > 0.8   # and mostly that way


def test_bad_shapes_are_refused(nominal):
    dmp, _, expected = nominal
    with pytest.raises(ValueError, match="gains"):
        CouplingGains(7, 6, 5, gains=np.zeros((7, 6, 4)))
    with pytest.raises(ValueError, match="finite"):
        CouplingGains(7, 6, 5, gains=np.full((7, 6, 5), np.nan))
    with pytest.raises(ValueError, match="n_basis"):
        CouplingGains(7, 6, 0)
    with pytest.raises(ValueError, match="expected"):
        CoupledPolicy(dmp, zero_gains(dmp), expected[:-1])
    with pytest.raises(ValueError, match="gains"):
        CoupledPolicy(dmp, CouplingGains(7, 3, 5), expected)
    g = zero_gains(dmp)
    with pytest.raises(ValueError, match="flat"):
        g.flat = np.zeros(3)
    g.flat = np.arange(g.flat.size, dtype=float)
    assert np.array_equal(g.gains.ravel(), np.arange(g.flat.size))


def test_the_parameter_vector_is_the_weights_then_the_gains(nominal):
    dmp, _, expected = nominal
    policy = CoupledPolicy(dmp.copy(), zero_gains(dmp), expected)
    assert policy.n_params == 7 * 31 + 7 * 6 * 5
    v = np.arange(policy.n_params, dtype=float)
    policy.params_flat = v
    assert np.array_equal(policy.dmp.weights_flat, v[:217]) and np.array_equal(policy.gains.flat, v[217:])
    assert np.array_equal(policy.copy().params_flat, v)
    with pytest.raises(ValueError, match="params_flat"):
        policy.params_flat = v[:-1]


def test_exploration_is_scaled_per_parameter_group(nominal):
    from ballcup_ros.learning.exploration import coupled_exploration_sigma, exploration_sigma
    dmp, _, expected = nominal
    policy = CoupledPolicy(dmp.copy(), zero_gains(dmp), expected)
    sigma = coupled_exploration_sigma(policy, 30.0, 300.0, "phase")
    assert sigma.shape == (policy.n_params,)
    assert np.array_equal(sigma[:217], exploration_sigma(dmp, 30.0, "phase"))
    gains = sigma[217:].reshape(7, 6, 5)
    assert np.allclose(gains * policy.gains.centres, 300.0)            # sigma / phase at each centre
    assert np.all(coupled_exploration_sigma(policy, 30.0, 300.0, "uniform")[217:] == 300.0)


@pytest.mark.slow
def test_power_learns_weights_and_gains_together():
    """learn(coupling=True): PoWER over the 427 parameters; the final mean policy is a
    CoupledPolicy whose gains moved from 0, and rollout() runs it to the evaluation's return."""
    from ballcup_ros.learning.loop import learn
    from ballcup_ros.task.episode import rollout
    history = learn(8, seed=1, coupling=True)
    policy = history.policy
    assert isinstance(policy, CoupledPolicy) and policy.n_params == 427
    assert np.any(policy.gains.gains != 0.0) and history.options["coupling_sigma"] == 300.0
    assert rollout(policy).reward == history.evaluation.reward
    assert np.array_equal(history.weights, policy.dmp.weights)
    with pytest.raises(ValueError, match="coupling"):
        learn(2, coupling={"gain": 1})
    with pytest.raises(ValueError, match="coupling"):
        learn(2, coupling=True, credit="time")


@pytest.mark.slow
def test_a_coupled_run_resumes_bit_for_bit(tmp_path):
    """learn(coupling=True, record=...): killed after 3 episodes (a 3-episode run) and resumed
    to 6, it asks the same parameters as the uninterrupted 6-episode run; the expected
    perception comes from the bag; plain and coupled runs do not resume each other."""
    from ballcup_ros.learning.loop import learn
    from ballcup_ros.learning.resume import load_resume_point
    whole = learn(6, seed=2, coupling={"n_basis": 3}, evaluate_final=False, record=tmp_path / "whole.mcap")
    learn(3, seed=2, coupling={"n_basis": 3}, evaluate_final=False, record=tmp_path / "part.mcap")
    point = load_resume_point(tmp_path / "part.mcap")
    assert point.coupling["n_basis"] == 3 and point.coupling["expected"].shape == (2037, N_FEATURES)
    assert np.array_equal(point.coupling["expected"], whole.policy.expected)
    resumed = learn(6, coupling={"n_basis": 3}, evaluate_final=False, resume_from=tmp_path / "part.mcap",
                    record=tmp_path / "resumed.mcap")
    assert np.array_equal(resumed.returns, whole.returns)
    assert np.array_equal(resumed.policy.params_flat, whole.policy.params_flat)
    assert np.any(resumed.policy.gains.gains != 0.0)
    assert load_resume_point(tmp_path / "resumed.mcap").coupling["n_basis"] == 3   # resumable again
    with pytest.raises(ValueError, match="coupled DMP's run"):
        learn(6, resume_from=tmp_path / "part.mcap")
    with pytest.raises(ValueError, match="n_basis"):
        learn(6, coupling={"n_basis": 5}, resume_from=tmp_path / "part.mcap")
    learn(2, seed=2, evaluate_final=False, record=tmp_path / "plain.mcap", catch="none")
    with pytest.raises(ValueError, match="plain DMP's run"):
        learn(4, coupling=True, resume_from=tmp_path / "plain.mcap")


def test_the_expected_perception_of_a_record_at_another_rate_is_resampled_onto_the_ticks(nominal):
    """A real arm's driver at 250 Hz records every other tick of the 500 Hz movement: the
    expected features are interpolated onto the DMP's ticks (0.1 mm from the full-rate ones on
    average, 3 mm at most); a record at the ticks' rate is taken as it is; one too short is refused."""
    import dataclasses
    dmp, record, expected = nominal
    n = len(expected)
    every_other = dataclasses.replace(record, t=record.t[::2], ball_pos=record.ball_pos[::2],
                                      cup_pos=record.cup_pos[::2])
    resampled = expected_perception(every_other, n, dt=dmp.dt)
    assert resampled.shape == (n, N_FEATURES)
    off = np.abs(resampled[:, :3] - expected[:, :3])
    assert off.max() < 3e-3 and off.mean() < 1e-4          # m: the ball's fastest turns within 3 mm
    assert np.array_equal(expected_perception(record, n, dt=dmp.dt), expected)
    short = dataclasses.replace(every_other, t=every_other.t[:500], ball_pos=every_other.ball_pos[:500],
                                cup_pos=every_other.cup_pos[:500])
    with pytest.raises(ValueError, match="ends at"):
        expected_perception(short, n, dt=dmp.dt)
