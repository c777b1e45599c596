"""The Gymnasium environments (ballcup_ros.envs, ballcup_ros.ros.gym_env): Gymnasium's own
checker, registration in a fresh interpreter, determinism under a seed, the episodic
environment against ``rollout()`` and ``learn()``, the step environment against the episodic
one, agents that only know Gymnasium (cma, a random policy), vector environments, bad input,
and the environment over ROS against the direct one."""
from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import ballcup_ros.envs  # noqa: E402,F401 - registers the ids
from ballcup_ros.envs.episodic import BallInCupEnv  # noqa: E402
from ballcup_ros.envs.step import BallInCupStepEnv  # noqa: E402
from ballcup_ros.learning.loop import learn, reward_credit  # noqa: E402
from ballcup_ros.learning.policy_search import optimizer_class  # noqa: E402
from ballcup_ros.task.episode import default_dmp, rollout  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402


def _check(env) -> list[str]:
    """Gymnasium's checker; returns its warnings (it fails by raising)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return [str(w.message) for w in caught]


def test_the_episodic_env_passes_gymnasiums_checker():
    env = gym.make("ballcup_ros/BallInCup-v0").unwrapped
    _check(env)
    assert env.action_space.shape == (7 * 31,) and env.observation_space.shape == (10,)


@pytest.mark.parametrize("kwargs", [{}, {"control": "torque"}, {"residual": True}],
                         ids=["acceleration", "torque", "residual"])
def test_the_step_env_passes_gymnasiums_checker(kwargs):
    env = gym.make("ballcup_ros/BallInCupStep-v0", **kwargs).unwrapped
    _check(env)
    assert env.observation_space.shape == ((27,) if kwargs.get("residual") else (26,))
    assert env.action_space.shape == (7,)


@pytest.mark.process
def test_make_works_in_a_fresh_interpreter_and_the_package_does_not_import_gymnasium(spawn):
    code = ("import sys, ballcup_ros\n"
            "assert 'gymnasium' not in sys.modules\n"
            "import gymnasium\n"
            "env = gymnasium.make('ballcup_ros.envs:ballcup_ros/BallInCup-v0')\n"
            "obs, info = env.reset(seed=0)\n"
            "obs, r, term, trunc, info = env.step(env.action_space.sample() * 0)\n"
            "assert term and not trunc and r > 0, (r, term)\n"
            "print('OK', sorted(i for i in gymnasium.registry if i.startswith('ballcup_ros/')))\n")
    child = spawn.run([sys.executable, "-c", code], timeout=120)
    assert child.returncode == 0 and "OK" in child.stdout(), child.output()
    assert "ballcup_ros/BallInCupStep-v0" in child.stdout() and "ballcup_ros/BallInCupRos-v0" in child.stdout()


def test_reset_seed_draws_what_rollout_seed_draws():
    """Perturbations on: reset(seed=k) then the imitated weights return rollout(seed=k)'s reward,
    bit for bit, and the observed ball start is that episode's (it swings with the seed)."""
    env = BallInCupEnv(perturbed=True)
    zero = np.zeros(env.action_space.shape)
    starts = []
    for k in (3, 4):
        obs, info = env.reset(seed=k)
        _, reward, *_, step_info = env.step(zero)
        expected = rollout(default_dmp(), seed=k, catch="model")   # the env's default
        assert reward == expected.reward
        assert step_info["episode_params"] == expected.record.info["episode_params"] == info["episode_params"]
        assert np.array_equal(obs[7:], expected.record.ball_pos[0])
        starts.append(obs[7:])
    assert not np.array_equal(*starts)
    again, _ = env.reset(seed=3)
    assert np.array_equal(again[7:], starts[0])


@pytest.mark.slow
def test_powers_run_through_the_episodic_env_reproduces_learn():
    """PoWER from this project, driven through the Gymnasium API (absolute weights), returns
    what learn() returns for the same seed."""
    episodes, seed = 6, 2
    history = learn(episodes, seed=seed, evaluate_final=False)
    env = gym.make("ballcup_ros/BallInCup-v0", relative=False).unwrapped
    dmp = default_dmp()
    optimizer, _ = optimizer_class("power").for_learning(dmp=dmp, rng=np.random.default_rng(seed), sim=env.sim)
    env.reset(seed=seed)
    returns = []
    for _ in range(episodes):
        params = optimizer.ask()
        _, reward, terminated, _, info = env.step(params)
        assert terminated
        if getattr(optimizer, "uses_credit", False):
            optimizer.tell(params, max(reward, 0.0), credit=reward_credit(dmp, info["t_c"]))
        else:
            optimizer.tell(params, max(reward, 0.0))
        returns.append(reward)
        env.reset()
    assert returns == list(history.returns)


def test_the_step_env_with_zero_residual_replays_the_episodic_episode():
    """The same runner: zero residual accelerations give the episodic env's reward for the
    imitated weights, bit for bit, at the step of its rim crossing, and the same record up to
    the end of the episode (the step env has no catch: the episodic env without it)."""
    episodic = BallInCupEnv(catch="none")
    episodic.reset()
    _, expected, *_, info = episodic.step(np.zeros(episodic.action_space.shape))
    env = BallInCupStepEnv(residual=True)
    obs, _ = env.reset()
    assert obs[-1] == 1.0                                     # the phase at the start
    zero = np.zeros(7)
    total, crossing_step, n = 0.0, None, 0
    while True:
        obs, reward, terminated, truncated, step_info = env.step(zero)
        n += 1
        if reward:
            total, crossing_step = total + reward, n
        if terminated or truncated:
            break
    assert total == expected and step_info["t_c"] == info["t_c"]
    assert crossing_step == episodic._last_tick + 1          # rows k, k+1 cross: found at step k+1
    record = step_info["record"]
    ref = info["record"]
    m = len(record.t)
    for key in ("q", "qd", "ball_pos", "cup_pos"):
        assert np.array_equal(getattr(record, key), getattr(ref, key)[:m]), key
    assert step_info["guarded"] == 0


def test_the_step_env_is_deterministic_under_a_seed():
    def run(seed):
        env = BallInCupStepEnv(perturbed=True)
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(60):
            obs, *_ = env.step(env.action_space.sample() * 0.01)
            out.append(obs)
        return np.array(out)
    a, b, c = run(5), run(5), run(6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_a_random_policy_runs_on_the_step_env_and_the_reference_stays_in_the_limits():
    env = gym.make("ballcup_ros/BallInCupStep-v0")
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    limits = env.unwrapped.limits
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and reward >= 0.0
        if terminated or truncated:
            break
    q_ref = env.unwrapped.stepper.rec["q_ref"][:env.unwrapped.stepper.n]
    assert np.all(q_ref >= limits.lower - 1e-12) and np.all(q_ref <= limits.upper + 1e-12)
    assert info["guarded"] > 0                     # random accelerations at the bounds hit the limits


@pytest.mark.slow
def test_cma_drives_the_episodic_env():
    """An agent that only knows Gymnasium: CMA-ES (the ``cma`` package) on the relative weights."""
    cma = pytest.importorskip("cma")
    env = gym.make("ballcup_ros/BallInCup-v0")
    env.reset(seed=0)
    es = cma.CMAEvolutionStrategy(np.zeros(env.action_space.shape[0]), 20.0,
                                  {"popsize": 4, "seed": 1, "verbose": -9, "maxiter": 2})
    seen = []
    while not es.stop():
        xs = es.ask()
        costs = []
        for x in xs:
            env.reset()
            _, reward, *_ = env.step(np.asarray(x))
            seen.append(reward)
            costs.append(-reward)
        es.tell(xs, costs)
    assert len(seen) == 8 and all(0.0 <= r <= 1.0 for r in seen) and max(seen) > 0


def test_make_vec_runs_two_environments():
    envs = gym.make_vec("ballcup_ros/BallInCup-v0", num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=[0, 1])
    assert obs.shape == (2, 10)
    _, rewards, terminated, _, _ = envs.step(np.zeros((2, 7 * 31)))
    assert rewards.shape == (2,) and rewards[0] == rewards[1] > 0 and terminated.all()
    envs.close()


def test_bad_input_is_refused_with_the_reason():
    env = BallInCupEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(env.action_space.shape))
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(env.action_space.shape, np.nan))
    with pytest.raises(ValueError, match="render_mode"):
        BallInCupEnv(render_mode="human")
    with pytest.raises(ValueError, match="weight_bound"):
        BallInCupEnv(weight_bound=0)
    with pytest.raises(ValueError, match="control"):
        BallInCupStepEnv(control="velocity")
    with pytest.raises(ValueError, match="residual"):
        BallInCupStepEnv(control="torque", residual=True)
    step = BallInCupStepEnv()
    step.reset()
    with pytest.raises(ValueError, match="7 finite"):
        step.step(np.zeros(3))


def test_a_movement_beyond_the_limits_is_refused_with_reward_0():
    env = BallInCupEnv()
    obs, _ = env.reset()
    action = np.zeros(env.action_space.shape)
    action[3 * 31:4 * 31] = 30000.0                # joint 4 far beyond its speed limit
    after, reward, terminated, _, info = env.step(action)
    assert reward == 0.0 and terminated and info["refused"] and info["record"] is None
    assert np.array_equal(after, obs)


def test_render_gives_an_rgb_frame():
    from ballcup_ros.io import render
    try:
        render.check_offscreen()
    except render.RenderError as exc:
        pytest.skip(f"no offscreen OpenGL: {exc}")
    env = BallInCupEnv(render_mode="rgb_array")
    env.reset()
    before = env.render()
    env.step(np.zeros(env.action_space.shape))
    after = env.render()
    assert before.shape == after.shape == (480, 640, 3) and before.dtype == np.uint8
    assert not np.array_equal(before, after) and after.std() > 5
    env.close()
    step = BallInCupStepEnv(render_mode="rgb_array")
    step.reset()
    assert step.render().shape == (480, 640, 3)
    step.close()


def _child_result(spawn, code: str, timeout: float):
    """Run ``code`` in a fresh interpreter (one ROS graph per process) and return the JSON it
    printed after ``RESULT ``."""
    import json
    child = spawn.run([sys.executable, "-c", code], timeout=timeout)
    assert child.returncode == 0, child.output()
    return json.loads(child.stdout().split("RESULT ", 1)[1])


@pytest.mark.ros
def test_the_ros_env_returns_what_the_direct_env_returns(spawn):
    """BallInCupRos-v0 on the lockstep sim composed in a child process: the same observations
    and rewards as the direct environment for the same actions, bit for bit; a refused action
    returns 0 with the reason and does not move the robot. Without the catch: the cup's axis
    travels as a quaternion, a bit off the simulator's own matrix, and a catch's rim crossing
    makes the reward that sensitive (the trajectories with it are bit for bit: test_catch_ros.py)."""
    code = (
        "import json, numpy as np, gymnasium, ballcup_ros.envs\n"
        "env = gymnasium.make('ballcup_ros/BallInCupRos-v0', catch='none')\n"
        "rng = np.random.default_rng(7)\n"
        "actions = [np.zeros(217), rng.normal(0.0, 30.0, 217)]\n"
        "bad = np.zeros(217); bad[93:124] = 30000.0\n"
        "out = []\n"
        "for a in actions + [bad]:\n"
        "    obs, _ = env.reset(seed=0)\n"
        "    obs2, r, term, trunc, info = env.step(a)\n"
        "    out.append({'obs': obs.tolist(), 'r': r, 'term': term, 't_c': info['t_c'], 'refused': info['refused']})\n"
        "env.close()\n"
        "print('RESULT ' + json.dumps(out))\n")
    got = _child_result(spawn, code, timeout=240)
    direct = BallInCupEnv(catch="none")
    rng = np.random.default_rng(7)
    actions = [np.zeros(217), rng.normal(0.0, 30.0, 217)]
    for a, g in zip(actions, got):
        obs, _ = direct.reset(seed=0)
        _, r, term, _, info = direct.step(a)
        assert g["obs"] == obs.tolist() and g["r"] == r and g["t_c"] == info["t_c"] and g["refused"] is None
    assert got[2]["r"] == 0.0 and "wam_j4" in got[2]["refused"]


@pytest.mark.ros
def test_the_step_env_over_ros_returns_what_the_direct_step_env_returns(spawn):
    """BallInCupStepRos-v0 (the lockstep sim composed in a child process): a whole episode of
    the DMP residual with small seeded accelerations gives the direct step environment's
    observations and rewards, bit for bit."""
    code = (
        "import json, numpy as np, gymnasium, ballcup_ros.envs\n"
        "env = gymnasium.make('ballcup_ros/BallInCupStepRos-v0', residual=True).unwrapped\n"
        "rng = np.random.default_rng(3)\n"
        "obs, _ = env.reset(seed=0)\n"
        "out, total = [obs.tolist()], 0.0\n"
        "while True:\n"
        "    obs, r, term, trunc, info = env.step(rng.normal(0.0, 0.5, 7))\n"
        "    total += r\n"
        "    if len(out) < 400: out.append(obs.tolist())\n"
        "    if term or trunc: break\n"
        "out.append(obs.tolist())\n"
        "env.close()\n"
        "print('RESULT ' + json.dumps({'obs': out, 'total': total, 't_c': info['t_c'], 'n': info['t']}))\n")
    got = _child_result(spawn, code, timeout=300)
    env = BallInCupStepEnv(residual=True)
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=0)
    out, total = [obs.tolist()], 0.0
    while True:
        obs, r, term, trunc, info = env.step(rng.normal(0.0, 0.5, 7))
        total += r
        if len(out) < 400:
            out.append(obs.tolist())
        if term or trunc:
            break
    out.append(obs.tolist())
    assert got["n"] == info["t"] and got["t_c"] == info["t_c"] and got["total"] == total
    assert got["obs"] == out


def test_the_step_env_draws_what_rollout_draws_under_a_seed():
    env = BallInCupStepEnv(perturbed=True)
    for k in (3, 4):
        obs, info = env.reset(seed=k)
        expected = rollout(default_dmp(), seed=k).record
        assert info["episode_params"] == expected.info["episode_params"]
        assert np.array_equal(obs[14:17], expected.ball_pos[0])


def test_a_tracking_fault_truncates_the_step_with_reward_0_and_names_it():
    """A movement the arm did not track is not the policy's outcome: reward 0, truncated, the
    reason and the health in info (the ROS env judges the torque node's /torque/health)."""
    from types import SimpleNamespace

    from ballcup_ros.ros.gym_env import BallInCupRosEnv
    env = BallInCupEnv(catch="none")
    zero = np.zeros(env.action_space.shape)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(zero)
    assert terminated and not truncated and reward > 0 and info["tracking_fault"] is None and info["health"] is None
    env._tracking_fault = lambda record: "tracking fault: safety stop (wam_j4 velocity 4.02 beyond 4)"
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(zero)
    assert reward == 0.0 and not terminated and truncated and info["record"] is not None
    assert info["tracking_fault"].startswith("tracking fault: safety stop")
    stop = {"stamp_ns": 1, "violations": [dict(joint="wam_j4", quantity="velocity", value=4.02, limit=4.0)]}
    judge = BallInCupRosEnv._tracking_fault
    ros_env = SimpleNamespace(max_late_share=0.05)
    health = dict(timing="realtime", late_share=0.01, stale_share=0.0, safety_stops=[stop])
    assert "wam_j4 velocity 4.02 beyond 4" in judge(ros_env, SimpleNamespace(info={"health": health}))
    assert judge(ros_env, SimpleNamespace(info={"health": dict(health, safety_stops=[])})) is None
    assert judge(ros_env, SimpleNamespace(info={"health": dict(health, timing="lockstep")})) is None
