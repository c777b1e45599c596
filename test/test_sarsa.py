"""The SARSA route's core (issue 8): ballistic predictor against the simulated slack flight,
the differential IK against MuJoCo's kinematics, the discretisation's coverage, SARSA's update
against hand-computed values, determinism under a seed, Q-table files, bad parameters."""
import mujoco
import numpy as np
import pytest

from ballcup_ros.task import ballistic
from ballcup_ros.common.params import ParameterError
from ballcup_ros.learning.sarsa import Discretiser, SarsaAgent
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.learning.swingup import (build_episode, learn_sarsa, load_sarsa_config, make_discretiser,
                                 run_direct)

from _swingup import PUMPING_OPTIONS, pumping


# -- ballistic flight ---------------------------------------------------------------------------

def _launch(sim, offset, vel):
    """Arm held by gravity torques, the ball launched slack beside the cup; returns the ball's
    path, one row per control tick, and whether the string stayed slack throughout."""
    from ballcup_ros.robot.dynamics import InverseDynamics
    ctrl = InverseDynamics()
    sim.reset()
    p0 = sim.anchor_pos + np.asarray(offset)
    sim.set_ball(p0, vel)
    path, slack = [sim.ball_pos], True
    for _ in range(150):                               # 0.3 s
        sim.step(ctrl.gravity(sim.q))
        path.append(sim.ball_pos)
        slack &= ballistic.string_slack(sim.ball_pos, sim.anchor_pos, sim.string_length)
    return p0, np.array(path), slack


@pytest.mark.parametrize("offset, vel", [((0.0, 0.15, 0.05), (0.0, -0.2, 1.5)),
                                         ((0.0, -0.12, 0.15), (0.1, -0.3, 0.4)),
                                         ((0.05, 0.1, 0.0), (-0.3, 0.0, 2.0))])
def test_ballistic_prediction_matches_the_simulated_slack_flight(offset, vel):
    sim = BallCupSim()
    p0, path, slack = _launch(sim, offset, vel)
    assert slack                                        # nothing but gravity acted on it
    t = np.arange(len(path)) * sim.dt
    predicted = ballistic.position(p0, vel, t)
    err = np.linalg.norm(predicted - path, axis=1)
    assert err.max() < 0.01, err.max()
    # and it really flew: up, then down, by more than the tolerance
    assert np.ptp(path[:, 2]) > 0.05
    # the velocity a mocap stream gives (two positions) predicts as well, from mid-flight
    k = 60
    v = ballistic.velocity_from_positions(path[k - 1], path[k], sim.dt)
    later = ballistic.position(path[k], v, t[k:] - t[k])
    assert np.abs(later - path[k:]).max() < 0.01


def test_crossing_down_agrees_with_the_simulated_crossing():
    sim = BallCupSim()
    p0, path, _ = _launch(sim, (0.0, 0.15, 0.05), (0.0, -0.2, 1.5))
    height = p0[2] + 0.05
    c = ballistic.crossing_down(p0, (0.0, -0.2, 1.5), height)
    # the simulated downward passage, interpolated between ticks
    z = path[:, 2] - height
    i = int(np.flatnonzero((z[:-1] >= 0) & (z[1:] < 0))[0])
    frac = z[i] / (z[i] - z[i + 1])
    t_sim = (i + frac) * sim.dt
    p_sim = path[i] + frac * (path[i + 1] - path[i])
    assert abs(c.time - t_sim) < 0.005
    assert np.linalg.norm(c.position - p_sim) < 0.01
    assert c.velocity[2] < 0


def test_ballistic_closed_forms():
    # apex of a vertical throw: v^2 / 2g; crossing of the start height after 2 v / g
    assert ballistic.apex_height([0, 0, 1.0], [0, 0, 2.0]) == pytest.approx(1.0 + 4.0 / (2 * 9.81))
    c = ballistic.crossing_down([0, 0, 1.0], [1.0, 0, 2.0], 1.0)
    assert c.time == pytest.approx(2 * 2.0 / 9.81)
    assert c.position == pytest.approx([2 * 2.0 / 9.81, 0, 1.0])
    assert c.velocity == pytest.approx([1.0, 0, -2.0])
    assert ballistic.crossing_down([0, 0, 1.0], [0, 0, 1.0], 2.0) is None      # never that high
    # the difference quotient corrected by half a period of gravity is exact on a parabola
    p = ballistic.position([0, 0, 0], [0.5, 0, 3.0], [0.100, 0.102])
    assert ballistic.velocity_from_positions(p[0], p[1], 0.002) == pytest.approx(
        ballistic.velocity([0.5, 0, 3.0], 0.102), abs=1e-12)
    with pytest.raises(ValueError, match="p0"):
        ballistic.crossing_down([0, 0], [0, 0, 1], 0.0)


# -- differential IK ---------------------------------------------------------------------------------

def test_cup_reference_realises_the_commanded_acceleration():
    """Constant sideways acceleration for 0.3 s: MuJoCo's kinematics of the reference postures
    (an independent library) show the rim moving a t^2 / 2 along y, nothing else, the cup's
    orientation held."""
    from ballcup_ros.robot.kinematics import CupKinematics, CupReference
    sim = BallCupSim()
    kin = CupKinematics()
    ref = CupReference(kin, sim.q, sim.dt)
    m, d = sim.model, sim.data
    site = m.site("cup_rim").id

    def rim(q):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        return d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()

    p0, r0 = rim(sim.q)
    np.testing.assert_allclose(kin.pose(sim.q)[0], p0, atol=1e-12)     # the same rim frame
    a = 3.0
    for _ in range(150):
        q, qd, qdd = ref.step([0.0, a, 0.0], [False, True, False])
    p, r = rim(ref.q)
    t = 150 * sim.dt
    assert p[1] - p0[1] == pytest.approx(0.5 * a * t * t, rel=0.02)
    assert abs(p[0] - p0[0]) < 1e-3 and abs(p[2] - p0[2]) < 1e-3
    angle = np.arccos(np.clip((np.trace(r0.T @ r) - 1) / 2, -1, 1))
    assert angle < 1e-3
    # the velocity reference is the integral of the acceleration reference
    assert np.all(np.isfinite(qdd)) and np.abs(ref.qd - qd - qdd * sim.dt).max() < 1e-12


# -- discretisation --------------------------------------------------------------------------------

def test_discretiser_indexes_every_state_and_round_trips():
    disc = Discretiser([[-1.0, 1.0], [0.0]], ["a", "b"])
    assert disc.shape == (3, 2) and disc.n_states == 6
    assert disc.cell([-5.0, -1.0]) == (0, 0)
    assert disc.cell([-1.0, 0.0]) == (1, 1)             # edges belong to the upper bin
    assert disc.cell([1e9, 3.0]) == (2, 1)
    assert sorted({disc.index([x, y]) for x in (-2, 0, 2) for y in (-1, 1)}) == list(range(6))
    assert Discretiser.from_dict(disc.to_dict()) == disc
    with pytest.raises(ValueError, match="increasing"):
        Discretiser([[1.0, 0.0]])
    with pytest.raises(ValueError, match="state must be 2"):
        disc.index([0.0])


def test_discretisation_covers_the_reachable_state_range():
    """Every bin of every state variable is reached by the arm (a hand-written energy-pumping
    swing-up and random actions), and what is reached stays within the physical bounds the
    grid was designed for (|x| <= x_limit, phi in (-pi, pi], |phid| below the free pendulum's
    rate from the top, |xd| below the largest acceleration's over the swing timeout)."""
    cfg = load_sarsa_config()
    disc = make_discretiser(cfg)
    sim = BallCupSim()
    from ballcup_ros.robot.dynamics import InverseDynamics
    ctrl = InverseDynamics()
    visited = []
    for seed, pump in ((0, True), (1, False), (2, False)):
        ep, _ = build_episode(load_sarsa_config({"epsilon": 1.0, **PUMPING_OPTIONS}), np.random.default_rng(seed))
        if pump:
            pumping(ep)
        run_direct(sim, ctrl, ep)
        visited += ep.states
    states = np.array(visited)
    cells = np.array([disc.cell(s) for s in states])
    for i, name in enumerate(disc.names):
        assert set(cells[:, i]) == set(range(disc.shape[i])), (name, sorted(set(cells[:, i])))
    length = 0.4
    assert np.all(np.abs(states[:, 0]) <= cfg["x_limit"] + 0.02)
    assert np.all(np.abs(states[:, 2]) <= np.pi)
    assert np.all(np.abs(states[:, 3]) < 2 * np.sqrt(9.81 / length) * 1.5 + 3.0)
    assert np.all(np.abs(states[:, 1]) < max(np.abs(cfg["accelerations"])) * 1.0)


# -- SARSA ----------------------------------------------------------------------------------------------

def test_one_sarsa_update_gives_the_textbook_value():
    """Two states, two actions. Q(s, a) <- Q + alpha (r + gamma Q(s', a') - Q), by hand."""
    agent = SarsaAgent(2, 2, np.random.default_rng(0), alpha=0.5, gamma=0.9, epsilon=0.0)
    agent.q[:] = [[1.0, 0.0], [0.0, 2.0]]
    delta = agent.update(0, 0, 0.5, 1, 1)
    assert delta == pytest.approx(0.5 + 0.9 * 2.0 - 1.0)          # 1.3
    assert agent.q[0, 0] == pytest.approx(1.0 + 0.5 * 1.3)         # 1.65
    assert agent.q[1, 1] == 2.0 and agent.q[0, 1] == 0.0
    # terminal: no bootstrap
    agent.update(1, 1, 1.0)
    assert agent.q[1, 1] == pytest.approx(2.0 + 0.5 * (1.0 - 2.0))  # 1.5


def test_sarsa_lambda_passes_the_td_error_back_along_the_trace():
    """SARSA(lambda), replacing traces: after (s0,a0) -> (s1,a1) -> terminal, the second TD
    error reaches (s0, a0) scaled by gamma * lambda."""
    agent = SarsaAgent(2, 2, np.random.default_rng(0), alpha=0.5, gamma=0.9, epsilon=0.0, lam=0.8)
    agent.begin_episode()
    agent.update(0, 0, 0.0, 1, 1)                    # delta1 = 0: nothing changes
    assert np.all(agent.q == 0)
    agent.update(1, 1, 1.0)                          # delta2 = 1
    assert agent.q[1, 1] == pytest.approx(0.5)
    assert agent.q[0, 0] == pytest.approx(0.5 * 1.0 * 0.9 * 0.8)   # 0.36
    assert agent.q[0, 1] == 0.0 and agent.q[1, 0] == 0.0


def test_epsilon_greedy_explores_at_the_rate_asked():
    agent = SarsaAgent(1, 5, np.random.default_rng(1), epsilon=0.2)
    agent.q[0] = [0, 0, 1, 0, 0]
    picks = np.array([agent.act(0) for _ in range(5000)])
    assert np.mean(picks != 2) == pytest.approx(0.2 * 4 / 5, abs=0.02)
    assert all(agent.act(0, explore=False) == 2 for _ in range(50))


def test_q_table_saves_and_loads_with_its_bins(tmp_path):
    cfg = load_sarsa_config()
    disc = make_discretiser(cfg)
    a = SarsaAgent(disc.n_states, 5, np.random.default_rng(0))
    a.q[:] = np.random.default_rng(2).normal(size=a.q.shape)
    path = a.save(tmp_path / "q.npz", disc, extra={"seed": 2})
    b = SarsaAgent(disc.n_states, 5, np.random.default_rng(1))
    meta = b.load(path, disc)
    np.testing.assert_array_equal(b.q, a.q)
    assert meta["extra"] == {"seed": 2} and meta["discretiser"]["names"] == ["x", "xd", "phi", "phid"]
    other = make_discretiser(load_sarsa_config({"bins.x": [-0.1, 0.1]}))
    with pytest.raises(ValueError, match="other bins"):
        b.load(path, other)
    with pytest.raises(ValueError, match="shape"):
        SarsaAgent(3, 5, np.random.default_rng(0)).load(path)
    (tmp_path / "junk.npz").write_text("not a table")
    with pytest.raises(ValueError, match="unreadable"):
        b.load(tmp_path / "junk.npz")


def test_learning_is_deterministic_under_a_seed_and_learns_from_what_happened():
    opts = dict(swing_timeout=1.0, evaluate_final=False)
    a = learn_sarsa(3, seed=4, **opts)
    b = learn_sarsa(3, seed=4, **opts)
    c = learn_sarsa(3, seed=5, **opts)
    np.testing.assert_array_equal(a.agent.q, b.agent.q)
    np.testing.assert_array_equal(a.shaped_returns, b.shaped_returns)
    assert [e.details["summary"]["ticks"] for e in a.episodes] == [e.details["summary"]["ticks"] for e in b.episodes]
    assert not np.array_equal(a.agent.q, c.agent.q)
    assert a.seed == 4 and a.algorithm == "sarsa" and len(a.returns) == 3 and a.successes.dtype == bool
    # the table moved only where the agent acted
    assert np.count_nonzero(a.agent.q) > 0
    assert np.all((a.agent.q != 0) <= (a.agent.visits > 0))


def test_learn_dispatches_to_sarsa():
    from ballcup_ros.learning.loop import learn
    h = learn(algorithm="sarsa", episodes=2, seed=1, swing_timeout=0.5, evaluate_final=False)
    assert h.algorithm == "sarsa" and h.returns.shape == (2,) and h.successes.shape == (2,)


# -- bad parameters --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, value, words", [
    ("alpha", 0.0, "(0.0, 1.0]"),
    ("gamma", 1.5, "[0.0, 1.0]"),
    ("epsilon", -0.1, "[0.0, 1.0]"),
    ("accelerations", [-1.0, 0.0, 1.0], "5 strictly increasing"),
    ("direction", [0.0, 0.0, 1.0], "horizontal unit vector"),
    ("bins.phi", [1.0, 0.0], "strictly increasing"),
    ("traces", "dutch", "'replacing'"),
    ("epsilon_min", 0.5, "<= epsilon"),
    ("sim_overrides", "[1, 2]", "JSON object"),
    ("reward.timeout", 1.0, "[-1000000.0, 0.0]"),
    ("centring.kp", -5.0, ">= 0"),
    ("no_such_parameter", 1, "a known parameter"),
])
def test_bad_parameters_are_rejected_naming_them(name, value, words):
    with pytest.raises(ParameterError) as exc:
        load_sarsa_config({name: value})
    assert exc.value.name == name and words in str(exc.value)


def test_bad_agent_arguments_are_rejected():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="alpha"):
        SarsaAgent(2, 2, rng, alpha=0.0)
    with pytest.raises(ValueError, match="rng"):
        SarsaAgent(2, 2, 0)
    agent = SarsaAgent(2, 2, rng)
    with pytest.raises(ValueError, match="state index"):
        agent.update(2, 0, 0.0)
    with pytest.raises(ValueError, match="reward"):
        agent.update(0, 0, float("nan"))
    with pytest.raises(ValueError, match="episodes"):
        learn_sarsa(0)


# -- the swing-up's rewards and actions ------------------------------------------------------------

def _episode(**options):
    ep, _ = build_episode(load_sarsa_config(options), np.random.default_rng(0))
    ep.begin(np.zeros(7))
    ep.length = 0.4
    return ep


def test_potential_is_the_pendulums_energy_in_units_of_reaching_the_top():
    """Phi = E / (2 m g L) with E = m g L (1 - cos phi) + m L^2 phid^2 / 2, the textbook
    pendulum energy: 0 hanging at rest, 1 at the top at rest, 1 at the bottom with the speed
    that just reaches the top (phid = sqrt(4 g / L)), 1/2 horizontal at rest."""
    ep = _episode()
    g, L = 9.81, 0.4
    assert ep.potential(np.array([0.0, 0.0, 0.0, 0.0])) == 0.0
    assert ep.potential(np.array([0.0, 0.0, np.pi, 0.0])) == pytest.approx(1.0)
    assert ep.potential(np.array([0.0, 0.0, -np.pi / 2, 0.0])) == pytest.approx(0.5)
    assert ep.potential(np.array([0.0, 0.0, 0.0, np.sqrt(4 * g / L)])) == pytest.approx(1.0)
    phi, phid = 1.1, -3.0
    energy = g * L * (1 - np.cos(phi)) + 0.5 * L ** 2 * phid ** 2       # per unit mass
    assert ep.potential(np.array([0.0, 0.0, phi, phid])) == pytest.approx(energy / (2 * g * L))


def test_energy_shaping_is_potential_based_so_it_telescopes():
    """With gamma = 1 the shaping rewards of a swing sum to w (Phi_last - Phi_first) whatever
    happened in between (Ng et al. 1999): they cannot be farmed by swinging back and forth."""
    w = 2.5
    ep = _episode(gamma=1.0, **{"reward.energy": w})
    rng = np.random.default_rng(3)
    states = np.column_stack([np.zeros((40, 2)), rng.uniform(-3, 3, 40), rng.uniform(-8, 8, 40)])
    for s in states:
        ep._shape(s)
    expected = w * (ep.potential(states[-1]) - ep.potential(states[0]))
    assert ep.pending_reward == pytest.approx(expected)
    # with gamma < 1 each step's reward is w (gamma Phi' - Phi)
    ep = _episode(gamma=0.9, **{"reward.energy": w})
    ep._shape(states[0])
    ep._shape(states[1])
    assert ep.pending_reward == pytest.approx(w * (0.9 * ep.potential(states[1]) - ep.potential(states[0])))
    # pumping (energy up) pays, braking costs
    ep = _episode(**{"reward.energy": w})
    ep._shape(np.array([0.0, 0.0, 0.5, 1.0]))
    ep._shape(np.array([0.0, 0.0, 0.6, 2.0]))
    assert ep.pending_reward > 0


def test_centring_spring_is_added_to_the_chosen_acceleration():
    """a = a_i - kp x - kd xd along the swing direction, every tick; x and xd from the cup's
    measured positions."""
    from ballcup_ros.learning.swingup import Observation
    kp, kd = 5.0, 2.0
    ep = _episode(**{"centring.kp": kp, "centring.kd": kd})
    asked = []

    class Ref:
        def step(self, acc, free):
            asked.append(np.array(acc))
            return np.zeros(7), np.zeros(7), np.zeros(7)

    ep.ref = Ref()
    ep.agent.act = lambda s, explore=True: 3                  # +3 m/s^2
    axis = np.array([0.0, 0.0, 1.0])
    cup = np.array([0.7, 0.0, 1.3])
    for dy in (0.0, 0.01):
        c = cup + [0.0, dy, 0.0]
        ball = c - ep.kin.rim_height * axis - [0.0, 0.0, 0.4]
        assert ep.tick(Observation(np.zeros(7), np.zeros(7), ball, c, axis)) is not None
    a3 = load_sarsa_config()["accelerations"][3]
    assert asked[0] == pytest.approx([0.0, a3, 0.0])
    xd = 0.01 / ep.dt
    assert asked[1] == pytest.approx([0.0, a3 - kp * 0.01 - kd * xd, 0.0])
