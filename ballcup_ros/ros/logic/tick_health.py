"""The arm's health per movement, as the torque node sees its control loop (no rclpy).

Each answered /joint_states is one *tick*: its stamp (the driver's clock), the wall time it
reached the node (its executor handed it over) and the wall time its command was published, the age
of the reference it was answered with (stamp time) and what answered it (the reference, the
watchdog's hold, the safety brake). Safety stops and guard interventions are kept with their
stamps. :meth:`TickHealth.movement` sums the ticks of one movement - a stamp window, as
/dmp/done names it - into the facts an episode client judges it by.

Effort commands carry no stamp and the driver's clock need not be the host's, so lateness is
measured on the host's wall clock only: from a state's arrival to its command's publication,
and between the arrivals of consecutive states.
"""
from __future__ import annotations

from collections import deque
from typing import Optional

import numpy as np

__all__ = ["TickHealth", "ANSWERED", "HELD", "BRAKED", "is_tracking_fault", "combined"]

#: what answered a tick: the (zero-order held) reference, the watchdog's posture hold, the brake
ANSWERED, HELD, BRAKED = 0, 1, 2


class TickHealth:
    """A ring of the last ``capacity`` ticks plus the safety stops and guard interventions.

    Parameters
    ----------
    capacity : int
        Ticks kept (2**15: 65 s at 500 Hz, longer than any movement and its settle time).
    """

    def __init__(self, capacity: int = 1 << 15):
        if capacity < 2:
            raise ValueError(f"capacity must be >= 2 ticks, got {capacity!r}")
        self.capacity = int(capacity)
        self._stamp = np.zeros(capacity, dtype=np.int64)
        self._arrival = np.zeros(capacity, dtype=np.int64)
        self._answer = np.zeros(capacity, dtype=np.int64)   # publication - arrival, ns
        self._age = np.zeros(capacity, dtype=np.int64)      # reference age, ns (-1: none)
        self._kind = np.zeros(capacity, dtype=np.int8)
        self._stale = np.zeros(capacity, dtype=bool)
        self._before = [-1, -1]                             # stamps of the two states before
        self.n = 0                                          # ticks recorded in all
        self.latest_stamp_ns = -1
        self._stops: deque = deque(maxlen=256)              # dicts with "stamp_ns"
        self._guarded: deque = deque(maxlen=1 << 14)        # reference stamps (ns)

    def tick(self, stamp_ns: int, arrival_ns: int, published_ns: int, reference_age_ns: int = -1,
             kind: int = ANSWERED) -> None:
        """One answered state: its stamp (ns, driver's clock), arrival and publication (ns, wall
        clock), the age of the reference answering it (ns; -1 when none did) and ``kind``."""
        i = self.n % self.capacity
        self._stamp[i], self._arrival[i], self._answer[i] = stamp_ns, arrival_ns, published_ns - arrival_ns
        self._age[i], self._kind[i] = reference_age_ns, kind
        # stale: older than the state two states before this one - the references of both
        # states since are missing (counted in states received, so lost states are not)
        self._stale[i] = reference_age_ns >= 0 and stamp_ns - reference_age_ns < self._before[1]
        self._before = [stamp_ns, self._before[0]]
        self.n += 1
        if stamp_ns > self.latest_stamp_ns:
            self.latest_stamp_ns = stamp_ns

    def safety_stop(self, stamp_ns: int, violations: list[dict]) -> None:
        """A safety stop at the state of ``stamp_ns``: ``violations`` as
        :attr:`ballcup_ros.robot.safety.StateGuard.violations` (joint, quantity, value, limit)."""
        self._stops.append({"stamp_ns": int(stamp_ns), "violations": [dict(v) for v in violations]})

    def guarded(self, stamp_ns: int) -> None:
        """The reference of ``stamp_ns`` was changed by the reference guard."""
        self._guarded.append(int(stamp_ns))

    def movement(self, first_ns: int, last_ns: int) -> dict:
        """The ticks with stamps in ``[first_ns, last_ns]`` summed up (JSON-ready).

        ``period_ms`` is the median step between their stamps (the driver's rate). A tick is
        *late* when its command left more than one period after its state arrived, or when its
        state arrived more than two periods after the previous one, over a period later than the
        driver's stamps step (a lost state is the data's gap, not the loop's); *stale* when the
        reference answering it is older than the state two states before (the references of the
        last two states received are missing). Shares are of ``ticks``."""
        n = min(self.n, self.capacity)
        order = np.argsort(self._stamp[:n], kind="stable") if self.n > self.capacity else slice(0, n)
        stamp, arrival = self._stamp[:n][order], self._arrival[:n][order]
        answer, age, kind = self._answer[:n][order], self._age[:n][order], self._kind[:n][order]
        stale = self._stale[:n][order]
        inside = (stamp >= first_ns) & (stamp <= last_ns)
        stamp, arrival, answer, age, kind, stale = (a[inside] for a in (stamp, arrival, answer, age, kind, stale))
        ticks = int(stamp.size)
        steps = np.diff(stamp)
        steps = steps[steps > 0]
        period = int(np.median(steps)) if steps.size else 0
        gaps = np.diff(arrival) if ticks > 1 else np.zeros(0, dtype=np.int64)
        late_answer = answer > period if period else np.zeros(ticks, dtype=bool)
        long_gap = np.zeros(ticks, dtype=bool)
        if period and gaps.size:
            # the loop fell behind the driver: states over two periods apart that the driver
            # sent closer together (lost states are the data's gaps, judged by the learner)
            long_gap[1:] = (gaps > 2 * period) & (gaps - np.diff(stamp) > period)
        late = late_answer | long_gap
        referenced = age >= 0
        stops = [s for s in self._stops if first_ns <= s["stamp_ns"] <= last_ns]
        share = (lambda k: round(float(k) / ticks, 4) if ticks else 0.0)  # noqa: E731
        return {
            "ticks": ticks, "period_ms": round(period * 1e-6, 3),
            "late_ticks": int(late.sum()), "late_share": share(late.sum()),
            "late_answers": int(late_answer.sum()), "long_gaps": int(long_gap.sum()),
            "worst_answer_ms": round(float(answer.max()) * 1e-6, 3) if ticks else 0.0,
            "worst_gap_ms": round(float(gaps.max()) * 1e-6, 3) if gaps.size else 0.0,
            "stale_ticks": int(stale.sum()), "stale_share": share(stale.sum()),
            "worst_reference_age_ms": round(float(age[referenced].max()) * 1e-6, 3) if referenced.any() else None,
            "held_ticks": int((kind == HELD).sum()), "braked_ticks": int((kind == BRAKED).sum()),
            "safety_stops": stops,
            "guarded": sum(1 for s in self._guarded if first_ns <= s <= last_ns),
        }


def is_tracking_fault(health: Optional[dict], max_late_share: float) -> Optional[str]:
    """Why a movement with ``health`` (:meth:`TickHealth.movement`, as /torque/health carries it)
    is a tracking fault, or None: a safety stop, or a late or stale share above
    ``max_late_share``. Only a realtime loop is judged (``health["timing"]``); lockstep has no
    deadlines."""
    if not health or health.get("timing") != "realtime":
        return None
    reasons = []
    for stop in health.get("safety_stops") or []:
        v = ", ".join(f"{x['joint']} {x['quantity']} {x['value']:.3g} beyond {x['limit']:.3g}"
                      for x in stop["violations"])
        reasons.append(f"safety stop ({v})")
    for what in ("late", "stale"):
        share = health.get(f"{what}_share") or 0.0
        if share > max_late_share:
            worst = (f"worst answer {health.get('worst_answer_ms')} ms, worst gap {health.get('worst_gap_ms')} ms"
                     if what == "late" else f"oldest reference {health.get('worst_reference_age_ms')} ms")
            reasons.append(f"{share:.0%} of the ticks {what} (> {max_late_share:.0%}; {worst}, period "
                           f"{health.get('period_ms')} ms)")
    return "tracking fault: " + "; ".join(reasons) if reasons else None


def combined(healths: list[dict]) -> Optional[dict]:
    """Several movements' health records as one (counts summed, shares of the summed ticks,
    worst values the worst, safety stops all); None for none."""
    if not healths:
        return None
    ticks = sum(h["ticks"] for h in healths)
    out = {"timing": healths[0].get("timing"), "movements": len(healths), "ticks": ticks,
           "period_ms": max(h["period_ms"] for h in healths),
           "safety_stops": [s for h in healths for s in h["safety_stops"]]}
    for key in ("late_ticks", "late_answers", "long_gaps", "stale_ticks", "held_ticks", "braked_ticks", "guarded"):
        out[key] = sum(h[key] for h in healths)
    for key in ("worst_answer_ms", "worst_gap_ms", "worst_reference_age_ms"):
        values = [h[key] for h in healths if h.get(key) is not None]
        out[key] = max(values) if values else None
    for what in ("late", "stale"):
        out[f"{what}_share"] = round(out[f"{what}_ticks"] / ticks, 4) if ticks else 0.0
    return out
