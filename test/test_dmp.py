"""Tests of ballcup_ros.motion.dmp: the discrete DMP, its imitation methods, rollout, persistence
and cross-validation of the basis count. No ROS, no timing assertions."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ballcup_ros.motion.cross_validation import cross_validate_n_basis, imitation_error
from ballcup_ros.motion.dmp import ALPHA_X, ALPHA_Z, BETA_Z, DEFAULT_METHOD, DMP, METHODS
from ballcup_ros.motion.min_jerk import min_jerk_profile

DT = 0.002
T = 3.0
REPO = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- helpers

def minjerk(s):
    return min_jerk_profile(s)[0]


def swing_demo(duration=T, dt=DT):
    """Human-like 7-joint swing: ~1.3 Hz oscillation in an envelope, a pull-up at the end;
    joints 0, 2, 4, 6 barely move and end exactly where they started (goal == start)."""
    t = np.arange(int(round(duration / dt)) + 1) * dt
    q0 = np.array([0.0, 0.6, 0.0, 1.8, 0.0, 0.3, 0.0])
    amp = np.array([0.05, 0.45, 0.02, -0.7, 0.01, 0.35, 0.005])
    phase = np.array([0.0, 0.0, 0.3, 0.4, 0.0, 0.8, 0.0])
    s = t / (0.87 * duration)
    env = np.where(s < 1, np.sin(np.pi * np.clip(s, 0, 1)) ** 2, 0.0)
    osc = env[:, None] * np.sin(2 * np.pi * 1.3 * t[:, None] * T / duration + phase)
    pull = minjerk((t - 0.6 * duration) / (duration / 3))[:, None] * \
        np.array([0.0, -0.3, 0.0, 0.5, 0.0, 0.2, 0.0])
    return t, q0 + amp * osc + pull


def via_point_demo(duration=T, dt=DT, seed=1, n_via=9):
    """Stop-and-go minimum-jerk segments through random via points (hard to imitate)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    tv = np.linspace(0, duration, n_via)
    pts = rng.uniform(-0.8, 0.8, size=(n_via, 7))
    q = np.zeros((len(t), 7))
    for i in range(n_via - 1):
        m = (t >= tv[i]) & (t <= tv[i + 1])
        q[m] = pts[i] + minjerk((t[m] - tv[i]) / (tv[i + 1] - tv[i]))[:, None] * (pts[i + 1] - pts[i])
    return t, q


def random_dmp(n_joints=3, n_basis=15, duration=T, seed=0, scale=150.0):
    rng = np.random.default_rng(seed)
    dmp = DMP(n_joints=n_joints, n_basis=n_basis, duration=duration, dt=DT)
    dmp.start = rng.uniform(-1, 1, n_joints)
    dmp.goal = rng.uniform(-1, 1, n_joints)
    dmp.weights = rng.normal(scale=scale, size=(n_joints, n_basis))
    return dmp


def reference_forcing(weights, n_basis, duration, t):
    """The forcing term written out from algorithms.md, independently of the module."""
    tau = 0.5 / duration
    x = np.exp(-ALPHA_Z / 3 * tau * np.atleast_1d(t))
    c = np.exp(-(ALPHA_Z / 3) * np.linspace(0, 0.5, n_basis))
    d = 1.0 / (0.55 * np.diff(c)) ** 2
    d = np.append(d, d[-1])
    psi = np.exp(-0.5 * d * (x[:, None] - c) ** 2)
    return (psi * x[:, None]) @ np.asarray(weights).T / psi.sum(axis=1)[:, None]


def rk4_rollout(dmp, t_end, h=0.0005):
    """Independent RK4 integration of dz = tau(az(bz(g-y)-z)+f), dy = tau z at step h."""
    tau, g, w = 0.5 / dmp.duration, np.array(dmp.goal), np.array(dmp.weights)
    nj = dmp.n_joints

    def deriv(tt, s):
        y, z = s[:nj], s[nj:]
        f = reference_forcing(w, dmp.n_basis, dmp.duration, tt)[0]
        return np.concatenate([tau * z, tau * (25.0 * (6.25 * (g - y) - z) + f)])

    s = np.concatenate([np.array(dmp.start), np.zeros(nj)])
    out, tt = [s[:nj].copy()], 0.0
    for _ in range(int(round(t_end / h))):
        k1 = deriv(tt, s)
        k2 = deriv(tt + h / 2, s + h / 2 * k1)
        k3 = deriv(tt + h / 2, s + h / 2 * k2)
        k4 = deriv(tt + h, s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        tt += h
        out.append(s[:nj].copy())
    return np.array(out)


# ----------------------------------------------------------------------------- import

@pytest.mark.process
def test_import_without_rclpy():
    code = textwrap.dedent("""
        import sys
        sys.modules['rclpy'] = None          # any 'import rclpy' now raises ImportError
        import ballcup_ros.motion.dmp
        from ballcup_ros.motion.dmp import DMP
        from ballcup_ros.motion.cross_validation import cross_validate_n_basis
        t, q, qd, qdd = DMP(n_joints=2, n_basis=5).rollout()
        assert q.shape == (1501, 2)
        print('ok')
    """)
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_constants_match_algorithms_md():
    assert (ALPHA_Z, BETA_Z) == (25.0, 6.25)
    assert math.isclose(ALPHA_X, 25.0 / 3)
    dmp = DMP(duration=3.0)
    assert math.isclose(dmp.tau, 0.5 / 3.0)
    # the phase reaches exp(-alpha_x / 2) at the duration; centres span [x(T), 1]
    assert math.isclose(float(dmp.phase(3.0)), math.exp(-ALPHA_X / 2), rel_tol=1e-12)
    assert math.isclose(dmp.centers[0], 1.0) and math.isclose(dmp.centers[-1], math.exp(-ALPHA_X / 2))
    c = np.exp(-ALPHA_X * np.linspace(0, 0.5, 31))
    d = 1 / (0.55 * np.diff(c)) ** 2
    np.testing.assert_allclose(dmp.widths, np.append(d, d[-1]), rtol=1e-12)


# ----------------------------------------------------------------------------- rollout

def test_zero_weights_is_critically_damped_point_attractor():
    dmp = DMP(n_joints=3, n_basis=31, duration=2.0, dt=DT)
    dmp.start = [0.5, -1.0, 0.2]
    dmp.goal = [1.5, -1.0, -0.3]
    t, q, qd, qdd = dmp.rollout(t_end=4.0)
    # analytic solution of ydd = -tau az yd + tau^2 az bz (g - y), double root -w, w = 6.25/T
    w = 25.0 / 2 * 0.5 / 2.0
    e0 = np.array(dmp.start) - np.array(dmp.goal)
    ex = np.exp(-w * t)[:, None]
    np.testing.assert_allclose(q, dmp.goal + e0 * (1 + w * t[:, None]) * ex, atol=1e-12)
    np.testing.assert_allclose(qd, e0 * (-w * w * t[:, None]) * ex, atol=1e-11)
    np.testing.assert_allclose(qdd, e0 * w * w * (w * t[:, None] - 1) * ex, atol=1e-10)
    # critically damped: monotone, never overshoots the goal
    assert np.all(np.diff(q[:, 0]) >= 0) and np.all(q[:, 0] <= 1.5 + 1e-15)
    assert np.all(q[:, 1] == -1.0)                   # goal == start: stays put exactly


def test_rollout_grid_start_and_shapes():
    dmp = random_dmp()
    t, q, qd, qdd = dmp.rollout()
    assert t.shape == (1501,) and q.shape == qd.shape == qdd.shape == (1501, 3)
    np.testing.assert_array_equal(t, np.arange(1501) * DT)
    np.testing.assert_array_equal(q[0], dmp.start)
    np.testing.assert_array_equal(qd[0], 0.0)
    t2, q2 = dmp.open_loop(t_end=1.0)
    assert t2.shape == (501,)
    np.testing.assert_allclose(q2, q[:501], atol=1e-12)


def test_rollout_matches_independent_rk4_integration():
    dmp = random_dmp(n_joints=2, n_basis=31, seed=3, scale=300.0)
    ref = rk4_rollout(dmp, 3.0, h=0.0005)[::4]
    _, q, _, _ = dmp.rollout()
    scale = np.abs(ref - np.array(dmp.goal)).max()
    assert scale > 0.1
    assert np.abs(q - ref).max() < 1e-5 * max(scale, 1.0)


def test_velocity_and_acceleration_are_consistent():
    dmp = random_dmp(seed=4)
    t, q, qd, qdd = dmp.rollout()
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[5:-5], qd[5:-5], atol=2e-3)
    np.testing.assert_allclose(np.gradient(qd, t, axis=0)[5:-5], qdd[5:-5], atol=5e-2)
    # qdd is the transformation system's right-hand side at every sample
    tau = dmp.tau
    f = reference_forcing(dmp.weights, dmp.n_basis, dmp.duration, t)
    rhs = tau ** 2 * ALPHA_Z * BETA_Z * (np.array(dmp.goal) - q) - tau * ALPHA_Z * qd + tau ** 2 * f
    np.testing.assert_allclose(qdd, rhs, atol=1e-9)


def test_rollout_is_deterministic_bit_for_bit():
    dmp = random_dmp(seed=5)
    a = dmp.rollout()
    b = dmp.rollout()
    c = DMP.from_dict(json.loads(json.dumps(dmp.to_dict()))).rollout()
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)


def test_temporal_scaling_same_path_at_half_speed():
    fast = random_dmp(n_joints=3, n_basis=21, duration=1.5, seed=6)
    slow = fast.copy()
    slow.duration = 3.0
    assert np.array_equal(slow.weights, fast.weights)
    _, qf, qdf, qddf = fast.rollout()
    _, qs, qds, qdds = slow.rollout()
    assert qs.shape[0] == 2 * qf.shape[0] - 1
    span = np.abs(qf - qf[0]).max()
    np.testing.assert_allclose(qs[::2], qf, atol=1e-5 * max(span, 1))
    np.testing.assert_allclose(qds[::2], qdf / 2, atol=1e-4)
    np.testing.assert_allclose(qdds[::2], qddf / 4, atol=1e-3)


def test_past_duration_the_forcing_is_off_and_the_reference_holds_the_goal():
    dmp = random_dmp(seed=7)
    t, q, qd, qdd = dmp.rollout(t_end=3 * T)
    assert t[-1] == pytest.approx(3 * T)
    for a, b in zip(dmp.rollout(), (t, q, qd, qdd)):                  # a prefix of the longer one
        np.testing.assert_allclose(a, b[:1501], rtol=1e-13, atol=1e-13)
    # after T: the pure critically damped attractor from the state at T (forcing off)
    w = 6.25 / T
    e0, v0 = q[1500] - np.array(dmp.goal), qd[1500]
    s = (t[1500:] - T)[:, None]
    ex = np.exp(-w * s)
    e = (e0 * (1 + w * s) + v0 * s) * ex
    v = (-w * w * s * e0 + v0 * (1 - w * s)) * ex
    np.testing.assert_allclose(q[1500:], dmp.goal + e, atol=1e-9)
    np.testing.assert_allclose(qd[1500:], v, atol=1e-8)
    np.testing.assert_allclose(qdd[1501:], -2 * w * qd[1501:] - w * w * (q[1501:] - dmp.goal), atol=1e-8)
    np.testing.assert_allclose(q[-1], dmp.goal, atol=1e-3 * np.abs(e0).max() + 1e-9)
    # streaming: rows of the prepared rollout, then (goal, 0, 0)
    tp, qp, qdp, qddp = dmp.prepare(t_end=4.0)
    assert len(tp) == 2001
    for k in (0, 1, 777, 1500, 2000):
        rq, rqd, rqdd = dmp.reference(k)
        np.testing.assert_array_equal(rq, qp[k])
        np.testing.assert_array_equal(rqd, qdp[k])
        np.testing.assert_array_equal(rqdd, qddp[k])
    rq, rqd, rqdd = dmp.reference(2001)
    np.testing.assert_array_equal(rq, dmp.goal)
    np.testing.assert_array_equal(rqd, 0.0)
    np.testing.assert_array_equal(rqdd, 0.0)


def test_reference_follows_weight_changes():
    dmp = random_dmp(seed=8)
    t, q, qd, qdd = dmp.prepare()
    np.testing.assert_array_equal(dmp.reference(700)[0], q[700])
    theta = dmp.weights_flat.copy()
    dmp.weights_flat = theta * 0.5
    _, q2, _, _ = dmp.rollout()
    assert not np.allclose(q2[700], q[700])
    np.testing.assert_array_equal(dmp.reference(700)[0], q2[700])
    assert len(dmp.prepare()[0]) == 1501


def test_weights_views_and_setters():
    dmp = random_dmp(n_joints=3, n_basis=5, seed=9)
    np.testing.assert_array_equal(dmp.weights_flat, np.array(dmp.weights).ravel())
    assert dmp.n_weights == 15 and dmp.weights_flat.shape == (15,)
    with pytest.raises(ValueError):
        dmp.weights_flat[0] = 1.0                  # read-only: assign the property instead
    with pytest.raises(ValueError):
        dmp.weights[0, 0] = 1.0
    theta = np.arange(15.0)
    dmp.weights_flat = theta
    np.testing.assert_array_equal(dmp.weights[1], [5, 6, 7, 8, 9])   # joint after joint
    theta[0] = 99.0                                # no aliasing with the caller's array
    assert dmp.weights[0, 0] == 0.0
    np.testing.assert_array_equal(dmp.get_weights(), np.arange(15.0))
    dmp.set_weights(np.ones(15))
    assert np.all(dmp.weights == 1.0)
    dmp.configure(start=[1, 2, 3], goal=[4, 5, 6], duration=2.0)
    assert dmp.duration == 2.0 and list(dmp.start) == [1, 2, 3] and list(dmp.goal) == [4, 5, 6]


# ----------------------------------------------------------------------------- imitation

@pytest.mark.parametrize("method", ["lstsq", "position"])
def test_fit_recovers_known_weights(method):
    true = random_dmp(n_joints=3, n_basis=15, seed=10)
    t, q, qd, qdd = true.rollout()
    dmp = DMP(n_joints=3, n_basis=15, duration=1.0, dt=DT)
    kwargs = {"hold": 0.0} if method == "position" else {}     # true DMP is not at rest at T
    out = dmp.fit(t, q, qd, qdd, method=method, goal=true.goal, regularization=0.0, **kwargs)
    assert out is dmp and dmp.method == method
    assert dmp.duration == pytest.approx(T)
    np.testing.assert_allclose(dmp.weights, true.weights, rtol=1e-5, atol=1e-5 * np.abs(true.weights).max())
    np.testing.assert_allclose(dmp.rollout()[1], q, atol=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_fit_reproduces_dmp_trajectory_from_positions_only(method):
    true = random_dmp(n_joints=3, n_basis=15, seed=11)
    t, q, _, _ = true.rollout()
    dmp = DMP(n_joints=3, n_basis=31).fit(t, q, method=method)
    err = imitation_error(dmp, t, q)
    np.testing.assert_array_equal(dmp.start, q[0])
    np.testing.assert_array_equal(dmp.goal, q[-1])
    limit = {"position": 1e-4, "lstsq": 1e-3, "lwr": 5e-2}[method]
    assert err["rms"].max() < limit, err


def test_imitation_of_swing_demonstration_meets_the_target():
    t, q = swing_demo()
    assert np.array_equal(q[0, [0, 2, 4, 6]], q[-1, [0, 2, 4, 6]])   # goal == start joints
    dmp = DMP(n_joints=7, n_basis=31).fit(t, q)
    assert dmp.method == DEFAULT_METHOD
    err = imitation_error(dmp, t, q)
    assert err["rms"].max() <= 0.005, err["rms"]
    _, qr, qdr, _ = dmp.rollout()
    np.testing.assert_array_equal(qr[0], q[0])                           # starts at its start
    np.testing.assert_allclose(qr[-1], q[-1], atol=0.005)              # ends at its goal
    np.testing.assert_array_equal(dmp.goal, q[-1])
    np.testing.assert_allclose(qdr[-1], 0.0, atol=0.01)                # ... at rest
    _, q_after, _, _ = dmp.rollout(t_end=T + 1.0)                      # and stays there
    np.testing.assert_allclose(q_after[1500:], np.broadcast_to(q[-1], (501, 7)), atol=0.005)


def test_default_method_is_robust_to_measurement_noise():
    t, q = swing_demo()
    noisy = q + np.random.default_rng(0).normal(scale=5e-4, size=q.shape)   # sim's encoder noise
    err = imitation_error(DMP().fit(t, noisy), t, q)
    assert err["rms"].max() <= 0.005, err["rms"]


def test_default_method_is_the_most_accurate_and_lstsq_beats_lwr():
    for t, q in (swing_demo(), via_point_demo()):
        rms = {m: imitation_error(DMP().fit(t, q, method=m), t, q)["rms_all"] for m in METHODS}
        assert rms[DEFAULT_METHOD] == min(rms.values()), rms
        assert rms["lstsq"] < rms["lwr"], rms


def test_fit_with_uneven_time_not_starting_at_zero():
    t, q = swing_demo()
    rng = np.random.default_rng(12)
    keep = np.sort(rng.choice(np.arange(1, len(t) - 1), size=900, replace=False))
    keep = np.concatenate([[0], keep, [len(t) - 1]])
    tu = t[keep] + 10.0 + rng.uniform(-4e-4, 4e-4, size=len(keep)) * (keep % 3 == 1)
    dmp = DMP().fit(tu, q[keep])
    assert dmp.duration == pytest.approx(T)
    assert imitation_error(dmp, tu, q[keep])["rms"].max() <= 0.005


def test_fit_info_and_lwr_is_the_seed_formula():
    t, q = swing_demo()
    dmp = DMP(n_basis=11).fit(t, q, method="lwr")
    assert dmp.fit_info["method"] == "lwr" and dmp.fit_info["n_samples"] == len(t)
    # w_i = sum psi_i x f / sum psi_i x^2, written out
    tau = 0.5 / T
    qd = np.gradient(q, t, axis=0, edge_order=2)
    qdd = np.gradient(qd, t, axis=0, edge_order=2)
    f = qdd / tau ** 2 - ALPHA_Z * (BETA_Z * (q[-1] - q) - qd / tau)
    x = np.exp(-ALPHA_X * tau * t)
    c, d = np.array(dmp.centers), np.array(dmp.widths)
    psi = np.exp(-0.5 * d * (x[:, None] - c) ** 2)
    w = ((psi * x[:, None]).T @ f / (psi.T @ (x * x))[:, None]).T
    np.testing.assert_allclose(dmp.weights, w, rtol=1e-9, atol=1e-9)


# ----------------------------------------------------------------------------- bad inputs

def _raises(match, fn, *args, **kwargs):
    with pytest.raises(ValueError, match=match):
        fn(*args, **kwargs)


def test_bad_inputs_are_rejected_naming_the_variable():
    t, q = swing_demo()
    dmp = DMP()
    bad_t = t.copy(); bad_t[10] = np.nan
    _raises(r"^t must be finite", dmp.fit, bad_t, q)
    back = t.copy(); back[100] = back[99] - 1e-3
    _raises(r"^t must be strictly increasing.*t\[100\]", dmp.fit, back, q)
    _raises(r"^t must have shape \(n_samples,\)", dmp.fit, t[:, None], q)
    _raises(r"^q must have shape \(n_samples, n_joints\) = \(1501, 7\), got \(1501, 6\)",
            dmp.fit, t, q[:, :6])
    bad_q = q.copy(); bad_q[3, 2] = np.inf
    _raises(r"^q must be finite.*\(3, 2\)", dmp.fit, t, bad_q)
    _raises(r"^qd must have shape", dmp.fit, t, q, qd=np.zeros((10, 7)))
    _raises(r"^qdd must be finite", dmp.fit, t, q, qd=np.zeros_like(q), qdd=np.full_like(q, np.nan))
    _raises(r"^method must be one of", dmp.fit, t, q, method="gmr")
    _raises(r"^goal must have shape \(n_joints,\)", dmp.fit, t, q, goal=[0.0])
    _raises(r"^regularization must be", dmp.fit, t, q, regularization=-1.0)
    _raises(r"^weights must have shape \(n_joints, n_basis\) = \(7, 31\), got \(31, 7\)",
            setattr, dmp, "weights", np.zeros((31, 7)))
    _raises(r"^weights_flat must have shape .*\(217,\), got \(216,\)",
            setattr, dmp, "weights_flat", np.zeros(216))
    _raises(r"^weights must be finite", setattr, dmp, "weights", np.full((7, 31), np.nan))
    _raises(r"^start must have shape \(n_joints,\) = \(7,\), got \(6,\)", setattr, dmp, "start", np.zeros(6))
    _raises(r"^goal must be finite", setattr, dmp, "goal", [np.nan] * 7)
    _raises(r"^duration must be a positive", setattr, dmp, "duration", -1.0)
    _raises(r"^duration must be a positive", setattr, dmp, "duration", float("inf"))
    _raises(r"^dt must be <= duration", setattr, dmp, "dt", 10.0)
    _raises(r"^n_basis must be an integer >= 2", DMP, n_basis=1)
    _raises(r"^n_joints must be an integer >= 1", DMP, n_joints=0)
    _raises(r"^t_end must be a finite number >= 0", dmp.rollout, t_end=-1.0)
    _raises(r"^k must be an integer tick >= 0", dmp.reference, -1)
    _raises(r"^k must be an integer tick >= 0", dmp.reference, 1.5)
    _raises(r"^t must have at least 3 samples", dmp.fit, t[:2], q[:2])


# ----------------------------------------------------------------------------- persistence

@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_save_load_round_trip(tmp_path, suffix):
    t, q = swing_demo()
    dmp = DMP().fit(t, q)
    dmp.metadata = {"source": "bags/demo.mcap", "topic": "/joint_states", "note": "imitated"}
    path = dmp.save(tmp_path / f"dmp{suffix}")
    back = DMP.load(path)
    np.testing.assert_array_equal(back.weights, dmp.weights)
    np.testing.assert_array_equal(back.start, dmp.start)
    np.testing.assert_array_equal(back.goal, dmp.goal)
    assert (back.duration, back.dt, back.n_basis, back.n_joints, back.method) == \
        (dmp.duration, dmp.dt, dmp.n_basis, dmp.n_joints, dmp.method)
    assert back.metadata == dmp.metadata
    for a, b in zip(back.rollout(), dmp.rollout()):
        np.testing.assert_array_equal(a, b)
    assert path.stat().st_size < 20000


def test_load_validates(tmp_path):
    good = DMP(n_joints=2, n_basis=4).to_dict()

    def write(data, name="bad.json"):
        p = tmp_path / name
        p.write_text(json.dumps(data))
        return p

    bad = dict(good, weights=[[0.0] * 4])
    _raises(r"bad\.json: weights must have shape \(n_joints, n_basis\) = \(2, 4\), got \(1, 4\)",
            DMP.load, write(bad))
    bad = dict(good, goal=[0.0, float("nan")])
    _raises(r"goal must be finite", DMP.load, write(bad))
    bad = {k: v for k, v in good.items() if k != "dt"}
    _raises(r"lacks dt", DMP.load, write(bad))
    bad = dict(good, constants=dict(good["constants"], alpha_z=20.0))
    _raises(r"constants\.alpha_z must be 25", DMP.load, write(bad))
    bad = dict(good, format="something_else")
    _raises(r"format must be", DMP.load, write(bad))
    bad = dict(good, duration=-3)
    _raises(r"duration must be a positive", DMP.load, write(bad))
    p = tmp_path / "garbage.yaml"
    p.write_text("weights: [1, 2\n")
    _raises(r"garbage\.yaml: not a DMP file", DMP.load, p)
    with pytest.raises(FileNotFoundError):
        DMP.load(tmp_path / "missing.json")


# ----------------------------------------------------------------------------- cross-validation

def _chirp_free_sine(freq, noise=5e-4, seed=0):
    t = np.arange(1501) * DT
    shape = 0.5 * np.sin(np.pi * t / T) ** 2 * np.sin(2 * np.pi * freq * t)
    q = np.stack([shape, -0.7 * shape], axis=1)
    return t, q + np.random.default_rng(seed).normal(scale=noise, size=q.shape)


def test_cross_validation_picks_a_count_that_grows_with_complexity():
    cands = [4, 6, 8, 11, 16, 23, 31, 45, 64, 90, 128]
    best_slow, err_slow = cross_validate_n_basis(*_chirp_free_sine(0.5), cands)
    best_fast, err_fast = cross_validate_n_basis(*_chirp_free_sine(2.0), cands)
    assert list(err_slow) == cands and all(v > 0 for v in err_slow.values())
    assert best_slow == min(err_slow, key=err_slow.get)
    # neither extreme: too few cannot follow the shape, too many, too narrow ones overfit gaps
    for best, err in ((best_slow, err_slow), (best_fast, err_fast)):
        assert cands[0] < best < cands[-1]
        assert err[cands[0]] > 10 * err[best]
        assert err[cands[-1]] > 1.5 * err[best]
    assert 11 <= best_slow <= 45 and 23 <= best_fast <= 90
    assert best_fast > best_slow
    # the held-out error is at the noise level at the pick
    assert err_fast[best_fast] < 1e-3
    # parsimony option: smallest count within 10 % of the lowest error
    pick, _ = cross_validate_n_basis(*_chirp_free_sine(0.5), cands, tolerance=0.1)
    assert pick <= best_slow and err_slow[pick] <= 1.1 * err_slow[best_slow]


def test_cross_validation_inputs():
    t, q = _chirp_free_sine(1.0)
    _raises(r"candidates must contain", cross_validate_n_basis, t, q, [])
    _raises(r"candidates\[i\] must be an integer >= 2", cross_validate_n_basis, t, q, [5, 1])
    _raises(r"scheme must be", cross_validate_n_basis, t, q, [5], scheme="random")
    _raises(r"^q must have shape", cross_validate_n_basis, t, q[:-1], [5])
    best, err = cross_validate_n_basis(t, q, [8, 31], folds=3, scheme="interleaved", method="lstsq")
    assert best in (8, 31) and set(err) == {8, 31}
