"""The torque node's health log (ballcup_ros.ros.logic.tick_health), with numbers: the share of
late and stale ticks of a movement's stamps, its safety stops, and the verdict on it."""
from __future__ import annotations

import numpy as np
import pytest

from ballcup_ros.robot.description import robot_description
from ballcup_ros.robot.safety import SafetyLimits, StateGuard
from ballcup_ros.ros.logic.tick_health import BRAKED, HELD, TickHealth, combined, is_tracking_fault

MS = 1_000_000
T0 = 10**15          # the driver's clock: nothing to do with the host's
W0 = 5 * 10**18      # the host's wall clock


def _loop(n, period=2 * MS, answer=0.3 * MS, late=(), gap_after=None, age=2 * MS, log=None):
    """A loop of ``n`` ticks: each answered ``answer`` ns after arrival, except the ``late``
    ones (3 periods); arrivals one period apart, with one stall of 5 periods after tick
    ``gap_after``."""
    log = log or TickHealth()
    wall = W0
    for k in range(n):
        wall += period if k != gap_after else 5 * period
        took = 3 * period if k in late else answer
        log.tick(T0 + k * period, wall, wall + int(took), int(age))
    return log


def test_a_quiet_loop_has_no_late_or_stale_ticks():
    h = _loop(1000).movement(T0, T0 + 999 * 2 * MS)
    assert h["ticks"] == 1000 and h["period_ms"] == 2.0
    assert h["late_ticks"] == h["stale_ticks"] == 0 and h["late_share"] == h["stale_share"] == 0.0
    assert h["worst_answer_ms"] == 0.3 and h["worst_gap_ms"] == 2.0 and h["worst_reference_age_ms"] == 2.0
    assert h["safety_stops"] == [] and h["guarded"] == 0
    assert is_tracking_fault(dict(h, timing="realtime"), 0.05) is None


def test_late_answers_and_a_stall_are_counted_within_the_movements_stamps_only():
    log = _loop(200, late=range(100, 120), gap_after=150)
    h = log.movement(T0 + 50 * 2 * MS, T0 + 199 * 2 * MS)       # ticks 50..199
    assert h["ticks"] == 150
    assert h["late_answers"] == 20 and h["long_gaps"] == 1 and h["late_ticks"] == 21
    assert h["late_share"] == round(21 / 150, 4)
    assert h["worst_answer_ms"] == 6.0 and h["worst_gap_ms"] == 10.0
    reason = is_tracking_fault(dict(h, timing="realtime"), 0.05)
    assert reason.startswith("tracking fault: 14% of the ticks late (> 5%"), reason
    assert log.movement(T0, T0 + 99 * 2 * MS)["late_ticks"] == 0    # before them: none


def test_references_over_two_periods_old_are_stale_holds_and_brakes_are_not_references():
    log = TickHealth()
    for k in range(100):
        kind, age = (HELD, -1) if k < 10 else (BRAKED, -1) if k >= 95 else (0, (5 if k < 30 else 1) * 2 * MS)
        log.tick(T0 + k * 2 * MS, W0 + k * 2 * MS, W0 + k * 2 * MS + MS // 10, age, kind)
    h = log.movement(T0, T0 + 99 * 2 * MS)
    assert h["held_ticks"] == 10 and h["braked_ticks"] == 5
    assert h["stale_ticks"] == 20 and h["stale_share"] == 0.2 and h["worst_reference_age_ms"] == 10.0
    assert "20% of the ticks stale" in is_tracking_fault(dict(h, timing="realtime"), 0.05)


def test_a_safety_stop_is_a_tracking_fault_naming_joint_quantity_value_and_limit():
    limits = SafetyLimits.from_urdf(robot_description().urdf_path)
    guard = StateGuard(limits)
    q, qd = np.zeros(limits.names.__len__()), np.zeros(len(limits.names))
    qd[3] = limits.velocity[3] + 0.02
    assert guard(q, qd) is not None
    (v,) = guard.violations
    assert v == dict(joint=limits.names[3], quantity="velocity", value=qd[3], limit=limits.velocity[3])
    log = _loop(100)
    log.safety_stop(T0 + 40 * 2 * MS, guard.violations)
    h = dict(log.movement(T0, T0 + 99 * 2 * MS), timing="realtime")
    assert h["safety_stops"] == [{"stamp_ns": T0 + 40 * 2 * MS, "violations": [v]}]
    reason = is_tracking_fault(h, 1.0)          # a stop is a fault at any share
    assert reason == (f"tracking fault: safety stop ({limits.names[3]} velocity {qd[3]:.3g} beyond "
                      f"{limits.velocity[3]:.3g})")
    assert log.movement(T0 + 41 * 2 * MS, T0 + 99 * 2 * MS)["safety_stops"] == []


def test_lockstep_is_never_judged_and_a_missing_record_is_no_fault():
    h = _loop(100, late=range(100)).movement(T0, T0 + 99 * 2 * MS)
    assert h["late_share"] == 1.0
    assert is_tracking_fault(dict(h, timing="lockstep"), 0.05) is None
    assert is_tracking_fault(None, 0.05) is None


def test_the_ring_keeps_the_newest_ticks_in_stamp_order():
    log = _loop(50, log=TickHealth(capacity=16))
    h = log.movement(T0, T0 + 49 * 2 * MS)
    assert h["ticks"] == 16 and h["period_ms"] == 2.0 and h["worst_gap_ms"] == 2.0
    with pytest.raises(ValueError, match="capacity"):
        TickHealth(capacity=1)


def test_combined_sums_ticks_and_keeps_the_worst():
    a = dict(_loop(100).movement(T0, T0 + 99 * 2 * MS), timing="realtime")
    b = dict(_loop(100, late=range(10)).movement(T0, T0 + 99 * 2 * MS), timing="realtime")
    c = combined([a, b])
    assert c["ticks"] == 200 and c["late_ticks"] == 10 and c["late_share"] == 0.05 and c["movements"] == 2
    assert c["worst_answer_ms"] == 6.0 and c["timing"] == "realtime"
    assert combined([]) is None


def test_lost_states_are_the_datas_gaps_not_a_late_or_stale_loop():
    """A driver (or a lossy link) losing every fourth state: arrivals and stamps step alike, the
    reference answering each state is the previous received state's - nothing late, nothing
    stale; the same stall on the host's side (stamps regular, arrivals bunched) is late."""
    lossy = TickHealth()
    kept = [k for k in range(400) if k % 4 != 3]
    previous = None
    for k in kept:
        stamp, wall = T0 + k * 2 * MS, W0 + k * 2 * MS
        lossy.tick(stamp, wall, wall + MS // 5, -1 if previous is None else stamp - previous)
        previous = stamp
    h = lossy.movement(T0, T0 + 399 * 2 * MS)
    assert h["ticks"] == 300 and h["worst_gap_ms"] == 4.0
    assert h["late_ticks"] == 0 and h["stale_ticks"] == 0, h
    stalled = _loop(400, gap_after=200)          # the host stalled 10 ms: the driver did not
    assert stalled.movement(T0, T0 + 399 * 2 * MS)["long_gaps"] == 1
