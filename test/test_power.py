"""PoWER behind the shared EpisodicOptimizer interface: update rule, memory, exploration,
returns <= 0, convergence on a toy 1-D DMP task, determinism and resuming."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ballcup_ros.learning.policy_search import (EpisodicOptimizer, available_optimizers, make_optimizer,
                                       optimizer_from_state)
from ballcup_ros.learning.power import PoWER

ROOT = Path(__file__).resolve().parents[1]


from _toy_task import C_TASK, N_BASIS, VIA_IDX, VIA_Y, _A, _B, dmp_rollout, toy_return  # noqa: E402,F401


def run(opt, n, f=toy_return):
    for _ in range(n):
        theta = opt.ask()
        opt.tell(theta, f(theta))
    return opt


def test_toy_task_is_linear_and_its_optimum_is_one():
    theta = np.random.default_rng(1).normal(0, 300, N_BASIS)
    np.testing.assert_allclose(dmp_rollout(theta), _A + _B @ theta, atol=1e-9)
    th_star = np.linalg.lstsq(_B[VIA_IDX], VIA_Y - _A[VIA_IDX], rcond=None)[0]
    assert toy_return(th_star) == pytest.approx(1.0, abs=1e-12)
    assert toy_return(np.zeros(N_BASIS)) < 0.4          # the imitation-only start is poor


# -- core, no ROS ------------------------------------------------------------------------------

@pytest.mark.process
def test_imports_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import ballcup_ros.learning.power, ballcup_ros.task.reward, ballcup_ros.learning.policy_search\n"
            "from ballcup_ros.learning.power import PoWER\n"
            "assert sys.modules['rclpy'] is None\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_registry():
    assert "power" in available_optimizers()
    opt = make_optimizer("power", np.zeros(3), np.random.default_rng(0), sigma=1.0)
    assert isinstance(opt, PoWER) and isinstance(opt, EpisodicOptimizer)
    assert opt.name == "power" and opt.batch_size == 1 and opt.n_params == 3
    with pytest.raises(ValueError, match="unknown name 'nope'.*power"):
        make_optimizer("nope", np.zeros(3), 0)


# -- the update rule --------------------------------------------------------------------------

def test_zero_exploration_leaves_theta_unchanged():
    theta0 = np.linspace(-2.0, 3.0, 217)
    opt = PoWER(theta0, np.random.default_rng(0), sigma=0.0)
    for r in [0.3, 0.0, 1.0, 0.7, 1e-3]:
        p = opt.ask()
        assert np.array_equal(p, theta0)
        opt.tell(p, r)
        assert np.array_equal(opt.mean, theta0)


def test_all_zero_returns_leave_theta_unchanged():
    theta0 = np.array([1.0, -2.0, 0.5])
    opt = PoWER(theta0, np.random.default_rng(0), sigma=1.0, n_best=3)
    run(opt, 20, lambda th: 0.0)
    assert np.array_equal(opt.mean, theta0)
    assert opt.memory_returns.tolist() == [0.0, 0.0, 0.0]
    assert np.all(np.isfinite(opt.mean))
    assert opt.update_weights().tolist() == [0.0, 0.0, 0.0]


def test_update_is_return_weighted_average_of_explored_parameters():
    # theta' = theta + sum R_k (theta_k - theta) / sum R_k
    opt = PoWER(np.zeros(2), np.random.default_rng(0), sigma=1.0)
    t1, t2, t3 = np.array([1.0, 2.0]), np.array([-3.0, 0.5]), np.array([10.0, 10.0])
    opt.tell(t1, 0.5)
    np.testing.assert_allclose(opt.mean, t1, rtol=0, atol=1e-15)
    opt.tell(t2, 0.25)
    np.testing.assert_allclose(opt.mean, (0.5 * t1 + 0.25 * t2) / 0.75, rtol=0, atol=1e-14)
    opt.tell(t3, 0.0)                        # zero return: no weight
    np.testing.assert_allclose(opt.mean, (0.5 * t1 + 0.25 * t2) / 0.75, rtol=0, atol=1e-14)


def test_memory_holds_exactly_the_n_best():
    rng = np.random.default_rng(5)
    n_best = 7
    opt = PoWER(np.zeros(4), np.random.default_rng(0), sigma=1.0, n_best=n_best)
    told = []
    for k in range(40):
        p = rng.normal(size=4)
        r = float(rng.uniform(0.0, 1.0))
        opt.tell(p, r)
        told.append((r, p))
        mem = opt.memory
        assert len(mem) == min(k + 1, n_best)
        best = sorted(told, key=lambda e: -e[0])[:n_best]
        assert [r for _, r in mem] == [r for r, _ in best]
        for (pm, _), (_, pb) in zip(mem, best):
            assert np.array_equal(pm, pb)
    # the mean is the return-weighted average of exactly those (all weights >= 1e-6 here)
    R = np.array([r for r, _ in best])
    P = np.stack([p for _, p in best])
    assert R.min() / R.sum() > 1e-6
    np.testing.assert_allclose(opt.mean, R @ P / R.sum(), atol=1e-12)


def test_ties_keep_the_older_rollout():
    opt = PoWER(np.zeros(1), 0, sigma=1.0, n_best=2)
    opt.tell([1.0], 0.5)
    opt.tell([2.0], 0.5)
    opt.tell([3.0], 0.5)                   # equal to the worst stored: not admitted
    assert [p[0] for p, _ in opt.memory] == [1.0, 2.0]


def test_samples_of_tiny_weight_are_discarded():
    far = np.full(3, 1e3)
    opt = PoWER(np.zeros(3), 0, sigma=1.0, min_weight=1e-6)
    opt.tell(np.ones(3), 1.0)
    opt.tell(far, 1e-9)                    # weight ~1e-9 < 1e-6: left out
    np.testing.assert_allclose(opt.mean, np.ones(3), rtol=0, atol=1e-12)
    assert len(opt.memory) == 2            # ... but still in the memory
    assert opt.update_weights().tolist() == [1.0, 0.0]
    # without discarding it would pull the mean by ~1e-9 * 1e3 = 1e-6
    keep = PoWER(np.zeros(3), 0, sigma=1.0, min_weight=0.0)
    keep.tell(np.ones(3), 1.0)
    keep.tell(far, 1e-9)
    np.testing.assert_allclose(keep.mean, (np.ones(3) + 1e-9 * far) / (1 + 1e-9), atol=1e-15)
    assert abs(keep.mean[0] - 1.0) > 5e-7


def test_negative_returns():
    opt = PoWER(np.zeros(2), 0, sigma=1.0)
    with pytest.raises(ValueError, match="returns >= 0"):
        opt.tell([1.0, 1.0], -0.1)
    assert opt.n_episodes == 0 and opt.memory == []
    clip = PoWER(np.zeros(2), 0, sigma=1.0, negative_returns="clip")
    clip.tell([1.0, 1.0], 0.5)
    clip.tell([5.0, 5.0], -3.0)
    assert clip.memory_returns.tolist() == [0.5, 0.0]
    np.testing.assert_allclose(clip.mean, [1.0, 1.0], atol=1e-15)
    assert clip.best_return == 0.5


def test_tell_validation():
    opt = PoWER(np.zeros(3), 0, sigma=1.0)
    with pytest.raises(ValueError, match=r"params: expected shape \(3,\), got \(2,\)"):
        opt.tell([1.0, 2.0], 1.0)
    with pytest.raises(ValueError, match="params: contains non-finite"):
        opt.tell([1.0, np.nan, 2.0], 1.0)
    for bad in [np.nan, np.inf, "1", None, [1.0]]:
        with pytest.raises(ValueError, match="ret"):
            opt.tell([1.0, 2.0, 3.0], bad)
    assert opt.n_episodes == 0


# -- exploration -------------------------------------------------------------------------------

def test_exploration_statistics_match_sigma():
    sigma = np.array([0.1, 1.0, 10.0])
    mean = np.array([5.0, -5.0, 0.0])
    opt = PoWER(mean, np.random.default_rng(0), sigma=sigma)
    draws = np.stack([opt.ask() for _ in range(20000)])
    # 20000 draws: standard errors ~0.7 % of sigma on the std, ~0.7 % of sigma on the mean
    np.testing.assert_allclose(draws.std(axis=0), sigma, rtol=0.03)
    assert np.all(np.abs(draws.mean(axis=0) - mean) < 4 * sigma / np.sqrt(20000))
    assert np.array_equal(opt.mean, mean)         # asking alone changes nothing


def test_adaptive_variance_rule():
    # sigma^2' = sum R (theta_k - theta)^2 / sum R over the memory, relative to the mean
    # before the update, clipped to [0.1, 10] sigma0^2
    opt = PoWER(np.zeros(3), 0, sigma=1.0, exploration="adaptive")
    opt.tell([1.0, 2.0, 0.1], 1.0)              # eps^2 = [1, 4, 0.01] -> clip 0.01 to 0.1
    np.testing.assert_allclose(opt.sigma ** 2, [1.0, 4.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(opt.mean, [1.0, 2.0, 0.1], atol=1e-15)
    # second rollout: theta = [1, 2, 0.1]; memory {([1,2,.1], 1), ([1,6,.1], 3)}
    opt.tell([1.0, 6.0, 0.1], 3.0)
    # eps = [0,0,0] (R=1) and [0,4,0] (R=3): var = [0, 12, 0] -> clipped [0.1, 10, 0.1]
    np.testing.assert_allclose(opt.sigma ** 2, [0.1, 10.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(opt.mean, [1.0, 2.0 + 3 * 4.0 / 4.0, 0.1], atol=1e-12)


def test_decaying_exploration():
    opt = PoWER(np.zeros(2), 0, sigma=[1.0, 2.0], exploration="decay", decay=0.5,
                sigma_min=[0.2, 0.0])
    expected = []
    for k in range(1, 6):
        opt.tell(opt.ask(), 0.5)
        expected = np.maximum(np.array([1.0, 2.0]) * 0.5 ** k, [0.2, 0.0])
        np.testing.assert_allclose(opt.sigma, expected, rtol=1e-15)
    assert opt.sigma[0] == 0.2


def test_option_validation_names_the_option():
    z = np.zeros(4)
    cases = [
        (dict(sigma=-1.0), "sigma: got -1.0"),
        (dict(sigma=[1.0, 1.0]), r"sigma: got shape \(2,\); allowed: .*\(4,\)"),
        (dict(sigma=[1.0, -1.0, 1.0, 1.0]), "sigma: element 1"),
        (dict(sigma=np.nan), "sigma"),
        (dict(sigma=1.0, n_best=0), "n_best: got 0; allowed: an integer >= 1"),
        (dict(sigma=1.0, n_best=2.5), "n_best"),
        (dict(sigma=1.0, min_weight=0.2), r"min_weight: got 0.2; allowed: .*\[0, 0.1\)"),
        (dict(sigma=1.0, min_weight=-1e-3), "min_weight"),
        (dict(sigma=1.0, exploration="cma"), "exploration: got 'cma'"),
        (dict(sigma=1.0, adapt_bounds=(2.0, 1.0)), "adapt_bounds"),
        (dict(sigma=1.0, adapt_bounds=0.1), "adapt_bounds"),
        (dict(sigma=1.0, decay=0.0), r"decay: got 0.0; allowed: a number in \(0, 1\]"),
        (dict(sigma=1.0, sigma_min=-0.1), "sigma_min"),
        (dict(sigma=1.0, negative_returns="shift"), "negative_returns: got 'shift'"),
    ]
    for kwargs, pattern in cases:
        with pytest.raises(ValueError, match=pattern):
            PoWER(z, 0, **kwargs)
    with pytest.raises(ValueError, match=r"mean: expected shape \(n_params,\)"):
        PoWER(np.zeros((2, 2)), 0, sigma=1.0)
    with pytest.raises(ValueError, match="rng"):
        PoWER(z, np.random.RandomState(0), sigma=1.0)


# -- convergence on the toy DMP task -------------------------------------------------------------

def test_converges_on_toy_dmp_task_fixed_seed():
    opt = run(PoWER(np.zeros(N_BASIS), np.random.default_rng(0), sigma=800.0), 300)
    assert toy_return(opt.mean) > 0.98
    assert opt.best_return > 0.98


def test_converges_on_toy_dmp_task_across_seeds():
    finals = [toy_return(run(PoWER(np.zeros(N_BASIS), np.random.default_rng(s), sigma=800.0),
                             500).mean) for s in range(10, 18)]
    assert min(finals) > 0.9
    assert np.mean(finals) > 0.98


def test_adaptive_exploration_also_improves_on_toy_task():
    start = toy_return(np.zeros(N_BASIS))
    finals = [toy_return(run(PoWER(np.zeros(N_BASIS), s, sigma=800.0, exploration="adaptive"),
                             300).mean) for s in range(4)]
    assert np.mean(finals) > 0.93 > start


def test_works_with_217_parameters():
    # 7 joints x 31 basis functions; a smooth bowl around a random target. Random search in
    # 217 dimensions is slow, so only ask for clear progress in 300 rollouts.
    target = np.random.default_rng(2).normal(0.0, 1.0, 217)
    f = lambda th: float(np.exp(-0.5 * np.sum((th - target) ** 2) / 217))
    opt = PoWER(np.zeros(217), 0, sigma=0.3)
    run(opt, 300, f)
    assert opt.mean.shape == (217,) and opt.sigma.shape == (217,)
    assert len(opt.memory) == 10
    assert np.linalg.norm(opt.mean - target) < 0.85 * np.linalg.norm(target)


# -- determinism and resuming ----------------------------------------------------------------------

def test_same_seed_same_asks():
    a = PoWER(np.zeros(5), np.random.default_rng(42), sigma=1.0)
    b = PoWER(np.zeros(5), 42, sigma=1.0)
    c = PoWER(np.zeros(5), 43, sigma=1.0)
    f = lambda th: float(np.exp(-np.sum((th - 1) ** 2)))
    for _ in range(30):
        pa, pb, pc = a.ask(), b.ask(), c.ask()
        assert np.array_equal(pa, pb) and not np.array_equal(pa, pc)
        a.tell(pa, f(pa)), b.tell(pb, f(pb)), c.tell(pc, f(pc))
    assert np.array_equal(a.mean, b.mean)


@pytest.mark.parametrize("options", [
    dict(sigma=300.0),
    dict(sigma=[300.0] * N_BASIS, exploration="adaptive", n_best=5),
    dict(sigma=500.0, exploration="decay", decay=0.97, sigma_min=50.0, negative_returns="clip"),
])
def test_state_dict_round_trip_continues_bit_identically(options):
    k, n = 37, 40
    reference = PoWER(np.zeros(N_BASIS), np.random.default_rng(7), **options)
    asks_ref = []
    for _ in range(k + n):
        p = reference.ask()
        asks_ref.append(p)
        reference.tell(p, toy_return(p))

    first = run(PoWER(np.zeros(N_BASIS), np.random.default_rng(7), **options), k)
    saved = json.dumps(first.state_dict())            # JSON-serialisable, e.g. to a file
    del first                                           # the run is killed at episode k
    for resumed in (optimizer_from_state(json.loads(saved)),
                    _load_into_fresh(json.loads(saved), options)):
        assert resumed.n_episodes == k
        for i in range(n):
            p = resumed.ask()
            assert np.array_equal(p, asks_ref[k + i])
            resumed.tell(p, toy_return(p))
        assert np.array_equal(resumed.mean, reference.mean)
        assert np.array_equal(resumed.sigma, reference.sigma)
        assert resumed.state_dict() == json.loads(json.dumps(reference.state_dict()))


def _load_into_fresh(state, options):
    fresh = make_optimizer("power", np.zeros(N_BASIS), np.random.default_rng(12345), **options)
    fresh.load_state_dict(state)
    return fresh


def test_state_dict_contents_and_mismatches():
    opt = run(PoWER(np.zeros(3), 0, sigma=1.0),
              5, lambda th: float(np.exp(-th @ th)))
    s = opt.state_dict()
    json.dumps(s, allow_nan=False)
    assert s["algorithm"] == "power" and s["n_params"] == 3 and s["n_episodes"] == 5
    assert s["rng"] == json.loads(json.dumps(opt.rng.bit_generator.state))
    assert len(s["algorithm_state"]["memory"]) == 5
    with pytest.raises(ValueError, match=r"state\['options'\].*sigma"):
        PoWER(np.zeros(3), 0, sigma=2.0).load_state_dict(s)
    with pytest.raises(ValueError, match=r"state\['n_params'\]: expected 4, got 3"):
        PoWER(np.zeros(4), 0, sigma=1.0).load_state_dict(s)
    with pytest.raises(ValueError, match=r"state\['algorithm'\]"):
        PoWER(np.zeros(3), 0, sigma=1.0).load_state_dict({**s, "algorithm": "cmaes"})


def test_resume_before_tell_reasks_the_interrupted_episode():
    opt = run(PoWER(np.zeros(3), 3, sigma=1.0), 4, lambda th: 0.5)
    saved = opt.state_dict()
    interrupted = opt.ask()                 # the episode dies before its tell
    again = optimizer_from_state(saved).ask()
    assert np.array_equal(interrupted, again)


# -- credit="time": the per-time-step update with the return-to-go ----------------------------

def test_time_credit_of_ones_is_the_episodic_update():
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    a = PoWER(np.zeros(N_BASIS), rng_a, sigma=300.0, n_best=4, exploration="adaptive")
    b = PoWER(np.zeros(N_BASIS), rng_b, sigma=300.0, n_best=4, exploration="adaptive", credit="time")
    for _ in range(30):
        pa, pb = a.ask(), b.ask()
        np.testing.assert_allclose(pa, pb, rtol=1e-12, atol=1e-9)
        a.tell(pa, toy_return(pa))
        b.tell(pb, toy_return(pb), credit=np.ones(N_BASIS))
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(b.sigma, a.sigma, rtol=1e-12, atol=1e-9)


def test_time_credit_weights_each_parameter_by_its_return_to_go():
    # two rollouts; parameter 0 acts before the reward in both, parameter 1 only in the first,
    # parameter 2 never: theta'_i = sum_k R_k c_ki theta_ki / sum_k R_k c_ki, 2 stays put
    opt = PoWER(np.zeros(3), np.random.default_rng(0), sigma=1.0, exploration="adaptive", credit="time")
    t1, t2 = np.array([1.0, 2.0, 3.0]), np.array([-1.0, 4.0, 5.0])
    opt.tell(t1, 0.5, credit=[1.0, 1.0, 0.0])
    opt.tell(t2, 0.25, credit=[1.0, 0.0, 0.0])
    expected0 = (0.5 * 1.0 + 0.25 * -1.0) / 0.75
    np.testing.assert_allclose(opt.mean, [expected0, 2.0, 0.0], rtol=0, atol=1e-14)
    # adaptive sigma: the same weighting of (theta_k - theta)^2 around the mean before the
    # update (after the first tell: [1, 2, 0]); the uncredited parameter keeps sigma_0 = 1
    var0 = (0.5 * (1.0 - 1.0) ** 2 + 0.25 * (-1.0 - 1.0) ** 2) / 0.75
    np.testing.assert_allclose(opt.sigma, np.sqrt(np.clip([var0, 0.0, 1.0], 0.1, 10.0)), atol=1e-14)


def test_time_credit_state_round_trip_and_bad_credit():
    def tell(opt, p):
        opt.tell(p, toy_return(p), credit=np.linspace(1.0, 0.0, N_BASIS))
    ref = PoWER(np.zeros(N_BASIS), np.random.default_rng(5), sigma=300.0, credit="time")
    for _ in range(20):
        tell(ref, ref.ask())
    saved = json.loads(json.dumps(ref.state_dict()))
    resumed = optimizer_from_state(saved)
    for _ in range(10):
        p, q = ref.ask(), resumed.ask()
        assert np.array_equal(p, q)
        tell(ref, p)
        tell(resumed, q)
    assert np.array_equal(ref.mean, resumed.mean)
    for bad in ([1.0] * (N_BASIS - 1), [2.0] * N_BASIS, [float("nan")] * N_BASIS):
        with pytest.raises(ValueError, match="credit"):
            ref.tell(ref.ask(), 0.5, credit=bad)
    with pytest.raises(ValueError, match="credit"):
        PoWER(np.zeros(2), sigma=1.0, credit="step")


def test_retell_ranks_the_memory_by_the_mean_of_each_entrys_evaluations():
    """Re-evaluating the best rollout of a noisy robot: its return becomes the mean of its
    evaluations, the memory is re-ranked, the mean is the return-weighted memory again."""
    import numpy as np
    from ballcup_ros.learning.power import PoWER
    opt = PoWER(np.zeros(2), rng=np.random.default_rng(0), sigma=1.0, n_best=3)
    opt.tell(np.array([1.0, 0.0]), 1.0)          # a lucky one
    opt.tell(np.array([0.0, 1.0]), 0.8)
    assert np.array_equal(opt.reevaluation_params(), [1.0, 0.0])
    opt.retell(np.array([1.0, 0.0]), 0.2)        # its luck did not repeat: mean 0.6
    assert opt.memory_returns.tolist() == [0.8, 0.6]
    assert opt.memory_evaluations == [1, 2]
    assert np.allclose(opt.mean, (0.8 * np.array([0.0, 1.0]) + 0.6 * np.array([1.0, 0.0])) / 1.4)
    assert opt.n_episodes == 3
    state = opt.state_dict()
    again = PoWER(np.zeros(2), rng=np.random.default_rng(0), sigma=1.0, n_best=3)
    again.load_state_dict(state)
    assert again.memory_evaluations == [1, 2] and np.array_equal(again.mean, opt.mean)
    with pytest.raises(ValueError, match="not in the memory"):
        opt.retell(np.array([5.0, 5.0]), 0.1)
    with pytest.raises(ValueError, match="empty"):
        PoWER(np.zeros(2), sigma=1.0).reevaluation_params()


@pytest.mark.slow
def test_learning_with_reevaluation_is_deterministic_and_resumes(tmp_path):
    import numpy as np
    from ballcup_ros.learning.loop import learn
    from ballcup_ros.sim.simulator import BallCupSim

    def sim():
        return BallCupSim({"perturbation": {"enabled": True}}, rng=np.random.default_rng(5))
    whole = learn(6, seed=3, sim=sim(), reevaluate_every=3, evaluate_final=False, record=tmp_path / "a.mcap")
    seen = []
    again = learn(6, seed=3, sim=sim(), reevaluate_every=3, evaluate_final=False,
                  on_episode=lambda log, record: seen.append(bool(log.details.get("reevaluated"))))
    assert np.array_equal(whole.returns, again.returns) and np.array_equal(whole.weights, again.weights)
    assert [bool(e.details.get("reevaluated")) for e in whole.episodes] == [False, False, True] * 2
    assert seen == [False, False, True] * 2                  # the callbacks (recording) see it too
    # resumed (on the nominal sim: a perturbed sim's draws restart with the process) mid-cadence
    nominal = learn(6, seed=3, reevaluate_every=3, evaluate_final=False)
    learn(4, seed=3, reevaluate_every=3, evaluate_final=False, record=tmp_path / "part.mcap")
    resumed = learn(6, reevaluate_every=3, evaluate_final=False, resume_from=tmp_path / "part.mcap")
    assert np.array_equal(resumed.returns, nominal.returns) and np.array_equal(resumed.weights, nominal.weights)
    with pytest.raises(ValueError, match="reevaluate_every"):
        learn(2, reevaluate_every=1)
    with pytest.raises(ValueError, match="cannot re-evaluate"):
        learn(2, algorithm="reinforce", reevaluate_every=2)
