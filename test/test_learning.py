"""The learning loop on the direct path: seeded determinism, bookkeeping, aborted episodes."""
import numpy as np
import pytest

from ballcup_ros.task.episode import DirectRobot
from ballcup_ros.learning.loop import (EpisodeAborted, LearningLoop, learn, first_catch_index,
                                  regular_success_index)
from ballcup_ros.learning.policy_search import make_optimizer

from _graph import swing_dmp


def test_regular_success_is_the_end_of_the_first_window_of_8_in_10():
    s = [0] * 5 + [1, 1, 0, 1, 1, 1, 1, 0, 1, 1] + [0] * 5
    assert regular_success_index(s) == 15          # episodes 6..15 hold 8 catches
    assert regular_success_index([1] * 9) is None   # fewer than 10 episodes
    assert regular_success_index([1, 0] * 10) is None
    assert first_catch_index([0, 0, 1]) == 3 and first_catch_index([0, 0]) is None


def test_learn_is_deterministic_under_a_seed():
    dmp = swing_dmp()
    a = learn(episodes=3, seed=4, dmp=dmp, evaluate_final=False, sigma=5.0)
    b = learn(episodes=3, seed=4, dmp=dmp, evaluate_final=False, sigma=5.0)
    c = learn(episodes=3, seed=5, dmp=dmp, evaluate_final=False, sigma=5.0)
    assert np.array_equal([e.params for e in a.episodes], [e.params for e in b.episodes])
    assert not np.array_equal([e.params for e in a.episodes], [e.params for e in c.episodes])
    assert a.weights.shape == (7, 31)
    assert len(a.returns) == len(a.successes) == 3
    assert a.seed == 4 and a.algorithm == "power" and a.options["sigma"] == 5.0


def test_learn_is_importable_from_the_package_top_level():
    import ballcup_ros
    from ballcup_ros import learn as top_level_learn
    assert top_level_learn is learn and "learn" in dir(ballcup_ros)


def test_learn_rejects_bad_arguments():
    with pytest.raises(ValueError, match="episodes"):
        learn(episodes=0, dmp=swing_dmp())
    with pytest.raises(ValueError, match="sigma"):
        learn(episodes=1, dmp=swing_dmp(), sigma=-1.0)


class FlakyRobot:
    """Aborts the first try of every second episode."""

    def __init__(self):
        self.inner, self.calls, self.seen = DirectRobot(), 0, []

    def run(self, dmp):
        self.calls += 1
        self.seen.append(dmp.weights_flat.copy())
        if self.calls % 3 == 2:
            raise EpisodeAborted("made-up gap")
        return self.inner.run(dmp)


def test_aborted_episodes_are_retried_with_the_same_weights_and_not_learned_from():
    dmp = swing_dmp()
    robot = FlakyRobot()
    opt = make_optimizer("power", dmp.weights_flat, np.random.default_rng(0), sigma=5.0)
    aborts = []
    loop = LearningLoop(robot, dmp, opt, robot.inner.cup_geometry,
                        on_abort=lambda p, e, k: aborts.append(k))
    for _ in range(3):
        loop.step()
    assert opt.n_episodes == 3                      # only complete episodes reach the optimizer
    assert len(aborts) == 1 and robot.calls == 4
    assert np.array_equal(robot.seen[1], robot.seen[2])   # the retry ran the same weights
    assert [log.attempts for log in loop.logs] == [1, 2, 1]


def test_k_rollouts_per_sample_run_the_same_parameters_and_tell_their_mean_return():
    from ballcup_ros.sim.simulator import BallCupSim
    dmp = swing_dmp()
    sim = BallCupSim({"perturbation": {"enabled": True}}, rng=np.random.default_rng(3))
    opt = make_optimizer("power", dmp.weights_flat, np.random.default_rng(0), sigma=5.0)
    told = []
    tell = opt.tell
    opt.tell = lambda params, ret, **kw: (told.append((params.copy(), ret)), tell(params, ret, **kw))
    loop = LearningLoop(DirectRobot(sim), dmp, opt, DirectRobot().cup_geometry, rollouts_per_sample=3,
                        keep_records=True)
    loop.step()
    loop.step()
    assert len(loop.logs) == 6 and [log.index for log in loop.logs] == list(range(6))
    for j, (params, ret) in enumerate(told):
        group = loop.logs[3 * j:3 * j + 3]
        assert all(np.array_equal(log.params, params) for log in group)
        assert ret == pytest.approx(np.mean([log.reward for log in group]))
    # the toy varied: the same parameters did not all give one miss distance
    assert len({tuple(log.result.record.ball_pos[-1]) for log in loop.logs[:3]}) == 3
    # learn() counts episodes, not samples; and refuses what it cannot resume
    h = learn(episodes=5, seed=1, dmp=dmp, sim=sim, evaluate_final=False, rollouts_per_sample=2)
    assert len(h.episodes) == 5 and np.array_equal(h.episodes[0].params, h.episodes[1].params)
    with pytest.raises(ValueError, match="rollouts_per_sample"):
        LearningLoop(DirectRobot(), dmp, opt, DirectRobot().cup_geometry, rollouts_per_sample=0)
    with pytest.raises(ValueError, match="credit"):
        LearningLoop(DirectRobot(), dmp, make_optimizer("power", dmp.weights_flat, 0, sigma=5.0, credit="time"),
                     DirectRobot().cup_geometry, rollouts_per_sample=2)


def test_phase_scaled_exploration_gives_each_basis_a_comparable_effect():
    from ballcup_ros.learning.loop import exploration_sigma
    dmp = swing_dmp()
    uniform = exploration_sigma(dmp, 2.0, "uniform")
    phase = exploration_sigma(dmp, 2.0, "phase")
    assert np.all(uniform == 2.0) and uniform.shape == (7 * 31,)
    np.testing.assert_allclose(phase.reshape(7, 31), 2.0 / np.tile(dmp.centers, (7, 1)))
    # the forcing term scales a weight by the phase x ~ the centre: sigma * x stays ~ sigma
    np.testing.assert_allclose(phase.reshape(7, 31)[0] * dmp.centers, 2.0)
    with pytest.raises(ValueError, match="sigma_scaling"):
        exploration_sigma(dmp, 2.0, "log")


def test_reward_credit_is_the_share_of_each_basis_before_the_reward():
    from ballcup_ros.learning.loop import reward_credit
    dmp = swing_dmp()
    n = dmp.n_basis
    assert np.array_equal(reward_credit(dmp, None), np.zeros(dmp.n_weights))
    np.testing.assert_allclose(reward_credit(dmp, dmp.duration + 1.0), 1.0)
    shares = [reward_credit(dmp, t)[:n] for t in np.linspace(0.0, dmp.duration, 9)]
    assert all(np.all(b >= a - 1e-15) for a, b in zip(shares, shares[1:]))      # grows with t_c
    c = reward_credit(dmp, 0.5 * dmp.duration)
    assert np.array_equal(c, np.tile(c[:n], dmp.n_joints))                    # same per joint
    # the time of each basis centre: x(t_i) = c_i; early bases are mostly before, late after
    t_centre = np.log(dmp.centers) / np.log(dmp.phase(1.0))        # x = exp(-a t) = c_i
    early, late = t_centre < 0.3 * dmp.duration, t_centre > 0.7 * dmp.duration
    assert np.all(c[:n][early] > 0.9) and np.all(c[:n][late] < 0.1)
