"""Data-stream health (no ROS): silence on a stream, gaps in an episode's samples, and a cheap
screen for non-finite numbers in serialized messages.

* :class:`SilenceDetector` - wall-clock time since a stream's last message; the learner's
  ``RosRobot`` uses it on ``/joint_states`` during an episode (a dead sim or driver is noticed
  within ``timeout``), the ``dmp`` node to abort a motion whose states stopped coming.
* :func:`gap_summary` - missing control ticks of an episode and the longest gap (stamp time).
* :func:`may_hold_nonfinite` - whether CDR bytes could hold a NaN or inf float64 (a screen: a
  True must be confirmed by decoding, a False is certain), so a recorder of raw bytes can
  keep non-finite messages out of the bag without decoding every message.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Iterable, Optional, Sequence

import numpy as np

__all__ = ["SilenceDetector", "GapSummary", "gap_summary", "may_hold_nonfinite", "may_hold_nonfinite_each"]


class SilenceDetector:
    """How long a stream has been silent (wall clock).

    Parameters
    ----------
    timeout : float
        s of silence after which :meth:`silent` is true (> 0).
    clock : callable, optional
        Returns seconds (default ``time.monotonic``); injectable for tests.
    """

    def __init__(self, timeout: float, clock: Callable[[], float] = time.monotonic):
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        self.timeout, self.clock = float(timeout), clock
        self.last: Optional[float] = None
        self.count = 0
        self._seen = 0

    def note(self) -> None:
        """A message arrived now."""
        self.last = self.clock()
        self.count += 1

    def observe(self, count: int) -> None:
        """The stream's message counter, read now: a change since the last look is a message
        (a callback only counts; the clock is read here, once per look, not per message)."""
        if count != self._seen:
            self._seen = count
            self.note()

    def arm(self) -> None:
        """Start watching now, as if a message had just arrived (e.g. at the start of a motion)."""
        self.last = self.clock()

    def silence(self) -> float:
        """s since the last message (or :meth:`arm`); inf when never."""
        return float("inf") if self.last is None else self.clock() - self.last

    def silent(self) -> bool:
        """True when the stream has been silent for longer than ``timeout``."""
        return self.silence() > self.timeout


@dataclass(frozen=True)
class GapSummary:
    """Missing samples of one stream over an episode.

    Attributes
    ----------
    missing : int
        Control ticks without a sample.
    max_gap : float
        s, the longest stretch between two present samples (or a boundary), ``dt`` when
        nothing is missing.
    """

    missing: int
    max_gap: float


def gap_summary(present: Iterable[int], first_ns: int, last_ns: int, dt_ns: int) -> GapSummary:
    """Gaps of a stream sampled every ``dt_ns`` from ``first_ns`` to ``last_ns`` (inclusive).

    Parameters
    ----------
    present : iterable of int
        Stamps (ns) that were received; stamps outside the range are ignored.
    first_ns, last_ns, dt_ns : int
        The episode's first and last tick stamps and the control period (ns, dt_ns > 0).

    Returns
    -------
    GapSummary
    """
    if dt_ns <= 0 or last_ns < first_ns:
        raise ValueError(f"need dt_ns > 0 and last_ns >= first_ns, got {dt_ns}, {first_ns}..{last_ns}")
    n = (last_ns - first_ns) // dt_ns + 1
    ticks = np.fromiter(((s - first_ns) // dt_ns for s in present
                         if first_ns <= s <= last_ns and (s - first_ns) % dt_ns == 0), dtype=np.int64)
    ticks = np.unique(ticks)
    missing = int(n - ticks.size)
    if ticks.size == 0:
        return GapSummary(missing, (n + 1) * dt_ns * 1e-9)
    # a boundary counts as present one tick outside the range
    bounds = np.concatenate(([-1], ticks, [n]))
    return GapSummary(missing, float(np.max(np.diff(bounds))) * dt_ns * 1e-9)


def may_hold_nonfinite(data: bytes) -> bool:
    """Whether serialized CDR (XCDR1, as ROS 2 sends it) could hold a NaN or inf float64.

    XCDR1 aligns every float64 to 8 bytes counted from the end of the 4-byte encapsulation
    header, so each one fills one of the 8-byte words at offsets 4, 12, 20, ... A NaN or inf
    has all 11 exponent bits set. A False answer is therefore certain; a True may also come
    from other bytes (an int32 -1, say) and must be confirmed by decoding the message.
    """
    n = (len(data) - 4) // 8
    if n <= 0:
        return False
    if data[0] != 0 or data[1] not in (0, 1):      # not plain CDR (XCDR2?): cannot tell
        return True
    words = np.frombuffer(data, dtype="<u8" if data[1] == 1 else ">u8", count=n, offset=4)
    return bool(np.any((words & np.uint64(0x7FF0_0000_0000_0000)) == np.uint64(0x7FF0_0000_0000_0000)))


_EXPONENT = np.uint64(0x7FF0_0000_0000_0000)


def may_hold_nonfinite_each(chunks: Sequence[bytes]) -> np.ndarray:
    """:func:`may_hold_nonfinite` of each of many CDR messages at once, (len(chunks),) bool.

    Messages of one length (a stream's, usually all of them) are screened together, as one
    (n, words) array: the per-message cost is a copy into it, not a numpy call each. A True
    must be confirmed by decoding, as with the single-message screen.
    """
    out = np.zeros(len(chunks), dtype=bool)
    by_length: dict[int, list[int]] = {}
    for i, data in enumerate(chunks):
        by_length.setdefault(len(data), []).append(i)
    for length, idx in by_length.items():
        n = (length - 4) // 8
        if n <= 0:
            continue
        rows = np.frombuffer(b"".join(chunks[i] for i in idx), dtype=np.uint8).reshape(len(idx), length)
        little = (rows[:, 0] == 0) & (rows[:, 1] == 1)
        big = (rows[:, 0] == 0) & (rows[:, 1] == 0)
        words = np.ascontiguousarray(rows[:, 4:4 + 8 * n])
        hit = np.zeros(len(idx), dtype=bool)
        if little.any():
            w = words[little].view("<u8")
            hit[little] = ((w & _EXPONENT) == _EXPONENT).any(axis=1)
        if big.any():
            w = words[big].view(">u8")
            hit[big] = ((w & _EXPONENT) == _EXPONENT).any(axis=1)
        hit[~(little | big)] = True                 # not plain CDR: cannot tell
        out[np.asarray(idx)] = hit
    return out
