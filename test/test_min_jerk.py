"""The one minimum-jerk profile (goto_start and the synthetic teacher's submovements)."""
import numpy as np

from ballcup_ros.motion.min_jerk import min_jerk, min_jerk_duration, min_jerk_profile


def test_the_profile_goes_from_rest_to_rest_and_its_derivatives_are_right():
    u = np.linspace(0.0, 1.0, 2001)
    s, ds, dds = min_jerk_profile(u)
    assert (s[0], s[-1], ds[0], ds[-1], dds[0], dds[-1]) == (0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(np.gradient(s, u), ds, atol=1e-5)
    np.testing.assert_allclose(np.gradient(ds, u), dds, atol=5e-2)
    assert min_jerk_profile(np.array([-1.0, 2.0]))[0].tolist() == [0.0, 1.0]     # clipped


def test_a_goto_move_reaches_its_target_at_rest_within_the_speed_limit():
    q0, q1, v_max = np.zeros(3), np.array([1.0, -0.5, 0.2]), np.array([1.0, 1.0, 1.0])
    T = min_jerk_duration(q0, q1, v_max, min_duration=0.1)
    t, q, qd, qdd = min_jerk(q0, q1, T, 0.002)
    np.testing.assert_allclose(q[-1], q1, atol=1e-12)
    assert np.abs(qd[[0, -1]]).max() < 1e-12 and np.abs(qd).max() <= v_max.max() + 1e-9
