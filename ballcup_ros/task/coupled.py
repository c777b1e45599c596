"""A perceptually coupled DMP as an episode's reference source (Kober, Mohler & Peters 2008):
the DMP's open-loop reference plus the response to the coupling term
(:mod:`ballcup_ros.motion.coupling`) driven by the ball's state relative to the cup against the
state expected at that tick.

The perceived features (6): the ball centre minus the rim centre (m, world) and its rate of
change over the last tick (m/s), as poses on ``/ball/pose`` and ``/cup/pose`` give them. The
expected ones come from a reference episode (:func:`expected_perception`: the imitated DMP on
the nominal simulator). With all gains 0 the reference is the open-loop DMP's, bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ballcup_ros.motion.coupling import CouplingFilter, CouplingGains
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.safety import ReferenceGuard

__all__ = ["N_FEATURES", "CoupledPolicy", "policy_rows", "CoupledDMPSource", "perception", "expected_perception", "zero_gains"]

#: perceived features: ball minus rim centre (3, m) and its rate (3, m/s)
N_FEATURES = 6


def perception(ball_pos, cup_pos, dt: float) -> np.ndarray:
    """Features (n, 6) of recorded poses: ``ball - cup`` (n, 3) m and its backward difference
    over one tick (n, 3) m/s (0 at the first row)."""
    rel = np.asarray(ball_pos, dtype=float) - np.asarray(cup_pos, dtype=float)
    rate = np.zeros_like(rel)
    rate[1:] = (rel[1:] - rel[:-1]) / dt
    return np.hstack([rel, rate])


def expected_perception(record, n_ticks: int, dt: Optional[float] = None) -> np.ndarray:
    """The expected features (n_ticks, 6) at the movement's control ticks ``k dt`` from a
    reference episode's record.

    A record with a row per tick (the simulator, a driver at the DMP's rate) gives its first
    ``n_ticks`` rows as they are; one at another rate (a real arm's driver at 250 Hz, say), or
    with rows that are not finite (lost samples), is interpolated onto the ticks first (the ball minus the rim centre, linearly; its rate by
    the backward difference over one tick).

    Parameters
    ----------
    record : EpisodeRecord
        ``t`` (s from the movement's start), ``ball_pos``, ``cup_pos``.
    n_ticks : int
        The movement's control ticks (``dmp.n_steps + 1``).
    dt : float, optional
        s, the control period; default the record's first step.
    """
    t = np.asarray(record.t, dtype=float)
    dt = float(t[1] - t[0]) if dt is None else float(dt)
    grid = np.arange(n_ticks) * dt
    rel = np.asarray(record.ball_pos, dtype=float) - np.asarray(record.cup_pos, dtype=float)
    ok = np.all(np.isfinite(rel), axis=1)
    if len(t) >= n_ticks and np.all(np.abs(t[:n_ticks] - grid) < 1e-9) and ok[:n_ticks].all():
        return perception(record.ball_pos[:n_ticks], record.cup_pos[:n_ticks], dt)
    if t[-1] < grid[-1] - 1e-9:
        raise ValueError(f"the reference record ends at {t[-1]:.3f} s, before the movement's last tick "
                         f"at {grid[-1]:.3f} s")
    if ok.sum() < 2:
        raise ValueError("the reference record has fewer than 2 finite ball and cup samples")
    on_grid = np.stack([np.interp(grid, t[ok], rel[ok, i]) for i in range(3)], axis=1)
    return perception(on_grid, np.zeros_like(on_grid), dt)


def policy_rows(weights: np.ndarray, gains: Optional[np.ndarray] = None) -> np.ndarray:
    """One row per joint: its weights (n_joints, n_basis), followed by its flattened gains
    (n_joints, n_features, n_gain_basis, feature after feature) when given -> (n_joints, width):
    how a policy travels on ``/dmp/weights`` (:mod:`ballcup_ros.ros.logic.policy_message`)."""
    w = np.asarray(weights, dtype=np.float64)
    if gains is None:
        return np.ascontiguousarray(w)
    k = np.asarray(gains, dtype=np.float64)
    if k.ndim != 3 or k.shape[0] != w.shape[0]:
        raise ValueError(f"gains: expected shape ({w.shape[0]}, n_features, n_gain_basis), got {k.shape}")
    return np.ascontiguousarray(np.hstack([w, k.reshape(k.shape[0], -1)]))


@dataclass
class CoupledPolicy:
    """A DMP and its coupling: what an episode runs.

    Attributes
    ----------
    dmp : DMP
    gains : CouplingGains
        (n_joints, 6, n_basis) gains.
    expected : ndarray, (n_move, 6)
        The features expected at each tick of the movement (:func:`expected_perception`).
    """

    dmp: DMP
    gains: CouplingGains
    expected: np.ndarray

    def __post_init__(self):
        n_move = len(self.dmp.rollout()[0])
        if self.gains.shape[:2] != (self.dmp.n_joints, N_FEATURES):
            raise ValueError(f"gains: expected ({self.dmp.n_joints}, {N_FEATURES}, n_basis), got {self.gains.shape}")
        if np.shape(self.expected) != (n_move, N_FEATURES):
            raise ValueError(f"expected: shape ({n_move}, {N_FEATURES}) (the movement's ticks), "
                             f"got {np.shape(self.expected)}")

    # -- the learner's view: one parameter vector, the DMP's weights then the gains ----------
    @property
    def n_params(self) -> int:
        """``dmp.n_weights`` + the number of gains."""
        return self.dmp.n_weights + self.gains.flat.size

    @property
    def params_flat(self) -> np.ndarray:
        """The weights (joint after joint) followed by the gains (:attr:`CouplingGains.flat`)."""
        return np.concatenate([self.dmp.weights_flat, self.gains.flat])

    @params_flat.setter
    def params_flat(self, value) -> None:
        v = np.asarray(value, dtype=float)
        if v.shape != (self.n_params,):
            raise ValueError(f"params_flat: expected {self.n_params} numbers ({self.dmp.n_weights} weights, "
                             f"{self.n_params - self.dmp.n_weights} gains), got shape {v.shape}")
        n = self.dmp.n_weights
        self.dmp.weights_flat = v[:n]
        self.gains.flat = v[n:]

    @property
    def weights(self) -> np.ndarray:
        """The DMP's weights (n_joints, n_basis)."""
        return self.dmp.weights

    @property
    def rows(self) -> np.ndarray:
        """Weights and gains as ``/dmp/weights`` carries them (:func:`policy_rows`),
        (n_joints, n_basis + 6 n_gain_basis)."""
        return policy_rows(self.dmp.weights, self.gains.gains)

    def copy(self) -> "CoupledPolicy":
        return CoupledPolicy(self.dmp.copy(), CouplingGains(*self.gains.shape, gains=self.gains.gains),
                             self.expected.copy())


class CoupledDMPSource:
    """The coupled reference, one tick at a time (a reference source of
    :mod:`ballcup_ros.task.runner`): the movement, then ``settle_ticks`` of holding its last
    posture.

    Parameters
    ----------
    policy : CoupledPolicy
    settle_ticks : int
    limits : SafetyLimits, optional
        The coupled reference passes :class:`ballcup_ros.robot.safety.ReferenceGuard` with them:
        positions stopped short of the position limits (that joint's velocity and
        acceleration then 0), velocities clipped at ``limits.velocity`` (the open-loop part is
        checked before the movement starts). With the dmp node's limits (a velocity margin
        below the torque node's guard) the torque node's guard never changes a coupled
        reference, so both transports run the same one.
    """

    wants_observation = True

    def __init__(self, policy: CoupledPolicy, settle_ticks: int = 0, limits=None):
        self.policy = policy
        _, self.q, self.qd, self.qdd = policy.dmp.rollout()
        self.n_move = len(self.q)
        self.n_ticks = self.n_move + int(settle_ticks)
        self.filter = CouplingFilter(policy.dmp.n_joints, policy.dmp.duration, policy.dmp.dt)
        self.phi = policy.gains.basis(self.filter.phase(np.arange(self.n_move) * policy.dmp.dt))
        self.guard = None if limits is None else ReferenceGuard(limits)
        self._zero = np.zeros(policy.dmp.n_joints)
        self.k, self._prev_rel, self._prev_k, self._hold = 0, None, None, None
        self._last_error = np.zeros(N_FEATURES)
        self.clipped = 0

    def begin(self, q0) -> None:
        self.k, self._prev_rel, self._prev_k, self._hold = 0, None, None, None
        self._last_error = np.zeros(N_FEATURES)
        self.filter.reset()
        self.clipped = 0

    def _error(self, obs, k: int) -> np.ndarray:
        """The perceived features minus the expected ones at tick ``k``; without an
        observation (a tick whose state the robot did not send: a driver slower than the
        DMP's rate) the last error held. The rate is over the ticks since the last observation."""
        if obs is None:
            return self._last_error
        rel = obs.ball_pos - obs.cup_pos
        if self._prev_rel is None:
            rate = self._zero[:3]
        else:
            rate = (rel - self._prev_rel) / (self.policy.dmp.dt * (k - self._prev_k))
        self._prev_rel, self._prev_k = rel.copy(), k
        self._last_error = np.concatenate([rel, rate]) - self.policy.expected[k]
        return self._last_error

    def tick(self, obs):
        k = self.k
        if k >= self.n_ticks:
            return None
        self.k = k + 1
        if k >= self.n_move:
            if self._hold is None:
                self._hold = self._clip(self.q[-1] + self.filter.y)
            return self._hold, self._zero, self._zero
        gains = self.policy.gains
        c = gains.term(self.phi[k], self._error(obs, k)) if gains.active else self._zero
        dy, dqd, dqdd = self.filter.reference(c)
        ref = self._guarded(self.q[k] + dy, self.qd[k] + dqd, self.qdd[k] + dqdd)
        self.filter.step(c)
        return ref

    def _guarded(self, q, qd, qdd):
        if self.guard is None:
            return q, qd, qdd
        q, qd, qdd, changed = self.guard(q, qd, qdd)
        if changed is not None:
            self.clipped += 1
        return q, qd, qdd

    def _clip(self, q):
        return self._guarded(q, self._zero, self._zero)[0]

    def final_reference(self) -> np.ndarray:
        return self._hold if self._hold is not None else self.q[-1]

    def info(self) -> dict:
        return {"coupling": {"active": self.policy.gains.active, "clipped_ticks": self.clipped}}


def zero_gains(dmp: DMP, n_basis: int = 5) -> CouplingGains:
    """No coupling for ``dmp``: gains (n_joints, 6, n_basis) of 0."""
    return CouplingGains(dmp.n_joints, N_FEATURES, n_basis)
