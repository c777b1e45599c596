"""The DMP's swing-up with the model-based catch, as an episode's reference source (no ROS).

The split of Nemec et al. (2010) on Kober & Peters' DMP: the DMP plays its reference; once
the string is slack and the ball's flight is known well enough (the *hand-off*,
:class:`~ballcup_ros.task.catch.handoff.HandOff` on a :class:`~ballcup_ros.task.catch.flight.FlightFit`),
the ball's passage through the rim is predicted against the DMP's *own* future rim path
(:class:`~ballcup_ros.task.catch.rim_path.RimPath`) and a smooth rim offset
(:class:`~ballcup_ros.task.catch.offset_plan.OffsetPlan`) moves the cup there, re-planned every
tick until shortly before the crossing, at rest before it and held after it. Joint references
are the DMP's plus the offset mapped by damped least squares, keeping the cup's orientation. Each
plan is checked over the rest of the episode against the position and velocity limits and the
catch's acceleration limits, its target scaled back where it would break one; the reference
guard behind it clips nothing (counted if it ever does). Stale motion capture during the flight
makes the correction decay to the DMP's path. Without a hand-off the DMP runs alone.

The direct episode loop and the ``dmp`` node run this same class: in lockstep, bit for bit.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ballcup_ros.robot.safety import ReferenceGuard
from ballcup_ros.task.catch.flight import FlightFit
from ballcup_ros.task.catch.handoff import HandOff
from ballcup_ros.task.catch.offset_plan import OffsetPlan, largest_scale, quintic_basis
from ballcup_ros.task.catch.rim_path import RimPath
from ballcup_ros.task.catch.settings import CatchSettings

__all__ = ["CatchingDMPSource", "IKCannotHoldTheCup"]

#: ticks at the start over which the hanging ball gives the string's length
_LENGTH_TICKS = 10
#: s ahead of now that intercepts are looked for
_LOOKAHEAD = 0.8
#: m: an intercept that moved less than this since the committed plan's is not re-planned
_REPLAN_TOLERANCE = 5e-4
#: s: once a plan runs, intercepts are looked for this close to its crossing (refined, not replaced)
_REFINE_WINDOW = 0.01
#: ticks between two searches of a running plan's crossing tick (between them its aim is updated)
_SEARCH_EVERY = 10
#: rad, rad/s, rad/s^2 kept free of the limits by a plan (rounding, not margin)
_EDGE = 1e-9


def _apply(maps: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Row-wise ``maps[i] @ vectors[i]``: (n, a, b) and (n, b) -> (n, a)."""
    return np.matmul(maps, vectors[:, :, None])[:, :, 0]


class IKCannotHoldTheCup(ValueError):
    """The robot cannot move the rim while keeping the cup's orientation (its rim Jacobian
    is rank-deficient along the movement)."""


class CatchingDMPSource:
    """A DMP's rollout, its settle time, and the catch on top (a reference source of
    :mod:`ballcup_ros.task.runner`).

    Parameters
    ----------
    q, qd, qdd : ndarray, (m, n_joints)
        The DMP's rollout (rad, rad/s, rad/s^2), one row per tick.
    settle_ticks : int
        Ticks of holding after the movement.
    settings : CatchSettings
    kinematics : CupKinematics
        The robot's rim kinematics (the torque node's model).
    limits : SafetyLimits
        The dmp node's: positions less ``position_margin``, velocities ``velocity_margin`` of
        the URDF's. The correction is planned within them and guarded by them.
    dt : float
        s per tick.

    Raises
    ------
    IKCannotHoldTheCup
        The rim cannot be moved with the cup's orientation held along the movement.
    ValueError
        ``max_acceleration`` does not have one value per joint.
    """

    wants_observation = True
    #: the direct episode loop adds its torque saturations to :meth:`info`'s ``catch``
    reports_saturations = True

    def __init__(self, q, qd, qdd, settle_ticks: int, settings: CatchSettings, kinematics, limits, dt: float):
        self.q, self.qd, self.qdd = q, qd, qdd
        self.n_move = len(q)
        self.n_ticks = self.n_move + int(settle_ticks)
        self.settings = settings
        n = q.shape[1]
        if len(settings.max_acceleration) != n:
            raise ValueError(f"catch.max_acceleration: {len(settings.max_acceleration)} values for a robot "
                             f"of {n} joints (one per joint)")
        self.dt = float(dt)
        self.dt_ns = int(round(self.dt * 1e9))
        self.path = RimPath(kinematics, q, self.dt, settings.ik_damping)
        self._check_ik(kinematics)
        self.rim_height = kinematics.rim_height
        self._kinematics = kinematics
        self._below = self.rim_height + 0.05   # m under the rim: the anchor's depth, with room for tracking
        self.limits = limits
        self.acc_limit = np.asarray(settings.max_acceleration, dtype=float)
        self.guard = ReferenceGuard(limits)
        self._zero = np.zeros(n)
        self.handoff = HandOff(settings.slack_margin, settings.apex_margin)
        self.fit = FlightFit()
        self.begin(None)

    def _check_ik(self, kinematics) -> None:
        """IKCannotHoldTheCup where a unit rim offset does not move the rim by about one unit
        (with the orientation held) at some tick of the movement's last second."""
        rows = np.arange(max(0, self.n_move - int(round(1.0 / self.dt))), self.n_move, 25)
        for k in rows:
            pin_q = self.q[k]
            jac = kinematics.jacobian_and_drift(pin_q, self._zero_like(pin_q))[0]
            moved = jac[:3] @ self.path.maps[k]
            if np.min(np.linalg.svd(moved, compute_uv=False)) < 0.5:
                raise IKCannotHoldTheCup(
                    f"the robot cannot move the rim with the cup's orientation held at t = {k * self.dt:.2f} s "
                    "of the movement (its rim Jacobian has less than 6 independent directions): "
                    "run it with catch.mode none")

    @staticmethod
    def _zero_like(x):
        return np.zeros_like(x)

    # -- the episode -------------------------------------------------------------------------
    def begin(self, q0) -> None:
        self.k = 0
        self.fit.reset()
        self.handoff.length = None
        self._length_samples: list[float] = []
        self.plan: Optional[OffsetPlan] = None
        self.handed_off = self.frozen = self.stale = False
        self.t_handoff = self.t_cross = None
        self.replans = self.scaled = self.kept = 0
        self.scale_min = 1.0
        self.clipped = 0
        self.aim = None
        self._tracking = np.zeros(3)
        self._offsets = None
        self._raw_aim = None
        self._searched = -1
        self._final = None
        self.ticks_corrected = 0
        self.max_offset = 0.0
        self._last_ball_t = None
        self.note = "no hand-off (the string never slack with the flight clearing the rim)"

    def tick(self, obs):
        k = self.k
        if k >= self.n_ticks:
            return None
        self.k = k + 1
        row = min(k, self.n_move - 1)
        if k < self.n_move:
            q, qd, qdd = self.q[k], self.qd[k], self.qdd[k]
        else:
            q, qd, qdd = self.q[-1], self._zero, self._zero
        if self.settings.active:
            if obs is not None:
                self._observe(obs, k)
            elif self.handed_off and not (self.frozen or self.stale):
                # no new sample this tick (motion capture slower than the joint states, or gone)
                t_now = k * self.dt_ns * 1e-9
                if t_now - self._last_ball_t > self.settings.max_pose_age:
                    self._decay(k, t_now)
        if self.plan is not None:
            dq, dqd, dqdd, offset = self._joint_offset(k, row)
            self.max_offset = max(self.max_offset, float(np.abs(offset).max()))
            if not self.settings.dry_run:
                self.ticks_corrected += 1
                # the DMP's own reference was checked whole before the movement; a corrected
                # one passes the guard (planned within the limits: it should change nothing)
                q, qd, qdd, changed = self.guard(q + dq, qd + dqd, qdd + dqdd)
                if changed is not None:
                    self.clipped += 1
        self._final = q
        return q, qd, qdd

    def final_reference(self) -> np.ndarray:
        return self._final if self._final is not None else self.q[-1]

    # -- what the catch sees ------------------------------------------------------------------
    def _observe(self, obs, k: int) -> None:
        if self.frozen or self.stale:
            return                                    # the plan is final
        ball = obs.ball_pos
        if not math.isfinite(float(ball.sum())):
            return                                    # a lost or broken sample: nothing to learn
        row = self.path.index(k)
        if self.handoff.length is not None and not self.handed_off and ball[2] < self.path.rim[row, 2] - self._below:
            # below the anchor gravity keeps the string taut: no flight starts there (the gate on
            # the reference's rim; the cup itself only past it)
            if self.fit.n:
                self.fit.reset()
            return
        # the cup from the measured joints: no cup pose to decode, no cup mocap needed
        cup, rot = self._kinematics.pose(obs.q)
        anchor = cup - self.rim_height * rot[:, 2]
        if self.handoff.length is None:
            self._length_samples.append(self.handoff.distance(ball, anchor))
            if len(self._length_samples) >= _LENGTH_TICKS:
                self.handoff.length = float(np.mean(self._length_samples))
            return
        t_now = k * self.dt_ns * 1e-9
        t_ball = getattr(obs, "ball_time", None)
        t_ball = t_now if t_ball is None else t_ball
        fresh = self._last_ball_t is None or t_ball > self._last_ball_t
        if fresh:
            self._last_ball_t = t_ball
        if not self.handed_off:
            if self.handoff.slack(ball, anchor):
                if fresh:
                    self.fit.add(t_ball, ball)
            elif self.fit.n:
                self.fit.reset()
            self._try_handoff(t_now, cup, row)
            if not self.handed_off:
                return
        elif fresh:
            self.fit.add(t_ball, ball)
        if t_now - self._last_ball_t > self.settings.max_pose_age:
            self._decay(k, t_now)
            return
        self._replan(k, t_now)

    def _try_handoff(self, t_now: float, cup: np.ndarray, row: int) -> None:
        s, fit = self.settings, self.fit
        rim_z = float(cup[2])
        if fit.n < s.min_samples or fit.span < s.min_flight:
            return
        if fit.residual > s.max_residual:
            self.note = f"no hand-off: the flight fit's residual {fit.residual * 1e3:.1f} mm (the string pulling)"
            return
        now = fit.state(t_now)
        if now.position[2] > rim_z and self.handoff.clears_rim(now.position, now.velocity, rim_z):
            self.handed_off, self.t_handoff = True, t_now
            self.note = "handed off"
            # where the measured rim is off the reference's (the arm's tracking error) at the
            # hand-off, before any correction: the intercept aims the real cup, not the reference
            self._tracking = cup - self.path.rim[row]

    # -- planning -------------------------------------------------------------------------------
    def _state_now(self, t_now: float):
        if self.plan is None:
            z = np.zeros(3)
            return z, z, z
        return self.plan.state(t_now)

    def _replan(self, k: int, t_now: float) -> None:
        if self.plan is not None and k - self._searched < _SEARCH_EVERY:
            self._reaim(k, t_now)
            return
        self._searched = k
        s, path = self.settings, self.path
        # a first plan needs min_horizon; once one runs, it is refined up to freeze_time
        horizon_min = s.min_horizon if self.plan is None else 2.0 * self.dt
        first = k + max(1, int(math.ceil((horizon_min + s.arrive_early) / self.dt)))
        last = min(self.n_ticks - 1, k + int(_LOOKAHEAD / self.dt))
        if self.plan is not None:                 # refine around the committed crossing
            around = int(round(self.t_cross / self.dt))
            span = int(round(_REFINE_WINDOW / self.dt))
            first, last = max(first, around - span), min(last, around + span)
        else:                                     # where the ball comes down past the cup's reach
            first, last = self._descent_window(first, last, t_now)
        if first > last:
            return
        ticks = np.arange(first, last + 1)
        times = ticks * self.dt_ns * 1e-9
        ball = self.fit.positions(times)
        vz = self.fit.state(times[0]).velocity[2] + self.fit.g[2] * (times - times[0])
        offset = ball - path.rim_at(ticks) - self._tracking
        offset[:, 2] -= s.aim_height
        ok = ((vz < 0.0) & (offset[:, 2] >= -s.max_drop) & (offset[:, 2] <= s.max_rise)
              & (np.hypot(offset[:, 0], offset[:, 1]) <= s.max_offset))
        if not ok.any():
            return
        ticks, times, offset = ticks[ok], times[ok], offset[ok]
        rows = path.index(ticks)
        p_now = self._state_now(t_now)[0]
        now_row = path.index(k)
        dq_now = path.maps[now_row] @ p_now
        need = _apply(path.maps[rows], offset) - dq_now
        horizon = (times - s.arrive_early - t_now)[:, None]
        # the peak speed (on top of the DMP's own there) and acceleration of a minimum-jerk move
        # of |need| in the horizon, as shares of the limits: the intercept that asks least
        need = np.abs(need)
        own = np.abs(self._dmp(rows, ticks, 1))
        cost = np.max(np.maximum((own + 1.875 * need / horizon) / self.limits.velocity,
                                 5.774 * need / (self.acc_limit * horizon ** 2)), axis=1)
        best = int(np.argmin(cost))
        t_cross, aim = float(times[best]), offset[best]
        spread = self.fit.position_std(times[best:best + 1])[0]
        vel = self.fit.state(t_cross).velocity
        spread *= math.sqrt(1.0 + (vel[0] ** 2 + vel[1] ** 2) / max(vel[2] ** 2, 1e-6))
        if spread > s.max_crossing_std:
            return
        if t_cross - t_now <= s.freeze_time:
            self.frozen = True
        if (self.plan is not None and t_cross == self.t_cross
                and float(np.max(np.abs(aim - self._raw_aim))) < _REPLAN_TOLERANCE):
            return                                    # the committed plan still aims there
        target = self._refined(int(rows[best]), aim)
        if self._commit(k, t_now, t_cross, target):
            self._raw_aim = aim

    def _reaim(self, k: int, t_now: float) -> None:
        """Between two searches for the crossing: the same crossing tick, the aim point at it from
        the newest fit (a control tick's budget: no search over candidates)."""
        s, path = self.settings, self.path
        if self.t_cross - t_now <= s.freeze_time:
            self.frozen = True
        tick = int(round(self.t_cross / self.dt))
        aim = self.fit.state(self.t_cross).position - path.rim_at(tick) - self._tracking
        aim[2] -= s.aim_height
        if not (-s.max_drop <= aim[2] <= s.max_rise and math.hypot(aim[0], aim[1]) <= s.max_offset):
            return
        if float(np.max(np.abs(aim - self._raw_aim))) < _REPLAN_TOLERANCE:
            return
        if self._commit(k, t_now, self.t_cross, self._refined(int(path.index(tick)), aim)):
            self._raw_aim = aim

    def _descent_window(self, first: int, last: int, t_now: float) -> tuple[int, int]:
        """The ticks in ``[first, last]`` at which the predicted ball comes down between the
        highest the rim may be raised to and the lowest it may be lowered to along the DMP's
        path (closed form: two plane crossings of the fitted flight)."""
        s, fit = self.settings, self.fit
        rim_z = self.path.rim[self.path.index(first):self.path.index(last) + 1, 2] + self._tracking[2]
        top = float(rim_z.max()) + s.aim_height + s.max_rise
        bottom = float(rim_z.min()) + s.aim_height - s.max_drop
        above = fit.crossing_down(top, t=t_now)
        below = fit.crossing_down(bottom, t=t_now)
        if below is None:                         # the flight never gets that low: nothing to aim at
            return first, first - 1
        start = t_now + above.time if above is not None else t_now
        return (max(first, int(math.floor(start / self.dt))),
                min(last, int(math.ceil((t_now + below.time) / self.dt))))

    def _refined(self, row: int, aim: np.ndarray) -> np.ndarray:
        """The offset command whose joint posture puts the rim at the aimed point (two Newton
        steps on the linear map's error)."""
        path = self.path
        want = path.rim[row] + aim
        cmd = aim.copy()
        for _ in range(2):
            cmd = cmd + (want - path.moved_rim(self.q[row] + path.maps[row] @ cmd))
        return cmd

    def _commit(self, k: int, t_now: float, t_cross: float, target: np.ndarray) -> bool:
        """Plan from the present offset state to ``target`` at rest ``arrive_early`` before
        ``t_cross``, scaled back into the limits - towards the committed plan's target (none
        before the first plan), which is within them; False (the committed plan stands) when
        even that cannot be done in the new horizon."""
        duration = t_cross - self.settings.arrive_early - t_now
        base = np.zeros(3) if self.plan is None else self.plan.target
        checked = self._checked(k, t_now, duration, base, target - base)
        if checked is None:
            self.kept += 1
            return False
        scale, self._offsets = checked
        self.plan = OffsetPlan(t_now, duration, self._state_now(t_now), base + (target - base) * scale)
        self.t_cross, self.aim = t_cross, target
        self.replans += 1
        if scale < 1.0:
            self.scaled += 1
            self.scale_min = min(self.scale_min, scale)
        return True

    def _decay(self, k: int, t_now: float) -> None:
        """Stale motion capture: back to the DMP's path over ``decay_time`` (as fast as the
        limits allow if slower), and no more plans."""
        self.stale = True
        self.note = f"motion capture stale during the flight (newest ball sample {t_now - self._last_ball_t:.3f} s old)"
        if self.plan is None:
            return
        checked = self._checked(k, t_now, self.settings.decay_time, np.zeros(3), np.zeros(3))
        if checked is not None:
            self._offsets = checked[1]
            self.plan = OffsetPlan(t_now, self.settings.decay_time, self._state_now(t_now), np.zeros(3))
            self.replans += 1

    def _checked(self, k: int, t_now: float, duration: float, base: np.ndarray, delta: np.ndarray):
        """The largest ``s`` in [0, 1] for which a plan from now to ``base + s delta`` breaks
        no limit over the rest of the episode, and that plan's offsets tick by tick (what the
        ticks then send, as checked): ``(s, (first tick, rim (n, 3), q, qd, qdd (n, n_joints)))``;
        None when not even ``s = 0`` keeps within the limits."""
        path = self.path
        end = max(int(math.ceil((t_now + duration) / self.dt)), self.n_move - 1) + 1
        ticks = np.arange(k, min(end, self.n_ticks - 1) + 1)
        rows = path.index(ticks)
        (p, v, a), (h, dh, ddh) = quintic_basis(ticks * self.dt_ns * 1e-9 - t_now, duration, *self._state_now(t_now))
        p, v, a = p + h[:, None] * base, v + dh[:, None] * base, a + ddh[:, None] * base
        maps, d_maps, dd_maps = path.maps[rows], path.d_maps[rows], path.dd_maps[rows]
        pm, dpm, ddpm = maps @ delta, d_maps @ delta, dd_maps @ delta
        q_fixed = self._dmp(rows, ticks, 0) + _apply(maps, p)
        qd_fixed = self._dmp(rows, ticks, 1) + _apply(maps, v) + _apply(d_maps, p)
        qdd_fixed = _apply(maps, a) + 2.0 * _apply(d_maps, v) + _apply(dd_maps, p)
        q_unit = h[:, None] * pm
        qd_unit = dh[:, None] * pm + h[:, None] * dpm
        qdd_unit = ddh[:, None] * pm + 2.0 * dh[:, None] * dpm + h[:, None] * ddpm
        lim = self.limits
        fixed = np.concatenate([q_fixed, qd_fixed, qdd_fixed], axis=1)
        unit = np.concatenate([q_unit, qd_unit, qdd_unit], axis=1)
        # planned a hair inside them: the ticks add the offset to the DMP's reference on their
        # own, and a plan at a limit's edge would pass it by a rounding error
        lower = np.concatenate([lim.lower, -lim.velocity, -self.acc_limit]) + _EDGE
        upper = np.concatenate([lim.upper, lim.velocity, self.acc_limit]) - _EDGE
        s = largest_scale(fixed, unit, lower, upper)
        if s is None:
            return None
        n = q_fixed.shape[1]
        offsets = fixed[:, :2 * n] - np.concatenate([self._dmp(rows, ticks, 0), self._dmp(rows, ticks, 1)], axis=1)
        return s, (int(ticks[0]), p + s * h[:, None] * delta, offsets[:, :n] + s * q_unit,
                   offsets[:, n:] + s * qd_unit, qdd_fixed + s * qdd_unit)

    def _dmp(self, rows: np.ndarray, ticks: np.ndarray, order: int) -> np.ndarray:
        """The DMP's reference positions (order 0) or velocities (1) at ``ticks`` (the hold after)."""
        if order == 0:
            return self.q[rows]
        out = self.qd[rows].copy()
        out[ticks >= self.n_move] = 0.0
        return out

    def _joint_offset(self, k: int, row: int):
        """The joint offsets (position, velocity, acceleration) of the committed plan at tick
        ``k``, and the rim offset (3,) m: as its check computed them (past its last tick, the
        hold's, which no longer change)."""
        first, rim, q, qd, qdd = self._offsets
        i = min(k - first, len(q) - 1)
        return q[i], qd[i], qdd[i], rim[i]

    # -- the record --------------------------------------------------------------------------------
    def info(self) -> dict:
        s = self.settings
        out = {"mode": s.mode, "dry_run": s.dry_run, "handed_off": self.handed_off, "note": self.note,
               "string_length": self.handoff.length, "replans": self.replans, "scaled_back": self.scaled,
               "scale_min": self.scale_min, "kept": self.kept, "stale": self.stale,
               "clipped_ticks": self.clipped, "max_offset": self.max_offset}
        if self.handed_off:
            out.update(handoff_time=self.t_handoff, crossing_time=self.t_cross,
                       aim=None if self.aim is None else [float(x) for x in self.aim])
        return {"catch": out}
