"""The ``sim`` node's hardware mode, without rclpy: what a real arm driver and a motion capture
system do to the timing of their messages.

* :class:`JitteredStamps` - stamps from a clock read at each sample plus Gaussian jitter,
  strictly increasing (a draw that would not increase gives the previous stamp + 1 ns).
* :class:`LatencyQueue` - samples held back a fixed latency after their capture, released in
  capture order once due.
* :class:`HardwareTiming` - both of these for /joint_states and the motion capture poses, and
  the random loss of samples, all drawn from generators seeded by one seed (a stream of its own
  per topic group, so the draws of one do not depend on how often the other one ran).

Every time is in integer nanoseconds of the caller's clock (the node's ROS clock in the node).
"""
from __future__ import annotations

from collections import deque
from typing import Any, Hashable, Mapping, Optional

import numpy as np

__all__ = ["JitteredStamps", "LatencyQueue", "HardwareTiming"]


class JitteredStamps:
    """Strictly increasing stamps: the clock reading plus Gaussian jitter.

    Parameters
    ----------
    jitter_std : float
        s, standard deviation of the jitter added to each clock reading (0: none).
    rng : numpy.random.Generator
        Source of the jitter draws (one draw per stamp, also when ``jitter_std`` is 0).
    """

    def __init__(self, jitter_std: float, rng: np.random.Generator):
        if not jitter_std >= 0.0:
            raise ValueError(f"jitter_std must be >= 0, got {jitter_std!r}")
        self.jitter_ns = float(jitter_std) * 1e9
        self.rng = rng
        self.last_ns: Optional[int] = None     # the last stamp given
        self.bumped = 0                        # stamps that were last + 1 ns instead

    def __call__(self, now_ns: int) -> int:
        """The stamp of a sample taken when the clock read ``now_ns``.

        Parameters
        ----------
        now_ns : int
            The clock reading, ns.

        Returns
        -------
        int
            ``now_ns`` plus the jitter (never below 0), or the previous stamp + 1 ns when that
            would not be later than the previous stamp.
        """
        stamp = max(0, int(now_ns) + int(round(self.rng.normal(0.0, self.jitter_ns))))
        if self.last_ns is not None and stamp <= self.last_ns:
            stamp = self.last_ns + 1
            self.bumped += 1
        self.last_ns = stamp
        return stamp


class LatencyQueue:
    """Samples released a fixed latency after they were taken, in the order they were taken.

    Parameters
    ----------
    latency : float
        s between taking a sample and releasing it (>= 0).
    maxlen : int
        At most this many samples wait; the oldest is dropped (and counted) beyond.
    """

    def __init__(self, latency: float, maxlen: int = 1000):
        if not latency >= 0.0:
            raise ValueError(f"latency must be >= 0, got {latency!r}")
        self.latency_ns = int(round(float(latency) * 1e9))
        self._queue: deque[tuple[int, Any]] = deque()
        self.maxlen = int(maxlen)
        self.overflowed = 0

    def __len__(self) -> int:
        return len(self._queue)

    def push(self, now_ns: int, item: Any) -> int:
        """Queue ``item``, taken when the clock read ``now_ns``; returns when it is due (ns)."""
        due = int(now_ns) + self.latency_ns
        self._queue.append((due, item))
        while len(self._queue) > self.maxlen:
            self._queue.popleft()
            self.overflowed += 1
        return due

    def pop_due(self, now_ns: int) -> list:
        """The queued items due at ``now_ns`` (due time <= ``now_ns``), oldest first.

        Release is in queue order: an item waits behind an earlier one that is not due yet
        (which happens only when the clock ran backwards between the two).
        """
        out = []
        q = self._queue
        while q and q[0][0] <= now_ns:
            out.append(q.popleft()[1])
        return out

    def next_due_ns(self) -> Optional[int]:
        """When the oldest queued item is due (ns), or None when the queue is empty."""
        return self._queue[0][0] if self._queue else None

    def clear(self) -> None:
        self._queue.clear()


class HardwareTiming:
    """Stamps, loss and latency of the sim node's hardware mode.

    /joint_states: one stamp per tick (:meth:`joint_state`), jittered, strictly increasing;
    a fraction ``state_loss`` of them is not published. Motion capture: per capture
    (:meth:`capture`) one stamp shared by its bodies (the capture time plus jitter, a stream
    of stamps of its own), each body's sample lost with probability ``mocap_loss``
    (independently), the rest released ``mocap_latency`` s after the capture (:meth:`due`).

    Parameters
    ----------
    stamp_jitter : float
        s, standard deviation of the Gaussian jitter on every stamp.
    mocap_latency : float
        s from a motion capture sample to its release.
    mocap_loss : float
        Fraction (0..1) of motion capture samples lost, drawn per body and sample.
    state_loss : float
        Fraction (0..1) of joint states lost.
    seed : int
        Seeds the draws: the joint states and the motion capture each have a stream of their
        own (``numpy.random.SeedSequence(seed).spawn(2)``), so the one's draws do not depend on
        how many samples the other took.
    """

    def __init__(self, stamp_jitter: float = 0.0002, mocap_latency: float = 0.003,
                 mocap_loss: float = 0.01, state_loss: float = 0.0, seed: int = 0):
        for name, value in (("mocap_loss", mocap_loss), ("state_loss", state_loss)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a fraction in [0, 1], got {value!r}")
        state_seq, mocap_seq = np.random.SeedSequence(int(seed)).spawn(2)
        self._state_rng = np.random.default_rng(state_seq)
        self._mocap_rng = np.random.default_rng(mocap_seq)
        self.state_stamps = JitteredStamps(stamp_jitter, self._state_rng)
        self.mocap_stamps = JitteredStamps(stamp_jitter, self._mocap_rng)
        self.queue = LatencyQueue(mocap_latency)
        self.mocap_loss, self.state_loss = float(mocap_loss), float(state_loss)
        self.counts = dict(states=0, states_lost=0, mocap_captures=0, mocap_samples=0,
                           mocap_lost=0, mocap_released=0)

    def joint_state(self, now_ns: int, keep: bool = False) -> tuple[int, bool]:
        """The stamp of a joint state taken at ``now_ns`` and whether to publish it.

        Parameters
        ----------
        now_ns : int
            The clock reading at the tick, ns.
        keep : bool
            True to publish it whatever the loss draw (the state at a reset); the draw is made
            anyway, so the stream of draws does not depend on ``keep``.

        Returns
        -------
        (int, bool)
            The stamp (ns) and True to publish, False when the state is lost.
        """
        stamp = self.state_stamps(now_ns)
        lost = bool(self._state_rng.random() < self.state_loss) and not keep
        self.counts["states"] += 1
        self.counts["states_lost"] += lost
        return stamp, not lost

    def capture(self, now_ns: int, samples: Mapping[Hashable, Any]) -> int:
        """A motion capture at ``now_ns``: stamp it, lose some, queue the others.

        Parameters
        ----------
        now_ns : int
            The clock reading at the capture, ns.
        samples : mapping
            Body (e.g. ``"ball"``) -> its sample; one loss draw per body, in the mapping's order.

        Returns
        -------
        int
            The capture's stamp (ns), shared by its bodies.
        """
        stamp = self.mocap_stamps(now_ns)
        self.counts["mocap_captures"] += 1
        for body, sample in samples.items():
            self.counts["mocap_samples"] += 1
            if self._mocap_rng.random() < self.mocap_loss:
                self.counts["mocap_lost"] += 1
                continue
            self.queue.push(now_ns, (body, stamp, sample))
        return stamp

    def due(self, now_ns: int) -> list[tuple[Hashable, int, Any]]:
        """The queued samples to publish at ``now_ns``: ``(body, stamp_ns, sample)``, in capture
        order."""
        out = self.queue.pop_due(now_ns)
        self.counts["mocap_released"] += len(out)
        return out
