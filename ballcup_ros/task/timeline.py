"""An episode assembled by time from streams that each keep their own rate and stamps (no rclpy).

A real arm's driver stamps ``/joint_states`` with its own clock, with jitter; motion capture
publishes ``/ball/pose`` and ``/cup/pose`` at its own rate, a few ms late, and loses samples. The
episode's time line is the joint states' stamps; every other stream is resampled onto it:

* where a stream has a sample of exactly a tick's stamp, that sample is used as it is (so the
  lockstep simulator, which stamps every stream alike, gives bit-identical records);
* between two samples, the value is interpolated linearly in stamp time;
* before the first or after the last sample the nearest one is held.

The *age* of a resampled value is the stamp distance to the nearer sample it came from; a
value older than the stream's ``max_sample_age`` is counted (``stale``), never silently used.
Gaps are measured in time per stream: mocap at 120 Hz is not a gap, 100 ms without a sample is.
Stamps that run backwards within a stream (in arrival order, from the episode's first tick on)
raise :class:`StreamFault`: the episode cannot be trusted.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from ballcup_ros.task.episode_record import EpisodeRecord
from ballcup_ros.task.reward import quaternion_z_axis

__all__ = ["Stream", "StreamFault", "Resampled", "check_monotonic", "resample", "stream_gaps",
           "hold_previous", "assemble_record", "pose_rows"]


class StreamFault(ValueError):
    """A stream whose data cannot make an episode (stamps backwards, no samples at all)."""


@dataclass
class Stream:
    """The samples of one topic in arrival order.

    Attributes
    ----------
    name : str
        The stream's name in the record's ``info`` (``joint_states``, ``ball``, ``cup``).
    stamps : ndarray, (m,) int64
        Header stamps, ns, in arrival order.
    values : ndarray, (m, k)
        One row per sample.
    """

    name: str
    stamps: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        self.stamps = np.asarray(self.stamps, dtype=np.int64).reshape(-1)
        self.values = np.asarray(self.values, dtype=float)
        if self.values.ndim != 2 or self.values.shape[0] != self.stamps.size:
            raise ValueError(f"stream {self.name}: values must be (m, k) with m = {self.stamps.size} "
                             f"stamps, got shape {self.values.shape}")

    def window(self, lo_ns: int, hi_ns: int) -> "Stream":
        """The samples with ``lo_ns <= stamp <= hi_ns``, sorted by stamp (equal stamps: the
        last arrival kept)."""
        keep = (self.stamps >= lo_ns) & (self.stamps <= hi_ns)
        stamps, values = self.stamps[keep], self.values[keep]
        # a stable sort, then the last of each run of equal stamps
        order = np.argsort(stamps, kind="stable")
        stamps, values = stamps[order], values[order]
        if stamps.size:
            last = np.append(stamps[1:] != stamps[:-1], True)
            stamps, values = stamps[last], values[last]
        return Stream(self.name, stamps, values)


def check_monotonic(stream: Stream, first_ns: int) -> None:
    """StreamFault when the stream's stamps run backwards in arrival order from the first
    sample at or after ``first_ns`` on (samples before it - late ones from before the episode -
    are ignored). Equal stamps (a repeated sample) are not a fault."""
    s = stream.stamps
    start = np.flatnonzero(s >= first_ns)
    if start.size == 0:
        return
    tail = s[start[0]:]
    back = np.flatnonzero(np.diff(tail) < 0)
    if back.size:
        i = back[0]
        raise StreamFault(f"{stream.name} stamps ran backwards ({int(tail[i])} -> {int(tail[i + 1])} ns, "
                          f"{(int(tail[i]) - int(tail[i + 1])) * 1e-9:.3f} s): a clock jump or a "
                          "restarted driver")


@dataclass
class Resampled:
    """A stream resampled onto the episode's ticks.

    Attributes
    ----------
    values : ndarray, (n, k)
    age_ns : ndarray, (n,) int64
        Stamp distance to the nearer sample each value came from (0 where a sample has the tick's stamp).
    exact : ndarray, (n,) bool
        Ticks with a sample of exactly their stamp.
    """

    values: np.ndarray
    age_ns: np.ndarray
    exact: np.ndarray = field(repr=False)


def resample(stream: Stream, ticks_ns: np.ndarray,
             normalize: Optional[Callable[[np.ndarray], np.ndarray]] = None) -> Resampled:
    """``stream`` at the stamps ``ticks_ns`` (n,): exact samples as they are, linear
    interpolation between samples, the nearest sample held outside them.

    Parameters
    ----------
    stream : Stream
        Sorted by stamp, no repeated stamps (:meth:`Stream.window`), at least one sample.
    ticks_ns : ndarray, (n,) int
        Sorted tick stamps, ns.
    normalize : callable, optional
        Applied to the interpolated rows only (e.g. unit vectors back to length 1).
    """
    ticks = np.asarray(ticks_ns, dtype=np.int64)
    s, v = stream.stamps, stream.values
    if s.size == 0:
        raise StreamFault(f"no {stream.name} samples in the episode")
    hi = np.searchsorted(s, ticks, side="left")          # first sample >= tick
    exact = (hi < s.size) & (s[np.minimum(hi, s.size - 1)] == ticks)
    out = np.empty((ticks.size, v.shape[1]))
    age = np.zeros(ticks.size, dtype=np.int64)
    out[exact] = v[hi[exact]]
    before = ~exact & (hi == 0)                           # ahead of the first sample
    after = ~exact & (hi == s.size)                       # past the last one
    between = ~exact & ~before & ~after
    out[before], age[before] = v[0], s[0] - ticks[before]
    out[after], age[after] = v[-1], ticks[after] - s[-1]
    if between.any():
        j = hi[between]
        t0, t1 = s[j - 1], s[j]
        w = ((ticks[between] - t0) / (t1 - t0))[:, None]
        rows = v[j - 1] + w * (v[j] - v[j - 1])
        out[between] = rows if normalize is None else normalize(rows)
        age[between] = np.minimum(ticks[between] - t0, t1 - ticks[between])
    return Resampled(out, age, exact)


def hold_previous(stream: Stream, ticks_ns: np.ndarray) -> np.ndarray:
    """The latest sample with stamp <= each tick (n, k); NaN before the first (a zero-order
    hold, as the torque node holds a reference)."""
    ticks = np.asarray(ticks_ns, dtype=np.int64)
    idx = np.searchsorted(stream.stamps, ticks, side="right") - 1
    out = np.full((ticks.size, stream.values.shape[1]), np.nan)
    ok = idx >= 0
    out[ok] = stream.values[idx[ok]]
    return out


def stream_gaps(stamps_ns: np.ndarray, first_ns: int, last_ns: int,
                period_ns: Optional[int] = None) -> tuple[int, float, float]:
    """Gaps of a stream over the episode ``[first_ns, last_ns]``.

    Parameters
    ----------
    stamps_ns : ndarray, (m,) int
        The stream's sorted stamps in the episode.
    first_ns, last_ns : int
        The episode's first and last tick.
    period_ns : int, optional
        The stream's nominal sample period; default its median sample interval.

    Returns
    -------
    missing : int
        Samples missing at the nominal period (an interval of ``k`` periods misses ``k - 1``).
    longest : float
        s, the longest stretch without a sample, the episode's ends counted as samples.
    rate : float
        Hz, the stream's mean rate over the episode (0 for fewer than 2 samples).
    """
    s = np.asarray(stamps_ns, dtype=np.int64)
    span = max(int(last_ns) - int(first_ns), 0)
    if s.size == 0:
        return (0 if period_ns is None else span // int(period_ns) + 1), span * 1e-9, 0.0
    edges = np.concatenate(([first_ns], s, [last_ns]))
    intervals = np.diff(edges)
    inner = np.diff(s)
    if period_ns is None:
        period_ns = int(np.median(inner)) if inner.size else max(span, 1)
    period_ns = max(int(period_ns), 1)
    missing = int(np.sum(np.maximum(np.rint(inner / period_ns).astype(np.int64) - 1, 0)))
    # the ends: a stream starting or stopping late misses the periods up to the edge
    missing += int(max((s[0] - first_ns) // period_ns, 0) + max((last_ns - s[-1]) // period_ns, 0))
    rate = (s.size - 1) / ((s[-1] - s[0]) * 1e-9) if s.size > 1 and s[-1] > s[0] else 0.0
    return missing, float(intervals.max()) * 1e-9, float(rate)


def assemble_record(ticks_ns, q, qd, effort, ball: Stream, cup: Optional[Stream], refs: Stream,
                    first_ns: int, last_ns: int, period_ns: int, max_age_ns: dict,
                    cup_from_q: Optional[Callable[[np.ndarray], tuple]] = None, info: Optional[dict] = None,
                    since_ns: Optional[int] = None):
    """The :class:`~ballcup_ros.task.episode_record.EpisodeRecord` of an episode from its streams.

    Parameters
    ----------
    ticks_ns : ndarray, (n,) int
        The joint states' stamps from ``first_ns`` to ``last_ns``, sorted: the time line.
    q, qd, effort : ndarray, (n, n_joints)
        The joint states at those ticks (rad, rad/s, N m).
    ball : Stream
        Ball centres (m, 3 columns) in arrival order.
    cup : Stream or None
        Rim centres and cup axes (6 columns) in arrival order; None: the cup from
        ``cup_from_q(q) -> (positions (n, 3), axes (n, 3))``.
    refs : Stream
        Reference positions (n_joints columns) by the stamp of the state they answer.
    first_ns, last_ns : int
        The episode's first and last tick.
    period_ns : int
        The control period: the nominal period of the joint states, and of a pose stream
        stamped like them (the lockstep simulator).
    max_age_ns : dict
        ``{"ball": ns, "cup": ns}``: a resampled pose further than this from a tick is stale.
    info : dict, optional
        Facts to start the record's ``info`` with.
    since_ns : int, optional
        Pose samples stamped before this (the reset's stamp: poses of before the reset) are
        not used.

    The values do not depend on ``max_age_ns``: each tick is interpolated between the samples
    around it, the first and last tick with the nearest sample outside the episode where there
    is one; ``max_age_ns`` only decides which values count as stale.

    Returns
    -------
    EpisodeRecord
        ``t`` (n,) s since ``first_ns``; ``info`` gains ``gaps`` (missing samples per stream),
        ``longest_gap`` and ``max_gap`` (s), ``rates_hz``, ``stale_samples`` and
        ``max_sample_age`` (s) per pose stream, ``cup_source``.

    Raises
    ------
    StreamFault
        Stamps running backwards in a pose stream, or a stream without samples.
    """
    ticks = np.asarray(ticks_ns, dtype=np.int64)
    if ticks.size == 0:
        raise StreamFault("no joint states in the episode")
    info = dict(info or {})
    gaps, longest, rates, stale, oldest = {}, {}, {}, {}, {}
    steps = np.diff(ticks)
    on_grid = bool(np.all(steps % period_ns == 0)) if steps.size else True
    gaps["joint_states"], longest["joint_states"], rates["joint_states"] = stream_gaps(
        ticks, first_ns, last_ns, period_ns if on_grid else None)
    resampled = {}
    lowest = np.iinfo(np.int64).min if since_ns is None else int(since_ns)
    for key, stream in (("ball", ball), ("cup", cup)):
        if stream is None:
            continue
        check_monotonic(stream, first_ns)
        age = int(max_age_ns[key])
        every = stream.window(lowest, np.iinfo(np.int64).max)
        # the episode's samples and one on either side of it
        lo = max(int(np.searchsorted(every.stamps, first_ns, side="left")) - 1, 0)
        hi = int(np.searchsorted(every.stamps, last_ns, side="right")) + 1
        window = Stream(key, every.stamps[lo:hi], every.values[lo:hi])
        inside = window.stamps[(window.stamps >= first_ns) & (window.stamps <= last_ns)]
        # a stream sampled like the joint states (the lockstep sim) has the control period
        like_ticks = inside.size > 1 and float(np.median(np.diff(inside))) <= 1.5 * period_ns
        gaps[key], longest[key], rates[key] = stream_gaps(inside, first_ns, last_ns,
                                                          period_ns if like_ticks else None)
        resampled[key] = resample(window, ticks, normalize=_unit_axis if key == "cup" else None)
        stale[key] = int(np.count_nonzero(resampled[key].age_ns > age))
        oldest[key] = float(resampled[key].age_ns.max()) * 1e-9
    if cup is None:
        if cup_from_q is None:
            raise StreamFault("no cup poses and no forward kinematics to compute them")
        cup_pos, cup_axis = cup_from_q(np.asarray(q))
    else:
        cup_pos, cup_axis = resampled["cup"].values[:, :3], resampled["cup"].values[:, 3:]
    q_ref = hold_previous(refs.window(np.iinfo(np.int64).min, last_ns), ticks)
    info.update(cup_source="mocap" if cup is not None else "kinematics", gaps=gaps, longest_gap=longest,
                rates_hz=rates, stale_samples=stale, max_sample_age=oldest, max_gap=max(longest.values()))
    return EpisodeRecord(t=(ticks - first_ns) * 1e-9, q=np.asarray(q), qd=np.asarray(qd),
                         effort=np.asarray(effort), q_ref=q_ref, ball_pos=resampled["ball"].values,
                         cup_pos=cup_pos, cup_axis=cup_axis, info=info)


def _unit_axis(rows: np.ndarray) -> np.ndarray:
    """Interpolated cup rows (position, axis): the axis back to unit length."""
    out = rows.copy()
    out[:, 3:] /= np.linalg.norm(out[:, 3:], axis=1, keepdims=True)
    return out


def pose_rows(positions, quaternions=None) -> np.ndarray:
    """Rows of a pose stream: positions (m, 3) [and the z axes of quaternions (m, 4) x, y, z, w:
    the cup's axis], as :func:`assemble_record` takes them."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 3)
    if quaternions is None:
        return pos
    quats = np.asarray(quaternions, dtype=float).reshape(-1, 4)
    return np.hstack([pos, quaternion_z_axis(quats) if len(quats) else np.empty((0, 3))])
