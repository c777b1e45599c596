"""Reward at the downward rim crossing, in-cup test and success, on made-up trajectories.

Every expectation is analytic (closed-form ballistic or linear motions), not a value
produced by the code under test.
"""
import math

import numpy as np
import pytest

from ballcup_ros.task.reward import (RimCrossing, ball_in_cup, quaternion_z_axis, rim_heights,
                                rim_reward, score_episode, success)
from ballcup_ros.robot.cup import CupGeometry

G = 9.81
DT = 0.002                       # s, the control tick
RIM = np.array([0.3, -0.2, 1.0])  # m, a fixed rim centre
UP = np.array([0.0, 0.0, 1.0])
CUP = CupGeometry(mass=0.13, inner_radius=0.04, depth=0.09, wall_thickness=0.004,
                  bottom_thickness=0.01)


def ballistic(t, p0, v0):
    """Point-mass flight under gravity (-z): (n, 3)."""
    t = np.asarray(t)[:, None]
    return np.asarray(p0) + np.asarray(v0) * t + 0.5 * np.array([0, 0, -G]) * t ** 2


# -- the four cases of the issue -----------------------------------------------------------------

def test_ball_down_through_rim_centre_scores_one():
    # dropped from 0.3 m above the rim centre: crosses the plane at t = sqrt(2*0.3/g)
    t = np.arange(0.0, 0.5, DT)
    ball = ballistic(t, RIM + [0, 0, 0.3], [0, 0, 0])
    res = rim_reward(t, ball, RIM, UP)
    assert res.crossed
    assert res.reward == pytest.approx(1.0, abs=1e-12)
    assert res.miss_distance == pytest.approx(0.0, abs=1e-12)
    # linear interpolation within one 2 ms tick: error << one tick
    assert res.t_c == pytest.approx(math.sqrt(2 * 0.3 / G), abs=1e-5)
    assert res.point[2] == pytest.approx(RIM[2], abs=1e-9)


def test_ball_falling_past_10cm_beside_rim_scores_exp_minus_one():
    # starts below the rim 10 cm beside the axis, flies up above the rim plane and falls back
    t = np.arange(0.0, 1.0, DT)
    p0 = RIM + [0.1, 0.0, -0.3]
    v0 = [0.0, 0.0, 3.0]
    ball = ballistic(t, p0, v0)
    res = rim_reward(t, ball, RIM, UP)
    assert res.reward == pytest.approx(math.exp(-100 * 0.1 ** 2), abs=1e-12)
    assert res.reward == pytest.approx(0.3679, abs=1e-4)
    assert res.miss_distance == pytest.approx(0.1, abs=1e-12)
    # crosses z = rim going up at t1 and down at t2: 0.3 = 3 t - g t^2 / 2
    t_down = (3.0 + math.sqrt(9.0 - 2 * G * 0.3)) / G
    assert res.t_c == pytest.approx(t_down, abs=1e-5)
    np.testing.assert_allclose(res.offset, [0.1, 0.0, 0.0], atol=1e-12)


def test_ball_hitting_cup_from_below_scores_zero():
    # rises under the cup until it hits the outer bottom face (ball centre one ball radius
    # below it, h = -(depth + bottom_thickness + 0.02) = -0.12 m) at 2 m/s, bounces back
    # with half the speed and falls: it never gets above the rim plane
    h_hit = -(CUP.depth + CUP.bottom_thickness + 0.02)
    v_hit = 2.0
    v0 = math.sqrt(v_hit ** 2 + 2 * G * 0.3)              # launched 0.3 m below the hit point
    t_hit = (v0 - v_hit) / G
    t_rise = np.arange(0.0, t_hit, DT)
    rise = ballistic(t_rise, RIM + [0.01, 0.0, h_hit - 0.3], [0, 0, v0])
    fall = ballistic(np.arange(DT, 0.5, DT), RIM + [0.01, 0.0, h_hit], [0, 0, -0.5 * v_hit])
    ball = np.vstack([rise, fall])
    t = np.arange(ball.shape[0]) * DT
    assert rim_heights(ball, RIM, UP).max() <= h_hit + 1e-12
    res = rim_reward(t, ball, RIM, UP)
    assert res == RimCrossing(reward=0.0)
    assert not res.crossed and res.t_c is None and res.miss_distance is None


def test_ball_never_above_rim_scores_zero():
    # swinging on a 0.4 m string tied 0.1 m below the rim: at most 0.1 m below the rim plane
    t = np.arange(0.0, 3.0, DT)
    ang = 1.2 * np.sin(2 * np.pi * t / 1.3)
    anchor = RIM - [0, 0, 0.1]
    ball = anchor + 0.4 * np.stack([np.sin(ang), 0 * ang, -np.cos(ang)], axis=1)
    assert rim_reward(t, ball, RIM, UP).reward == 0.0


# -- crossing logic ---------------------------------------------------------------------------

def test_only_the_first_downward_crossing_counts():
    # first falls past 10 cm beside, then (e.g. after a bounce) comes down through the centre
    t1 = np.arange(0.0, 0.3, DT)
    a = ballistic(t1, RIM + [0.1, 0, 0.2], [0, 0, 0])          # crosses at 10 cm
    b = ballistic(t1, RIM + [0.0, 0, 0.2], [0, 0, 0])          # crosses at the centre
    ball = np.vstack([a, b])
    t = np.arange(ball.shape[0]) * DT
    res = rim_reward(t, ball, RIM, UP)
    assert res.reward == pytest.approx(math.exp(-1.0), abs=1e-12)
    assert res.t_c < t1[-1]


def test_upward_crossing_alone_scores_zero():
    # passes up through the rim centre and stays above it
    t = np.arange(0.0, 0.1, DT)
    ball = RIM + np.outer(t - 0.05, [0, 0, 1.0])
    assert rim_reward(t, ball, RIM, UP).reward == 0.0


def test_interpolates_crossing_time_and_offset_between_ticks():
    # linear motion, so linear interpolation is exact: h(t) = 0.05 - 0.5 t is 0 at t = 0.1,
    # which lies between ticks of 3 ms; the ball is then at offset (0.03, -0.03)
    t = np.arange(0.0, 0.2, 0.003)
    ball = RIM + np.stack([0.02 + 0.1 * t, -0.03 + 0 * t, 0.05 - 0.5 * t], axis=1)
    res = rim_reward(t, ball, RIM, UP)
    assert res.t_c == pytest.approx(0.1, abs=1e-12)
    assert res.index == 33
    assert res.miss_distance == pytest.approx(math.hypot(0.03, 0.03), abs=1e-12)
    assert res.reward == pytest.approx(math.exp(-100 * 0.0018), abs=1e-12)
    np.testing.assert_allclose(res.point, RIM + [0.03, -0.03, 0.0], atol=1e-12)


def test_alpha_scales_the_reward():
    t = np.arange(0.0, 0.3, DT)
    ball = ballistic(t, RIM + [0.05, 0, 0.2], [0, 0, 0])
    assert rim_reward(t, ball, RIM, UP, alpha=10.0).reward == pytest.approx(
        math.exp(-10 * 0.05 ** 2), abs=1e-12)


def test_downward_is_relative_to_the_cup():
    # the ball hangs still in the world (apex) while the cup rises past it: the ball passes
    # the rim plane downward relative to the cup, through the rim centre
    t = np.arange(0.0, 0.2, DT)
    ball = np.tile(RIM + [0.0, 0.0, 0.05], (t.size, 1))
    cup = RIM + np.outer(t, [0, 0, 1.0])            # rim reaches the ball at t = 0.05
    res = rim_reward(t, ball, cup, UP)
    assert res.t_c == pytest.approx(0.05, abs=1e-12)
    assert res.reward == pytest.approx(1.0, abs=1e-12)
    # and a ball falling together with the cup, 5 cm above its rim, never crosses
    falling_together = rim_reward(t, ball - np.outer(t ** 2, [0, 0, 4.9]),
                                  RIM - np.outer(t ** 2, [0, 0, 4.9]), UP)
    assert falling_together.reward == 0.0


def test_tilted_cup_uses_its_own_rim_plane():
    # cup turned 90 deg about y: the axis (opening) points along +x. A ball moving in -x
    # crosses the rim plane (x = rim x) going "down" relative to the cup; the miss distance
    # is measured in the y-z plane. World-vertical motion alone would never count.
    q = [0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)]      # x, y, z, w
    axis = quaternion_z_axis(q)
    np.testing.assert_allclose(axis, [1.0, 0.0, 0.0], atol=1e-15)
    t = np.arange(0.0, 0.2, 0.003)
    ball = RIM + np.stack([0.05 - 0.5 * t, 0.06 + 0 * t, 0.08 + 0 * t], axis=1)
    res = rim_reward(t, ball, RIM, np.tile(axis, (t.size, 1)))
    assert res.t_c == pytest.approx(0.1, abs=1e-12)
    assert res.miss_distance == pytest.approx(0.1, abs=1e-12)      # hypot(0.06, 0.08)
    assert res.reward == pytest.approx(math.exp(-1.0), abs=1e-12)


def test_crossing_from_above_to_exactly_on_the_plane_counts_once():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    ball = RIM + np.array([[0.02, 0, 0.1], [0.02, 0, 0.0], [0.02, 0, -0.1], [0.02, 0, -0.2]])
    res = rim_reward(t, ball, RIM, UP)
    assert res.t_c == pytest.approx(0.1, abs=1e-15)
    assert res.index == 0
    assert res.reward == pytest.approx(math.exp(-100 * 0.02 ** 2), abs=1e-12)


def test_unnormalised_axis_is_normalised():
    t = np.arange(0.0, 0.3, DT)
    ball = ballistic(t, RIM + [0.1, 0, 0.2], [0, 0, 0])
    assert rim_reward(t, ball, RIM, 5 * UP).reward == pytest.approx(math.exp(-1), abs=1e-12)


# -- quaternions ----------------------------------------------------------------------------------

def test_quaternion_z_axis():
    s = math.sqrt(0.5)
    q = np.array([
        [0, 0, 0, 1],            # identity
        [1, 0, 0, 0],            # 180 deg about x: opening down
        [s, 0, 0, s],            # +90 deg about x: z -> -y
        [0, 0, s, s],            # about z: z unchanged
        [0, 0, 0, 3.0],          # not normalised
    ])
    expected = [[0, 0, 1], [0, 0, -1], [0, -1, 0], [0, 0, 1], [0, 0, 1]]
    np.testing.assert_allclose(quaternion_z_axis(q), expected, atol=1e-15)
    with pytest.raises(ValueError, match=r"q: .*\(n, 4\).*\(3,\)"):
        quaternion_z_axis([0, 0, 1])
    with pytest.raises(ValueError, match="zero quaternion"):
        quaternion_z_axis([0, 0, 0, 0])


def test_quaternion_axis_matches_rotation_matrix_column():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for qi, ai in zip(q, quaternion_z_axis(q)):
        x, y, z, w = qi
        # rotate e_z by the quaternion via v' = v + 2 w (u x v) + 2 u x (u x v)
        u, v = np.array([x, y, z]), np.array([0.0, 0.0, 1.0])
        c = np.cross(u, v)
        np.testing.assert_allclose(ai, v + 2 * w * c + 2 * np.cross(u, c), atol=1e-12)


# -- in the cup, success --------------------------------------------------------------------------

def test_ball_in_cup_geometry():
    rel = np.array([
        [0.0, 0.0, -0.045],      # middle of the cup            -> in
        [0.039, 0.0, -0.045],    # just inside the wall          -> in
        [0.0, 0.041, -0.045],    # just outside the inner radius -> out
        [0.0, 0.0, 0.001],       # just above the rim plane      -> out
        [0.0, 0.0, 0.0],         # on the rim plane              -> in (inclusive)
        [0.0, 0.0, -0.0899],     # just above the inner bottom   -> in
        [0.0, 0.0, -0.091],      # below the inner bottom        -> out
        [0.03, 0.03, -0.02],     # radial 0.0424 > 0.04          -> out
    ])
    expected = [True, True, False, False, True, True, False, False]
    assert ball_in_cup(RIM + rel, RIM, UP, CUP).tolist() == expected
    # the same points in a cup turned upside down (axis -z) are mirrored
    mirrored = rel * [1, 1, -1]
    assert ball_in_cup(RIM + mirrored, RIM, -UP, CUP).tolist() == expected


def test_ball_in_cup_agrees_with_the_simulator():
    pytest.importorskip("mujoco")
    from ballcup_ros.sim.simulator import BallCupSim
    sim = BallCupSim()
    sim.reset()
    rot = sim.cup_orientation
    rim, axis = sim.cup_pos, sim.cup_axis
    rng = np.random.default_rng(0)
    local = np.column_stack([rng.uniform(-0.05, 0.05, 300), rng.uniform(-0.05, 0.05, 300),
                             rng.uniform(-0.11, 0.02, 300)])       # around the cup, rim frame
    pts = rim + local @ rot.T
    want = []
    for p in pts:
        sim.set_ball(p, np.zeros(3))
        want.append(sim.ball_in_cup())
    got = ball_in_cup(pts, rim, axis, sim.cup_geometry)
    assert sum(want) > 30 and sum(want) < 270           # both outcomes are exercised
    assert got.tolist() == want


def test_success_needs_the_whole_last_half_second():
    t = np.arange(0.0, 3.0 + DT / 2, DT)              # 0 .. 3.0 s
    flags = t >= 2.4
    assert success(t, flags) is True
    flags2 = flags.copy()
    flags2[np.argmin(np.abs(t - 2.8))] = False         # one sample out inside the window
    assert success(t, flags2) is False
    late = t >= 2.6                                     # entered only 0.4 s before the end
    assert success(t, late) is False
    assert success(t, t >= 2.5) is True                 # exactly the window
    with pytest.raises(ValueError, match="shorter than the success window"):
        success(t[:100], flags[:100])
    with pytest.raises(ValueError, match=r"in_cup: expected shape \(1501,\).*\(3,\)"):
        success(t, [True, True, True])


def test_score_episode_from_poses_alone():
    # the ball drops through the rim centre and then rests on the inner bottom for 1 s
    fall = ballistic(np.arange(0.0, 0.4, DT), RIM + [0.005, 0, 0.2], [0, 0, 0])
    fall = fall[fall[:, 2] > RIM[2] - CUP.depth + 0.02]
    rest = np.tile(RIM + [0.005, 0, -CUP.depth + 0.02], (500, 1))
    ball = np.vstack([fall, rest])
    t = np.arange(ball.shape[0]) * DT
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    score = score_episode(t, ball, np.tile(RIM, (t.size, 1)), quaternion_z_axis(quat), CUP)
    assert score.reward == pytest.approx(math.exp(-100 * 0.005 ** 2), abs=1e-12)
    assert score.success is True
    assert score.in_cup.shape == t.shape
    # the same toss whose ball bounces out at the end is no success
    ball[-10:] = RIM + [0.0, 0.0, 0.05]
    assert score_episode(t, ball, RIM, UP, CUP).success is False


# -- input validation ---------------------------------------------------------------------------

def test_validation_names_variable_and_shapes():
    t = np.arange(5) * DT
    ball = np.zeros((5, 3))
    with pytest.raises(ValueError, match=r"ball_pos: expected shape \(5, 3\), got \(5, 2\)"):
        rim_reward(t, np.zeros((5, 2)), RIM, UP)
    with pytest.raises(ValueError, match=r"ball_pos: expected shape \(5, 3\), got \(4, 3\)"):
        rim_reward(t, np.zeros((4, 3)), RIM, UP)
    with pytest.raises(ValueError, match=r"ball_pos: expected shape \(n, 3\), got \(4,\)"):
        ball_in_cup(np.zeros(4), RIM, UP, CUP)
    with pytest.raises(ValueError, match=r"cup_pos: expected shape \(5, 3\) or \(3,\), got \(4, 3\)"):
        rim_reward(t, ball, np.zeros((4, 3)), UP)
    with pytest.raises(ValueError, match=r"cup_axis: expected shape \(5, 3\) or \(3,\), got \(2,\)"):
        rim_reward(t, ball, RIM, [0, 1])
    with pytest.raises(ValueError, match=r"t: expected shape \(n,\)"):
        rim_reward(np.zeros((5, 1)), ball, RIM, UP)
    with pytest.raises(ValueError, match="t: must be strictly increasing"):
        rim_reward([0, 1, 1, 2, 3], ball, RIM, UP)
    with pytest.raises(ValueError, match="ball_pos: contains non-finite values"):
        bad = ball.copy()
        bad[2, 1] = np.nan
        rim_reward(t, bad, RIM, UP)
    with pytest.raises(ValueError, match="cup_axis: must be non-zero"):
        rim_reward(t, ball, RIM, [0, 0, 0])
    with pytest.raises(ValueError, match="alpha"):
        rim_reward(t, ball, RIM, UP, alpha=-1.0)
    with pytest.raises(ValueError, match="cup: expected a CupGeometry"):
        ball_in_cup(ball, RIM, UP, object())


def test_quaternion_axis_matches_simulator_cup_axis():
    mujoco = pytest.importorskip("mujoco")
    from ballcup_ros.sim.simulator import BallCupSim
    sim = BallCupSim()
    sim.reset()
    wxyz = np.zeros(4)
    mujoco.mju_mat2Quat(wxyz, sim.cup_orientation.reshape(-1))
    xyzw = np.r_[wxyz[1:], wxyz[0]]                     # geometry_msgs order, as on /cup/pose
    np.testing.assert_allclose(quaternion_z_axis(xyzw), sim.cup_axis, atol=1e-12)


# -- the raised crossing plane (crossing_offset = ball radius, the learner's default) -----------

R_BALL = 0.02


def _lip_bounce():
    """A ball that lands on the rim lip 3 cm from the axis (its lowest point touches the rim
    plane), bounces off outward and upward, and falls past the outer wall."""
    # falls from 0.2 m above the lip contact point with horizontal speed 0: contact when the
    # centre is one radius above the rim plane, less 1 mm of (soft-contact) penetration
    drop = 0.2
    p_contact = RIM + [0.03, 0.0, R_BALL - 0.001]
    t_fall = math.sqrt(2 * drop / G)
    first = ballistic(np.arange(0.0, t_fall, DT), p_contact + [0, 0, drop], [0, 0, 0])
    # after the bounce: 1 m/s outward (+x), 0.5 m/s up
    second = ballistic(np.arange(0.0, 0.6, DT), p_contact, [1.0, 0.0, 0.5])
    ball = np.vstack([first, second])
    return np.arange(ball.shape[0]) * DT, ball


def test_raised_crossing_plane_scores_a_lip_hit_where_it_hit():
    t, ball = _lip_bounce()
    centre = rim_reward(t, ball, RIM, UP)
    raised = rim_reward(t, ball, RIM, UP, crossing_offset=R_BALL)
    # the lowest point reaches the rim plane at the contact, 3 cm out
    assert raised.miss_distance == pytest.approx(0.03, abs=1e-3)
    assert raised.reward == pytest.approx(math.exp(-100 * 0.03 ** 2), abs=0.01)
    # the centre only gets down to the rim plane after the bounce: solve
    # R + 0.5 t - g t^2 / 2 = 0 for the flight time, 1 m/s outward from 3 cm
    z0 = R_BALL - 0.001
    tf = (0.5 + math.sqrt(0.25 + 2 * G * z0)) / G
    assert centre.miss_distance == pytest.approx(0.03 + 1.0 * tf, abs=2e-3)
    assert centre.reward < raised.reward


def test_raised_crossing_plane_leaves_a_clean_fall_and_the_issue_cases_unchanged():
    t = np.arange(0.0, 0.5, DT)
    ball = ballistic(t, RIM + [0.005, 0.0, 0.3], [0, 0, 0])     # straight down, 5 mm off axis
    raised = rim_reward(t, ball, RIM, UP, crossing_offset=R_BALL)
    assert raised.miss_distance == pytest.approx(0.005, abs=1e-12)
    assert raised.t_c == pytest.approx(math.sqrt(2 * (0.3 - R_BALL) / G), abs=1e-5)
    t = np.arange(0.0, 1.0, DT)
    beside = ballistic(t, RIM + [0.1, 0.0, -0.3], [0.0, 0.0, 3.0])
    assert rim_reward(t, beside, RIM, UP, crossing_offset=R_BALL).reward == \
        pytest.approx(math.exp(-1.0), abs=1e-12)


@pytest.mark.parametrize("bad", [-0.01, float("nan"), float("inf"), "x"])
def test_bad_crossing_offset_is_rejected(bad):
    t = np.arange(0.0, 0.5, DT)
    ball = ballistic(t, RIM + [0, 0, 0.3], [0, 0, 0])
    with pytest.raises(ValueError, match="crossing_offset"):
        rim_reward(t, ball, RIM, UP, crossing_offset=bad)
