"""What a real-time test may conclude on a machine that cannot keep real time.

A 500 Hz loop on a shared 2-core machine can come late on a large share of its ticks; tracking,
rates and stamp steps measured then say nothing about the software. Tests check what does not
need real time first, then call :func:`skip_unless_real_time` with the loop's own count of late
ticks before asserting what does."""
from __future__ import annotations

import pytest

#: share of 2 ms control ticks that may come late (over 1.5-2 periods apart) for tracking and
#: timing results to mean anything
LATE_SHARE_ALLOWED = 0.05


def skip_unless_real_time(late_share: float, what: str, loop: str, detail: str = "") -> None:
    """Skip the rest of the test, naming why, when ``loop`` came late on more than
    :data:`LATE_SHARE_ALLOWED` of its ticks: ``what`` was not measured on this machine."""
    if late_share > LATE_SHARE_ALLOWED:
        extra = f" ({detail})" if detail else ""
        pytest.skip(f"{what} not measured: this machine ran {loop} late on {late_share:.0%} of its "
                    f"ticks{extra}; it needs a machine that keeps real time")


def sim_late_share(sim_status: dict) -> float:
    """The realtime sim's share of late ticks from its /sim/status reply (0 without periods)."""
    return float(sim_status.get("late_share", 0.0))
