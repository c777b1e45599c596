"""The model-based catch after the DMP's swing-up (ballcup_ros.task.catch), on the direct path:
the flight fit against an analytic throw, the hand-off on recorded episodes, the catch across
string lengths, the limits on perturbed draws, stale motion capture, settings and bad input,
learning with it and resuming."""
import math
from pathlib import Path

import numpy as np
import pytest

from ballcup_ros.common.params import ParameterError
from ballcup_ros.learning.loop import learn
from ballcup_ros.learning.resume import ResumeError
from ballcup_ros.sim.config import HARDER_PERTURBATION
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.task import ballistic
from ballcup_ros.task.catch import CatchingPolicy, catch_settings, load_policy
from ballcup_ros.task.catch.flight import FlightFit
from ballcup_ros.task.catch.source import CatchingDMPSource
from ballcup_ros.task.episode import DirectRobot, default_dmp, evaluate, rollout
from ballcup_ros.task.runner import Observation, run_episode

from _graph import swing_dmp

SHIPPED = {"perturbation": {"enabled": True}}


FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.fixture(scope="module")
def swing_up():
    """A swing-up PoWER learned without a catch on the nominal sim (test/fixtures/swing_up.yaml:
    ``learn(100, seed=10, catch="none").policy``, 4 mm from the rim centre there): on another
    string or with the ball starting to swing it misses by centimetres - what the catch is for."""
    from ballcup_ros.motion.dmp import DMP
    return DMP.load(FIXTURES / "swing_up.yaml")


# -- the flight fit ---------------------------------------------------------------------------------
def _throw(p0, v0, t):
    return np.asarray(p0) + np.asarray(v0) * t[:, None] + 0.5 * ballistic.GRAVITY * t[:, None] ** 2


def test_the_flight_fit_predicts_an_analytic_throws_crossing_from_50_ms_of_noisy_lossy_samples():
    """A ball in flight as the catch sees it (1 m/s sideways, coming down through the rim plane
    at 2 m/s), sampled at 500 Hz for 50 ms with 1 mm noise, 5 % of the samples lost and every lost
    one held over (the same capture time again, dropped by the fit): its crossing of a plane
    100 ms after the last sample is predicted within 5 mm in 19 of 20 noise draws (least squares
    with gravity known extrapolates with ~2 mm spread per axis there), and the fit's own 1-sigma
    tells the size of its error."""
    p0, v0 = np.array([0.9, -0.1, 1.2]), np.array([-1.0, 0.05, 9.81 * 0.148 - 2.0])
    t = np.arange(25) * 0.002
    truth = _throw(p0, v0, t)
    t_cross = t[-1] + 0.1
    height = float(_throw(p0, v0, np.array([t_cross]))[0, 2])
    exact = ballistic.crossing_down(p0, v0, height)
    assert exact.time == pytest.approx(t_cross) and exact.velocity[2] < 0
    errors, sigmas = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        fit = FlightFit()
        last = None
        for ti, pi in zip(t, truth):
            if rng.random() < 0.05 and last is not None:
                assert not fit.add(last[0], last[1])            # a held-over sample: dropped
                continue
            sample = pi + rng.normal(0.0, 0.001, 3)
            assert fit.add(ti, sample)
            last = (ti, sample)
        got = fit.crossing_down(height, t=0.0)
        errors.append(float(np.hypot(*(got.position[:2] - exact.position[:2]))))
        sigmas.append(fit.state(exact.time).position_std)
    errors = np.array(errors)
    assert np.sum(errors < 0.005) >= 19, errors
    ratio = float(np.sqrt(np.mean(errors ** 2) / np.mean(2 * np.square(sigmas))))
    assert 0.5 < ratio < 2.0, ratio                               # the reported spread is honest


def test_the_flight_fit_refuses_too_few_samples_and_drops_non_finite_ones():
    fit = FlightFit()
    with pytest.raises(ValueError, match="2 samples"):
        fit.state(0.0)
    assert fit.add(0.0, [0.0, 0.0, 1.0])
    assert not fit.add(0.002, [np.nan, 0.0, 1.0]) and not fit.add(0.001 * 0, [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="2 samples"):
        fit.residual
    assert fit.add(0.004, [0.01, 0.0, 1.0])
    assert fit.n == 2


# -- the hand-off on recorded episodes --------------------------------------------------------------
def _replay_into(source, record):
    """Feed a recorded episode's rows to a reference source as observations (no physics)."""
    dt_ns = 2_000_000
    source.begin(record.q[0])
    for k in range(len(record.t) - 1):
        source.tick(Observation(record.q[k], record.qd[k], record.ball_pos[k], record.cup_pos[k],
                                record.cup_axis[k], ball_time=k * dt_ns * 1e-9))
    return source.info()["catch"]


def _source(dmp, robot, **settings):
    _, q, qd, qdd = dmp.rollout()
    return CatchingDMPSource(q, qd, qdd, int(round(robot.settle_time / robot.sim.dt)),
                             catch_settings({"dry_run": True, **settings}), robot.kinematics, robot.limits,
                             robot.sim.dt)


def test_the_hand_off_comes_after_the_string_went_slack_in_a_recorded_swing_up_and_never_in_a_taut_swing(swing_up):
    robot = DirectRobot()
    record = robot.run(swing_up)
    info = _replay_into(_source(swing_up, robot), record)
    assert info["handed_off"], info
    k = int(round(info["handoff_time"] / 0.002))
    anchor = record.cup_pos - robot.kinematics.rim_height * record.cup_axis
    distance = np.linalg.norm(record.ball_pos - anchor, axis=1)
    assert abs(info["string_length"] - distance[:10].mean()) < 1e-12  # measured at rest, not configured
    assert distance[k] < info["string_length"] - 0.005               # the string is slack then
    assert record.ball_pos[k, 2] > record.cup_pos[k, 2]              # the ball above the rim
    gentle = swing_dmp(amplitude=[0.05, 0.05, 0.0, -0.05, 0.0, 0.05, 0.0])
    taut = robot.run(gentle)
    info = _replay_into(_source(gentle, robot), taut)
    assert not info["handed_off"] and "no hand-off" in info["note"] and info["replans"] == 0


def test_without_a_hand_off_the_episode_is_the_dmps_own_bit_for_bit():
    """A movement whose ball never flies: the catch runs, changes nothing, and says why."""
    gentle = swing_dmp(amplitude=[0.05, 0.05, 0.0, -0.05, 0.0, 0.05, 0.0])
    robot = DirectRobot()
    plain = robot.run(gentle)
    caught = robot.run(CatchingPolicy(gentle, catch_settings()))
    for key in ("q", "qd", "q_ref", "ball_pos", "cup_pos"):
        assert np.array_equal(getattr(plain, key), getattr(caught, key)), key
    assert not caught.info["catch"]["handed_off"] and "no hand-off" in caught.info["catch"]["note"]


# -- what the catch does ----------------------------------------------------------------------------
@pytest.mark.parametrize("length", [0.38, 0.39, 0.40, 0.41, 0.42])
def test_across_string_lengths_the_catch_brings_the_rim_to_the_ball(swing_up, length):
    """The same swing-up on strings 2 cm shorter to 2 cm longer (each mm moves the landing
    point ~1 cm): with the catch the ball passes within 1 cm of the rim centre and is caught;
    the catch's string length is the one it measured."""
    robot = DirectRobot(BallCupSim({"string": {"length": length}}))
    record = robot.run(CatchingPolicy(swing_up, catch_settings()))
    result = evaluate(record, robot.cup_geometry)
    info = record.info["catch"]
    assert info["handed_off"] and abs(info["string_length"] - length) < 2e-3, info
    assert result.miss_distance is not None and result.miss_distance < 0.01, (result.miss_distance, info)
    assert result.success


@pytest.mark.slow
@pytest.mark.parametrize("name, config", [("shipped", SHIPPED), ("harder", HARDER_PERTURBATION)])
def test_on_20_perturbed_draws_nothing_is_clipped_and_no_torque_saturates(swing_up, name, config):
    """The correction is planned within the limits: the reference guard behind it never
    changes a reference, the computed torques never pass an effort limit."""
    policy = CatchingPolicy(swing_up, catch_settings())
    caught = 0
    robot = DirectRobot(BallCupSim(config, rng=np.random.default_rng(0)))
    for draw in range(20):
        robot.sim.rng = np.random.default_rng(30_000 + draw)
        record = robot.run(policy)
        info = record.info["catch"]
        assert info["clipped_ticks"] == 0 and info["torque_saturations"] == 0, (draw, info)
        caught += evaluate(record, robot.cup_geometry).success
    assert caught >= 15, caught


class _StaleAfter:
    """A reference source whose observations freeze at ``t_stale`` (motion capture lost: the
    last sample repeats with its capture time)."""

    def __init__(self, source, t_stale: float):
        self.source, self.t_stale, self.frozen = source, t_stale, None
        self.wants_observation, self.n_ticks = True, source.n_ticks

    def begin(self, q0):
        self.source.begin(q0)

    def tick(self, obs):
        k = self.source.k
        if k * 0.002 >= self.t_stale:
            if self.frozen is None:
                self.frozen = Observation(obs.q.copy(), obs.qd.copy(), obs.ball_pos.copy(), obs.cup_pos.copy(),
                                          obs.cup_axis.copy(), ball_time=obs.ball_time)
            obs = Observation(obs.q, obs.qd, self.frozen.ball_pos, obs.cup_pos, obs.cup_axis,
                              ball_time=self.frozen.ball_time)
        return self.source.tick(obs)

    def final_reference(self):
        return self.source.final_reference()

    def info(self):
        return self.source.info()


def test_stale_motion_capture_mid_flight_decays_the_correction_smoothly_to_the_dmps_path(swing_up):
    robot = DirectRobot()
    reference = robot.run(CatchingPolicy(swing_up, catch_settings()))
    info = reference.info["catch"]
    t_stale = (info["handoff_time"] + info["crossing_time"]) / 2          # mid-flight
    source = _source(swing_up, robot, dry_run=False)
    record = run_episode(robot.sim, robot.controller, _StaleAfter(source, t_stale))
    info = record.info["catch"]
    assert info["stale"] and "stale" in info["note"] and info["clipped_ticks"] == 0
    q_ref = record.q_ref[:-1]
    step = np.abs(np.diff(q_ref, axis=0)) / 0.002
    assert np.all(step <= robot.limits.velocity * 1.001)                   # never a jump
    accel = np.abs(np.diff(q_ref, n=2, axis=0)) / 0.002 ** 2
    _, q_dmp, _, qdd_dmp = swing_up.rollout()
    assert accel.max() < np.abs(qdd_dmp).max() + max(source.acc_limit) * 1.5
    # back on the DMP's path before the end: the held posture is the DMP's own
    np.testing.assert_allclose(q_ref[-1], q_dmp[-1], atol=1e-9)


def test_nan_poses_are_ignored_and_never_reach_the_reference(swing_up):
    robot = DirectRobot()
    source = _source(swing_up, robot, dry_run=False)
    source.begin(robot.sim.q)
    nan = Observation(np.zeros(7), np.zeros(7), np.full(3, np.nan), np.zeros(3), np.array([0.0, 0.0, 1.0]))
    for _ in range(20):
        q, qd, qdd = source.tick(nan)
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))
    assert source.handoff.length is None                             # nothing measured from NaN


# -- settings, policy, learning ---------------------------------------------------------------------
def test_catch_settings_are_validated_naming_the_parameter():
    assert catch_settings().active and not catch_settings("none").active
    assert catch_settings({"catch.max_drop": 0.1}).max_drop == 0.1 == catch_settings({"max_drop": 0.1}).max_drop
    for bad, name in (({"max_drop": 5.0}, "catch.max_drop"), ({"mode": "magic"}, "catch.mode"),
                      ({"max_acceleration": [40.0, -1.0]}, "catch.max_acceleration"), ({"speed": 1.0}, "catch.speed")):
        with pytest.raises(ParameterError, match=name.replace(".", r"\.")):
            catch_settings(bad)
    with pytest.raises(ParameterError, match="model, none"):
        catch_settings("sometimes")
    dmp = default_dmp()
    _, q, qd, qdd = dmp.rollout()
    robot = DirectRobot()
    with pytest.raises(ValueError, match="one per joint"):
        CatchingDMPSource(q, qd, qdd, 0, catch_settings({"max_acceleration": [40.0] * 6}), robot.kinematics,
                          robot.limits, 0.002)


def test_the_policy_saves_and_loads_with_its_catch_and_runs_as_before(tmp_path, swing_up):
    policy = CatchingPolicy(swing_up, catch_settings({"max_drop": 0.12}))
    path = policy.save(tmp_path / "policy.yaml")
    loaded = load_policy(path)
    assert isinstance(loaded, CatchingPolicy) and loaded.catch == policy.catch
    assert np.array_equal(loaded.dmp.weights, swing_up.weights)
    a, b = rollout(policy, seed=3), rollout(loaded, seed=3)
    assert a.reward == b.reward and np.array_equal(a.record.q, b.record.q)
    assert not isinstance(load_policy(swing_up.save(tmp_path / "plain.yaml")), CatchingPolicy)


def test_learn_with_the_catch_carries_it_in_its_policy_and_none_is_the_dmp_alone():
    h = learn(4, seed=1, evaluate_final=False)
    assert isinstance(h.policy, CatchingPolicy) and h.policy.catch == catch_settings()
    plain = learn(4, seed=1, evaluate_final=False, catch="none")
    assert not isinstance(plain.policy, CatchingPolicy)
    with pytest.raises(ValueError, match="coupling and catch"):
        learn(2, coupling=True, catch="model")


@pytest.mark.slow
def test_a_resumed_catch_run_equals_the_uninterrupted_one_and_another_catch_is_refused(tmp_path):
    whole = learn(6, seed=4, evaluate_final=False, catch={"max_drop": 0.12})
    learn(3, seed=4, evaluate_final=False, catch={"max_drop": 0.12}, record=tmp_path / "part.mcap")
    resumed = learn(6, evaluate_final=False, resume_from=tmp_path / "part.mcap")
    assert np.array_equal(resumed.returns, whole.returns)
    assert np.array_equal(resumed.policy.params_flat, whole.policy.params_flat)
    assert resumed.policy.catch == whole.policy.catch
    with pytest.raises(ResumeError, match="another catch"):
        learn(6, resume_from=tmp_path / "part.mcap", catch="model")
    with pytest.raises(ResumeError, match="another catch"):
        learn(6, resume_from=tmp_path / "part.mcap", catch="none")
