"""The comparison baselines behind the shared EpisodicOptimizer interface: REINFORCE with the
optimal baseline, eNAC, eRWR, finite differences and CMA-ES (from the ``cma`` package).

For each: registry, options checks, zero exploration, known answers of the update, clear
improvement on the toy 1-D DMP task of ``test_power.py`` (copied here), determinism and a
bit-identical resume from a JSON state saved mid-batch.

Run ``python test/test_baselines.py --tune`` for the toy-task tuning of ``docs/baselines.md``
(about half a minute; not part of the test run).
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ballcup_ros.learning.cmaes import CMAES, _decode
from ballcup_ros.learning.enac import ENAC, enac_gradient
from ballcup_ros.learning.erwr import ERWR, erwr_weights
from ballcup_ros.learning.finite_differences import FiniteDifferences, fd_gradient
from ballcup_ros.learning.policy_search import (EpisodicOptimizer, available_optimizers, make_optimizer,
                                       optimizer_from_state)
from ballcup_ros.learning.reinforce import Reinforce, reinforce_gradient

ROOT = Path(__file__).resolve().parents[1]

from _toy_task import (C_TASK, N_BASIS, START, VIA_IDX, VIA_Y, _A, _B,  # noqa: E402,F401
                       dmp_rollout, toy_return)


def run(opt, n, f=toy_return):
    rets = []
    for _ in range(n):
        theta = opt.ask()
        r = f(theta)
        opt.tell(theta, r)
        rets.append(r)
    return opt, np.array(rets)


# -- the algorithms and their toy-tuned settings (docs/baselines.md) ------------------------------

NAMES = ["reinforce", "enac", "erwr", "fd", "cmaes"]
CLASSES = {"reinforce": Reinforce, "enac": ENAC, "erwr": ERWR, "fd": FiniteDifferences,
           "cmaes": CMAES}
#: the settings chosen by the toy tuning (tune() below); the non-sigma ones are the defaults
TUNED = {
    "reinforce": dict(sigma=25.0, alpha=3.0),
    "enac": dict(sigma=50.0, alpha=1.0),
    "erwr": dict(sigma=100.0, beta=900.0),
    "fd": dict(sigma=12.5, alpha=3.0),
    "cmaes": dict(sigma=100.0),
}
#: options exercising the non-default branches, for the resume tests
VARIANTS = [
    ("reinforce", dict(sigma=100.0)),
    ("reinforce", dict(sigma=[100.0] * 5 + [50.0] * 5, alpha=0.3, batch_size=7, step="plain")),
    ("enac", dict(sigma=100.0)),
    ("enac", dict(sigma=80.0, alpha=0.5, batch_size=12, ridge=0.0, step="plain")),
    ("erwr", dict(sigma=100.0)),
    ("erwr", dict(sigma=[60.0] * N_BASIS, batch_size=6, transform="linear")),
    ("fd", dict(sigma=100.0)),
    ("fd", dict(sigma=50.0, batch_size=12, perturbation="sign", ridge=1e-3, step="plain", alpha=0.3)),
    ("cmaes", dict(sigma=100.0)),
    ("cmaes", dict(sigma=[100.0] * 5 + [30.0] * 5, batch_size=6, cma_options={"CMA_diagonal": True})),
]


# -- registry and core ---------------------------------------------------------------------------

def test_registry():
    names = available_optimizers()
    for name in NAMES + ["power"]:
        assert name in names
    for name in NAMES:
        opt = make_optimizer(name, np.zeros(3), np.random.default_rng(0), sigma=1.0)
        assert isinstance(opt, CLASSES[name]) and isinstance(opt, EpisodicOptimizer)
        assert opt.name == name and opt.n_params == 3
        assert opt.batch_size == 10                 # the default for every batch method
        assert type(opt)(np.zeros(3), 0, **opt.options()).options() == opt.options()


@pytest.mark.process
def test_imports_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import numpy as np\n"
            "from ballcup_ros.learning.policy_search import make_optimizer\n"
            f"for name in {NAMES!r}:\n"
            "    make_optimizer(name, np.zeros(2), 0, sigma=1.0).ask()\n"
            "assert sys.modules['rclpy'] is None\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# -- zero exploration ------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["reinforce", "enac", "erwr", "fd"])
def test_zero_exploration_leaves_theta_unchanged(name):
    theta0 = np.linspace(-2.0, 3.0, 217)
    opt = make_optimizer(name, theta0, np.random.default_rng(0), sigma=0.0, batch_size=4)
    rng = np.random.default_rng(1)
    for _ in range(12):                             # three full batches
        p = opt.ask()
        assert np.array_equal(p, theta0)
        opt.tell(p, float(rng.normal()) if name != "erwr" else float(rng.uniform()))
        assert np.array_equal(opt.mean, theta0)
    assert opt.n_updates == 3


def test_partly_zero_sigma_freezes_those_parameters():
    sigma = np.array([1.0, 0.0, 2.0, 0.0])
    f = lambda th: float(np.exp(-np.sum((th - 3.0) ** 2) / 10))
    for name in ["reinforce", "enac", "erwr", "fd"]:
        opt, _ = run(make_optimizer(name, np.zeros(4), 0, sigma=sigma), 60, f)
        assert opt.mean[1] == 0.0 and opt.mean[3] == 0.0, name
        assert np.all(opt.mean[[0, 2]] != 0.0), name


def test_cmaes_needs_exploration():
    with pytest.raises(ValueError, match=r"sigma: got 0.0; allowed: a number > 0"):
        CMAES(np.zeros(3), 0, sigma=0.0)
    with pytest.raises(ValueError, match=r"sigma: element 1 is 0.0; allowed: .*> 0"):
        CMAES(np.zeros(3), 0, sigma=[1.0, 0.0, 1.0])


# -- known answers ---------------------------------------------------------------------------------

def _linear_batch(K, n, sigma, seed=0):
    rng = np.random.default_rng(seed)
    c = rng.normal(size=n)
    theta = rng.normal(size=n)
    eps = rng.standard_normal((K, n)) * sigma
    R = (theta + eps) @ c
    return c, theta, eps, R


def test_reinforce_gradient_on_a_linear_return_converges_to_c():
    sigma = np.array([0.5, 1.0, 2.0, 0.3, 1.5])
    c, _, eps, R = _linear_batch(40000, 5, sigma)
    g = reinforce_gradient(eps, R, sigma)
    assert np.dot(g, c) / np.linalg.norm(g) / np.linalg.norm(c) > 0.999
    np.testing.assert_allclose(g, c, rtol=0.05, atol=0.02)
    # the error shrinks like 1/sqrt(K) (unbiased estimator): K x100 -> error about /10
    errs = []
    for K in (100, 10000):
        c, _, eps, R = _linear_batch(K, 5, sigma, seed=3)
        errs.append(np.linalg.norm(reinforce_gradient(eps, R, sigma) - c) / np.linalg.norm(c))
    assert errs[1] < errs[0] / 4 and errs[1] < 0.05


def test_reinforce_optimal_baseline_formula_and_offset_invariance():
    rng = np.random.default_rng(4)
    eps, R, sigma = rng.normal(size=(6, 3)), rng.normal(size=6), np.array([1.0, 2.0, 0.5])
    psi = eps / sigma ** 2
    b = (psi ** 2 * R[:, None]).sum(0) / (psi ** 2).sum(0)
    expected = (psi * (R[:, None] - b)).mean(0)
    np.testing.assert_allclose(reinforce_gradient(eps, R, sigma), expected, rtol=1e-13)
    np.testing.assert_allclose(reinforce_gradient(eps, R + 1e3, sigma), expected, rtol=1e-9, atol=1e-9)


def test_enac_recovers_the_natural_gradient_of_a_linear_return_exactly():
    # R = c.theta_k exactly, so [w; J] = [sigma^2 c; c.theta] solves the regression with 0 error
    sigma = np.array([0.5, 1.0, 2.0, 0.3, 1.5])
    c, theta, eps, R = _linear_batch(8, 5, sigma)
    w, J = enac_gradient(eps, R, sigma, ridge=0.0)
    np.testing.assert_allclose(w, sigma ** 2 * c, rtol=1e-10, atol=1e-12)
    assert J == pytest.approx(float(theta @ c), rel=1e-10)
    w2, _ = enac_gradient(eps, R, sigma, ridge=1e-9)
    np.testing.assert_allclose(w2, sigma ** 2 * c, rtol=1e-6, atol=1e-8)


def test_reinforce_and_enac_step_along_c_with_the_normalized_length():
    n, sigma, alpha = 6, 0.7, 0.25
    c = np.arange(1.0, n + 1)
    f = lambda th: float(c @ th)
    for cls in (Reinforce, ENAC):
        opt = cls(np.zeros(n), 0, sigma=sigma, alpha=alpha, batch_size=400 if cls is Reinforce else 10)
        run(opt, opt.batch_size, f)
        step = opt.mean
        assert np.linalg.norm(step) == pytest.approx(alpha * sigma * np.sqrt(n), rel=1e-12)
        cos = step @ c / np.linalg.norm(step) / np.linalg.norm(c)
        assert cos > (0.99 if cls is Reinforce else 0.999999), cls


def test_plain_steps_are_alpha_sigma2_gradient():
    n, sigma, alpha = 4, 0.5, 0.3
    c = np.array([1.0, -2.0, 0.5, 3.0])
    f = lambda th: float(c @ th)
    enac, _ = run(ENAC(np.zeros(n), 0, sigma=sigma, alpha=alpha, step="plain", ridge=0.0), 10, f)
    np.testing.assert_allclose(enac.mean, alpha * sigma ** 2 * c, rtol=1e-9)
    fd, _ = run(FiniteDifferences(np.zeros(n), 0, sigma=sigma, alpha=alpha, step="plain", ridge=0.0), 10, f)
    np.testing.assert_allclose(fd.mean, alpha * sigma ** 2 * c, rtol=1e-9)
    rf = Reinforce(np.zeros(n), 0, sigma=sigma, alpha=alpha, step="plain")
    run(rf, 10, f)
    np.testing.assert_allclose(rf.mean, alpha * sigma ** 2 * rf.last_gradient, rtol=1e-12)


def test_erwr_moves_theta_to_the_sample_carrying_all_the_return():
    theta0 = np.zeros(5)
    for transform, options in (("linear", {}), ("exp", {"beta": 1e4})):
        opt = ERWR(theta0, 0, sigma=1.0, batch_size=6, transform=transform, **options)
        asked = [opt.ask() for _ in range(6)]
        for i, p in enumerate(asked):
            opt.tell(p, 0.9 if i == 3 else 0.0)
        np.testing.assert_allclose(opt.mean, asked[3], rtol=0, atol=1e-12)
        assert opt.last_weights[3] == pytest.approx(1.0)


def test_erwr_update_is_the_transformed_return_weighted_mean_of_the_batch():
    P = np.array([[1.0, 0.0], [0.0, 2.0], [-1.0, 1.0]])
    R = np.array([0.2, 0.5, 0.1])
    for transform, u in (("linear", R), ("exp", np.exp(10.0 * (R - R.max())))):
        np.testing.assert_allclose(erwr_weights(R, transform, 10.0), u / u.sum(), rtol=1e-14)
        opt = ERWR(np.zeros(2), 0, sigma=1.0, batch_size=3, beta=10.0, transform=transform)
        for p, r in zip(P, R):
            opt.tell(p, r)
        np.testing.assert_allclose(opt.mean, u @ P / u.sum(), rtol=1e-14, atol=1e-15)
    # batch-wise and memory-less (not PoWER): the second batch alone decides
    opt = ERWR(np.zeros(2), 0, sigma=1.0, batch_size=2, transform="linear")
    opt.tell([10.0, 10.0], 1.0), opt.tell([10.0, 10.0], 1.0)
    opt.tell([1.0, 1.0], 0.1), opt.tell([3.0, 3.0], 0.1)
    np.testing.assert_allclose(opt.mean, [2.0, 2.0], rtol=1e-14)


def test_erwr_returns():
    lin = ERWR(np.zeros(2), 0, sigma=1.0, batch_size=2, transform="linear")
    with pytest.raises(ValueError, match="needs returns >= 0"):
        lin.tell([1.0, 1.0], -0.5)
    assert lin.n_episodes == 0 and lin.batch_position == 0
    lin.tell([1.0, 1.0], 0.0), lin.tell([2.0, 2.0], 0.0)           # all zero: no move
    assert np.array_equal(lin.mean, np.zeros(2))
    ex = ERWR(np.zeros(2), 0, sigma=1.0, batch_size=2, beta=2.0)    # any sign; shift-invariant
    ex.tell([1.0, 0.0], -1000.0), ex.tell([0.0, 1.0], -999.0)
    w = np.exp(2.0 * np.array([-1.0, 0.0]))
    np.testing.assert_allclose(ex.mean, w / w.sum(), rtol=1e-14)


def test_fd_recovers_the_gradient_of_a_quadratic():
    rng = np.random.default_rng(0)
    n = 6
    M = rng.normal(size=(n, n))
    H = M @ M.T + n * np.eye(n)
    a, theta = rng.normal(size=n), rng.normal(size=n)
    f = lambda th: float(-0.5 * (th - a) @ H @ (th - a))
    grad = -H @ (theta - a)
    for perturbation in ("gaussian", "sign"):
        for sigma, tol in ((1e-2, 0.05), (1e-4, 5e-4)):
            opt = FiniteDifferences(theta, rng, sigma=sigma, batch_size=3 * n + 1,
                                    perturbation=perturbation, ridge=0.0)
            run(opt, opt.batch_size, f)
            g = opt.last_gradient
            assert np.linalg.norm(g - grad) < tol * np.linalg.norm(grad), (perturbation, sigma)
    # linear return: exact
    D = rng.normal(size=(n, n))
    np.testing.assert_allclose(fd_gradient(D, D @ grad), grad, rtol=1e-10)


def test_fd_batch_starts_with_the_reference():
    opt = FiniteDifferences(np.array([1.0, 2.0]), 0, sigma=0.5, batch_size=3)
    for _ in range(2):
        ref = opt.ask()
        assert np.array_equal(ref, opt.mean)
        assert np.array_equal(opt.ask(), ref)        # asking the reference draws nothing
        opt.tell(ref, 1.0)
        p1 = opt.ask()
        assert not np.array_equal(p1, opt.mean)
        opt.tell(p1, 0.5), opt.tell(opt.ask(), 0.7)
    with pytest.raises(ValueError, match="reference and must be the current mean"):
        opt.tell(opt.mean + 1.0, 1.0)
    assert opt.n_episodes == 6 and opt.batch_position == 0
    signs = FiniteDifferences(np.zeros(50), 0, sigma=0.3, perturbation="sign")
    signs.tell(signs.ask(), 0.0)
    assert set(np.round(np.abs(signs.ask()), 12)) == {0.3}


def test_offsets_in_the_returns_do_not_change_the_updates():
    f = lambda th: float(np.exp(-np.sum((th - 1.0) ** 2)))
    for name in NAMES:
        a, _ = run(make_optimizer(name, np.zeros(4), 3, sigma=0.5), 40, f)
        b, _ = run(make_optimizer(name, np.zeros(4), 3, sigma=0.5), 40, lambda th: f(th) - 7.0)
        np.testing.assert_allclose(a.mean, b.mean, rtol=1e-6, atol=1e-6, err_msg=name)


def test_cmaes_maximises_and_leaves_the_global_random_state_alone():
    target = np.array([1.0, -2.0, 0.5, 3.0, 0.0])
    f = lambda th: -float(np.sum((th - target) ** 2))
    before = np.random.get_state()[1].copy()
    opt, _ = run(CMAES(np.zeros(5), 0, sigma=1.0), 800, f)
    assert np.array_equal(np.random.get_state()[1], before)
    assert np.linalg.norm(opt.mean - target) < 1e-3
    assert opt.n_updates == 80 and opt.step_size < 1e-2
    assert np.array_equal(opt.mean, opt.es.result.xfavorite)


def test_cmaes_hands_out_the_population_in_order():
    opt = CMAES(np.zeros(3), 0, sigma=1.0, batch_size=4)
    pop = opt.population
    for i in range(4):
        p = opt.ask()
        assert np.array_equal(p, pop[i]) and np.array_equal(opt.ask(), p)   # ask changes nothing
        opt.tell(p, float(i))
    assert opt.n_updates == 1 and not np.array_equal(opt.population[0], pop[0])


# -- the toy task -----------------------------------------------------------------------------------

#: floors for the fixed-seed toy runs (observed values in docs/baselines.md)
TOY_FLOOR = {"reinforce": (0.85, 0.8), "enac": (0.8, 0.78), "erwr": (0.97, 0.9),
             "fd": (0.85, 0.83), "cmaes": (0.98, 0.85)}


@pytest.mark.parametrize("name", NAMES)
def test_improves_clearly_on_toy_task_fixed_seed(name):
    opt, rets = run(make_optimizer(name, np.zeros(N_BASIS), np.random.default_rng(0), **TUNED[name]), 300)
    final_floor, late_floor = TOY_FLOOR[name]
    assert START < 0.4
    assert toy_return(opt.mean) > final_floor
    assert rets[-100:].mean() > late_floor
    assert opt.best_return > 0.85


# -- determinism and resuming -------------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_asks(name):
    a = make_optimizer(name, np.zeros(5), np.random.default_rng(42), sigma=1.0)
    b = make_optimizer(name, np.zeros(5), 42, sigma=1.0)
    c = make_optimizer(name, np.zeros(5), 43, sigma=1.0)
    f = lambda th: float(np.exp(-np.sum((th - 1) ** 2)))
    differ = False
    for _ in range(35):
        pa, pb, pc = a.ask(), b.ask(), c.ask()
        assert np.array_equal(pa, pb)
        differ |= not np.array_equal(pa, pc)
        a.tell(pa, f(pa)), b.tell(pb, f(pb)), c.tell(pc, f(pc))
    assert differ
    assert np.array_equal(a.mean, b.mean)


def _comparable(state):
    """The state with CMA-ES's pickled ES (holds wall-clock timers) left out."""
    s = json.loads(json.dumps(state))
    s["algorithm_state"].pop("es", None)
    return s


def _assert_same_es(a, b):
    for attr in ("mean", "sigma", "countiter", "countevals"):
        assert np.array_equal(getattr(a, attr), getattr(b, attr)), attr
    for attr in ("pc", "D", "dC"):
        if hasattr(a, attr):
            assert np.array_equal(getattr(a, attr), getattr(b, attr)), attr
    assert np.array_equal(a.sigma_vec.scaling, b.sigma_vec.scaling)
    # the sampler's covariance (C, B, ... for the full sampler; the diagonal one is in dC)
    arrays = [k for k, v in vars(a.sm).items() if isinstance(v, np.ndarray)]
    assert arrays or hasattr(a, "dC")
    for k in arrays:
        assert np.array_equal(getattr(a.sm, k), getattr(b.sm, k)), k
    assert a.opts["randn"].generator.bit_generator.state == b.opts["randn"].generator.bit_generator.state


@pytest.mark.parametrize("name,options", VARIANTS)
def test_state_dict_round_trip_mid_batch_continues_bit_identically(name, options):
    k, n = 37, 45                       # 37: mid-batch for every batch size used here
    reference = make_optimizer(name, np.zeros(N_BASIS), np.random.default_rng(7), **options)
    asks_ref = []
    for _ in range(k + n):
        p = reference.ask()
        asks_ref.append(p)
        reference.tell(p, toy_return(p))

    first, _ = run(make_optimizer(name, np.zeros(N_BASIS), np.random.default_rng(7), **options), k)
    assert first.batch_position != 0
    saved = json.dumps(first.state_dict(), allow_nan=False)
    del first
    fresh = make_optimizer(name, np.zeros(N_BASIS), np.random.default_rng(12345), **options)
    fresh.load_state_dict(json.loads(saved))
    for resumed in (optimizer_from_state(json.loads(saved)), fresh):
        assert resumed.n_episodes == k
        for i in range(n):
            p = resumed.ask()
            assert np.array_equal(p, asks_ref[k + i])
            resumed.tell(p, toy_return(p))
        assert np.array_equal(resumed.mean, reference.mean)
        assert _comparable(resumed.state_dict()) == _comparable(reference.state_dict())
        if name == "cmaes":
            _assert_same_es(resumed.es, reference.es)
            _assert_same_es(_decode(resumed.state_dict()["algorithm_state"]["es"]), reference.es)


@pytest.mark.parametrize("name", NAMES)
def test_resume_before_tell_reasks_the_interrupted_episode(name):
    opt, _ = run(make_optimizer(name, np.zeros(3), 3, sigma=1.0), 14, lambda th: 0.5)
    saved = json.loads(json.dumps(opt.state_dict()))
    interrupted = opt.ask()
    assert np.array_equal(optimizer_from_state(saved).ask(), interrupted)


@pytest.mark.parametrize("name", NAMES)
def test_state_mismatches_are_refused(name):
    opt, _ = run(make_optimizer(name, np.zeros(3), 0, sigma=1.0), 5, lambda th: 0.5)
    s = opt.state_dict()
    with pytest.raises(ValueError, match=r"state\['options'\].*sigma"):
        make_optimizer(name, np.zeros(3), 0, sigma=2.0).load_state_dict(s)
    with pytest.raises(ValueError, match=r"state\['n_params'\]: expected 4, got 3"):
        make_optimizer(name, np.zeros(4), 0, sigma=1.0).load_state_dict(s)
    other = "power" if name != "power" else "cmaes"
    with pytest.raises(ValueError, match=r"state\['algorithm'\]"):
        make_optimizer(name, np.zeros(3), 0, sigma=1.0).load_state_dict({**s, "algorithm": other})


def test_cmaes_state_checks_the_cma_version():
    opt = CMAES(np.zeros(3), 0, sigma=1.0)
    s = json.loads(json.dumps(opt.state_dict()))
    s["algorithm_state"]["cma_version"] = "0.0.1"
    with pytest.raises(ValueError, match="same cma version"):
        CMAES(np.zeros(3), 0, sigma=1.0).load_state_dict(s)


@pytest.mark.parametrize("name", NAMES)
def test_works_with_217_parameters(name):
    target = np.random.default_rng(2).normal(0.0, 1.0, 217)
    f = lambda th: float(np.exp(-0.5 * np.sum((th - target) ** 2) / 217))
    # smoke test: progress, not tuning (the toy-tuned step sizes are far too long here)
    options = {"reinforce": dict(alpha=0.3), "enac": dict(alpha=0.3), "fd": dict(alpha=0.3),
               "erwr": dict(beta=100.0), "cmaes": {}}[name]
    opt, rets = run(make_optimizer(name, np.zeros(217), 0, sigma=0.3, **options), 100, f)
    assert opt.mean.shape == (217,) and opt.n_updates == 10
    assert np.linalg.norm(opt.mean - target) < 0.99 * np.linalg.norm(target)
    json.dumps(opt.state_dict(), allow_nan=False)


# -- option checks ----------------------------------------------------------------------------------

def test_option_validation_names_the_option():
    z = np.zeros(4)
    common = [
        (dict(sigma=-1.0), "sigma: got -1.0"),
        (dict(sigma=[1.0, 1.0]), r"sigma: got shape \(2,\); allowed: .*\(4,\)"),
        (dict(sigma=np.nan), "sigma"),
        (dict(sigma="big"), "sigma: got 'big'"),
        (dict(sigma=1.0, batch_size=1.5), "batch_size: got 1.5; allowed: an integer >= "),
        (dict(sigma=1.0, batch_size=True), "batch_size"),
    ]
    per = {
        "reinforce": [(dict(sigma=1.0, alpha=0.0), "alpha: got 0.0; allowed: a number > 0"),
                      (dict(sigma=1.0, step="adam"), r"step: got 'adam'; allowed: \['normalized', 'plain'\]"),
                      (dict(sigma=1.0, batch_size=1), "batch_size: got 1; allowed: an integer >= 2")],
        "enac": [(dict(sigma=1.0, alpha=np.inf), "alpha"),
                 (dict(sigma=1.0, ridge=-1e-3), "ridge: got -0.001; allowed: a number >= 0"),
                 (dict(sigma=1.0, step=1), "step: got 1")],
        "erwr": [(dict(sigma=1.0, beta=-1.0), "beta: got -1.0; allowed: a number > 0"),
                 (dict(sigma=1.0, transform="rank"), r"transform: got 'rank'; allowed: \['exp', 'linear'\]"),
                 (dict(sigma=1.0, batch_size=0), "batch_size: got 0; allowed: an integer >= 1")],
        "fd": [(dict(sigma=1.0, perturbation="uniform"), "perturbation: got 'uniform'"),
               (dict(sigma=1.0, ridge="a"), "ridge"), (dict(sigma=1.0, alpha=-2), "alpha: got -2")],
        "cmaes": [(dict(sigma=1.0, cma_options={"popsize": 5}), r"cma_options: got \['popsize'\]"),
                  (dict(sigma=1.0, cma_options={"bogus": 1}), r"cma_options: unknown cma option\(s\) \['bogus'\]"),
                  (dict(sigma=1.0, cma_options={"CMA_diagonal": object()}), "cma_options: .*JSON"),
                  (dict(sigma=1.0, cma_options=[1]), "cma_options: got \\[1\\]")],
    }
    for name in NAMES:
        for kwargs, pattern in common + per[name]:
            with pytest.raises(ValueError, match=pattern):
                make_optimizer(name, z, 0, **kwargs)
    with pytest.raises(TypeError):
        make_optimizer("reinforce", z, 0)            # sigma is required, as for PoWER


# -- the toy tuning of docs/baselines.md (python test/test_baselines.py --tune) ------------------------

TUNE_SIGMAS = [25.0, 50.0, 100.0, 200.0, 400.0, 800.0]
TUNE_SECOND = {"power": None, "cmaes": None,
               "reinforce": ("alpha", [0.3, 1.0, 3.0, 10.0]), "enac": ("alpha", [0.3, 1.0, 3.0, 10.0]),
               "fd": ("alpha", [0.3, 1.0, 3.0, 10.0]), "erwr": ("beta", [10.0, 30.0, 100.0, 300.0])}
TUNE_SEEDS = range(1000, 1005)
TUNE_BUDGET = 300


def _score(name, options):
    online, final = [], []
    for seed in TUNE_SEEDS:
        opt, rets = run(make_optimizer(name, np.zeros(N_BASIS), seed, **options), TUNE_BUDGET)
        online.append(rets.mean())
        final.append(toy_return(opt.mean))
    return float(np.mean(online)), float(np.mean(final))


def _extend(grid, i):
    """One more factor-step beyond the edge i (0 or -1) of a geometric grid."""
    if i == 0:
        return [grid[0] ** 2 / grid[1]] + grid
    return grid + [grid[-1] ** 2 / grid[-2]]


def tune(names=("power", "reinforce", "enac", "erwr", "fd", "cmaes"), out=print):
    """The toy-task tuning protocol of docs/baselines.md; returns {name: (best options, table)}."""
    results = {}
    for name in names:
        second = TUNE_SECOND[name]
        sigmas = list(TUNE_SIGMAS)
        values = [None] if second is None else list(second[1])
        table, extended = {}, set()
        while True:
            for s in sigmas:
                for v in values:
                    if (s, v) not in table:
                        opts = {"sigma": s} if v is None else {"sigma": s, second[0]: v}
                        table[(s, v)] = _score(name, opts)
            best = max(table, key=lambda key: table[key][0])
            s, v = best
            grew = False
            for grid, val, tag in ((sigmas, s, "sigma"), (values, v, "second")):
                if val is None or len(grid) < 2:
                    continue
                for i in (0, -1):
                    if val == grid[i] and (tag, i) not in extended:
                        extended.add((tag, i))
                        new = _extend(grid, i)
                        grid[:] = new
                        grew = True
            if not grew:
                break
        s, v = best
        opts = {"sigma": s} if v is None else {"sigma": s, second[0]: v}
        results[name] = (opts, table)
        out(f"{name}: best {opts}: online {table[best][0]:.3f}, final {table[best][1]:.3f} "
            f"({len(table)} settings)")
        for (s, v), (on, fi) in sorted(table.items(), key=lambda kv: -kv[1][0]):
            out(f"    sigma={s:g}" + ("" if v is None else f" {second[0]}={v:g}")
                + f": online {on:.3f} final {fi:.3f}")
    return results


if __name__ == "__main__":
    if "--tune" in sys.argv:
        tune()
    else:
        sys.exit(pytest.main([__file__, "-q", "-p", "no:warnings"]))
