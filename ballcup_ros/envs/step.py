"""The step-based environment: one step is one control tick (2 ms) of the simulated arm.

==============  ==============================================================================
Observation     ``Box((26,), float64)`` (27 with ``residual=True``): measured joint positions
                (7, rad) and velocities (7, rad/s), ball position (3, m, world) and velocity
                (3, m/s), rim-centre position (3, m) and velocity (3, m/s); velocities of ball
                and cup are finite differences of the positions (what a motion-capture stream
                gives; 0 at the first tick); with ``residual`` last the DMP's phase (1 -> 0).
Action          ``control="acceleration"`` (default): joint accelerations (7, rad/s^2), bounds
                ``+-max_acceleration`` (default per joint: the effort limit over the joint's
                own inertia at the start posture, the acceleration the motor can give alone).
                They are integrated into a reference (q, qd, qdd) for the computed-torque
                controller (semi-implicit Euler), kept inside the position and speed limits
                (:class:`ballcup_ros.robot.safety.ReferenceGuard`). With ``residual=True`` the
                action is added to the imitated DMP's acceleration (and integrated on top of its
                positions and velocities): action 0 plays the imitated movement.
                ``control="torque"``: joint torques (7, N m), bounds the URDF's effort limits.
Reward          The rim reward ``exp(-alpha d^2)`` at the step of the first downward rim
                crossing (the same interpolated crossing the episodic reward finds), 0 otherwise.
Terminated      The ball has been in the cup for 0.5 s (a catch, ``info["success"]``), or the ball
                is below ``floor_height``.
Truncated       After the episodic episode's length (the DMP's duration plus the settle time:
                2537 ticks, 5.07 s).
Info            ``t`` (s), ``crossed`` (the crossing happened so far), ``t_c`` and
                ``miss_distance`` (None before it), ``in_cup``, ``success``, ``guarded`` (ticks the
                reference was held inside the limits); on the last step ``record`` (the
                EpisodeRecord).
==============  ==============================================================================

It runs the episode loop of ``learn()`` one tick at a time
(:class:`ballcup_ros.task.runner.EpisodeStepper`: the sim, the computed-torque controller, the
record), so with ``residual=True`` and zero actions its rewards add up to the episodic
environment's for the imitated weights, bit for bit.
"""
from __future__ import annotations

from typing import Optional

import gymnasium as gym
import numpy as np

from ballcup_ros.common.params import load_defaults
from ballcup_ros.envs.rendering import StateRenderer
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.dynamics import InverseDynamics
from ballcup_ros.robot.safety import ReferenceGuard, SafetyLimits
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.task.episode import default_crossing_offset, default_dmp, default_settle_time
from ballcup_ros.task.reward import DEFAULT_SUCCESS_WINDOW, ball_in_cup, rim_reward
from ballcup_ros.task.runner import EpisodeStepper

__all__ = ["BallInCupStepEnv", "DEFAULT_FLOOR_HEIGHT"]

#: m (world z): a ball below this is lost (it starts hanging at 0.72 m)
DEFAULT_FLOOR_HEIGHT = 0.3
_CONTROLS = ("acceleration", "torque")
#: m: two samples this far on one side of a plane cannot cross it (the axis is unit to ~1e-15)
_MARGIN = 1e-6


class BallInCupStepEnv(gym.Env):
    """Ball-in-a-cup, one control tick per step (see the module docstring's table).

    Parameters
    ----------
    control : str
        ``"acceleration"`` or ``"torque"``.
    residual : bool
        Acceleration control on top of the imitated DMP (and its phase in the observation).
    max_acceleration : float or array_like (7,), optional
        rad/s^2, the action bound of acceleration control (default from the effort limits).
    perturbed : bool
        Randomise the toy per episode as ``rollout(seed=k)`` does.
    sim_config : mapping, optional
        Overrides of ``config/sim.yaml``.
    dmp : DMP, optional
        The imitated movement (default the shipped one): the residual's base and the episode length.
    floor_height : float
        m, world z below which the ball ends the episode.
    crossing_offset : float, optional
        m, the reward's crossing plane above the rim plane (default the learner's).
    render_mode : str, optional
        ``"rgb_array"``: :meth:`render` returns the latest recorded state, (480, 640, 3) uint8.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, *, control: str = "acceleration", residual: bool = False, max_acceleration=None,
                 perturbed: bool = False, sim_config: Optional[dict] = None, dmp: Optional[DMP] = None,
                 floor_height: float = DEFAULT_FLOOR_HEIGHT, crossing_offset: Optional[float] = None,
                 render_mode: Optional[str] = None):
        if control not in _CONTROLS:
            raise ValueError(f"control: expected one of {_CONTROLS}, got {control!r}")
        if residual and control != "acceleration":
            raise ValueError("residual=True needs control='acceleration' (the residual is an acceleration)")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.control, self.residual, self.render_mode = control, bool(residual), render_mode
        self.floor_height = float(floor_height)
        self.crossing_offset = default_crossing_offset() if crossing_offset is None else float(crossing_offset)
        config = dict(sim_config or {})
        if perturbed:
            config["perturbation"] = {**config.get("perturbation", {}), "enabled": True}
        self._config = config
        self.sim = BallCupSim(config or None)
        self.controller = InverseDynamics(self.sim.robot)
        self.dmp = (default_dmp() if dmp is None else dmp).copy()
        _, self._base_q, self._base_qd, self._base_qdd = self.dmp.rollout()
        self._base_phase = self.dmp.phase(np.arange(len(self._base_q)) * self.dmp.dt)
        settle = int(round(default_settle_time() / self.sim.dt))
        self.max_ticks = len(self._base_q) + settle
        self.stepper = EpisodeStepper(self.sim, self.controller, self.max_ticks)
        dmp_defaults = load_defaults("dmp")
        self.limits = SafetyLimits.from_urdf(self.sim.robot.urdf_path,
                                             margin=float(dmp_defaults["position_margin"]),
                                             velocity_fraction=float(dmp_defaults["velocity_margin"]))
        self.cup = self.sim.cup_geometry
        n = self.sim.n_joints
        if control == "torque":
            self.action_space = gym.spaces.Box(-self.limits.effort, self.limits.effort, dtype=np.float64)
        else:
            bound = self._acceleration_bound() if max_acceleration is None else np.broadcast_to(
                np.asarray(max_acceleration, dtype=float), (n,)).copy()
            if not np.all(np.isfinite(bound) & (bound > 0)):
                raise ValueError(f"max_acceleration: expected finite values > 0 rad/s^2, got {bound}")
            self.action_space = gym.spaces.Box(-bound, bound, dtype=np.float64)
        size = 2 * n + 12 + (1 if residual else 0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), dtype=np.float64)
        self._renderer: Optional[StateRenderer] = None
        self._started = False

    def _acceleration_bound(self) -> np.ndarray:
        """Per joint: effort limit / the joint's own inertia (the mass matrix's diagonal, the
        motor's reflected inertia included) at the start posture, rad/s^2."""
        q0 = np.asarray(self.sim.config["start_posture"], dtype=float)
        return self.limits.effort / np.diag(self.controller.mass_matrix(q0))

    # -- the Gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Start an episode (``seed``: as :meth:`BallInCupEnv.reset`). Returns ``(observation, info)``."""
        super().reset(seed=seed)
        if seed is not None:
            self.sim.rng = np.random.default_rng(seed)
            self.sim.reset()                  # what BallCupSim's constructor draws
        q0 = self.stepper.reset()
        self._q_ref, self._qd_ref = q0.copy(), np.zeros_like(q0)
        self._res_q, self._res_qd = np.zeros_like(q0), np.zeros_like(q0)
        self.guard = ReferenceGuard(self.limits)
        self._crossing = None
        self._in_cup_since: Optional[int] = None
        self._started = True
        return self._observation(), {"episode_params": dict(self.sim.episode_params), "t": 0.0}

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected {self.action_space.shape[0]} finite numbers "
                             f"({self.control}), got {a!r}")
        st = self.stepper
        if self.control == "torque":
            st.step_torque(a)
        else:
            st.step(*self._reference(st.n, a))
        n, rec, dt = st.n, st.rec, self.sim.dt
        reward = 0.0
        # heights above the rim plane: the full scoring only near a crossing or inside the cup
        h0, h1 = (float(np.dot(rec["ball_pos"][i] - rec["cup_pos"][i], rec["cup_axis"][i])) for i in (n - 1, n))
        off = self.crossing_offset
        near_plane = not ((h0 > off + _MARGIN and h1 > off + _MARGIN) or (h0 < off - _MARGIN and h1 < off - _MARGIN))
        if self._crossing is None and near_plane:
            c = rim_reward(np.array([(n - 1) * dt, n * dt]), rec["ball_pos"][n - 1:n + 1],
                           rec["cup_pos"][n - 1:n + 1], rec["cup_axis"][n - 1:n + 1],
                           crossing_offset=self.crossing_offset)
            if c.t_c is not None:
                self._crossing, reward = c, c.reward
        in_cup = h1 <= _MARGIN and bool(ball_in_cup(rec["ball_pos"][n:n + 1], rec["cup_pos"][n], rec["cup_axis"][n],
                                                     self.cup)[0])
        self._in_cup_since = (self._in_cup_since if self._in_cup_since is not None else n) if in_cup else None
        success = in_cup and (n - self._in_cup_since) * dt >= DEFAULT_SUCCESS_WINDOW - 1e-9
        lost = rec["ball_pos"][n][2] < self.floor_height
        terminated = bool(success or lost)
        truncated = bool(st.done and not terminated)
        c = self._crossing
        info = {"t": n * dt, "crossed": c is not None, "t_c": None if c is None else c.t_c,
                "miss_distance": None if c is None else c.miss_distance, "in_cup": in_cup,
                "success": bool(success), "guarded": self.guard.guarded}
        if terminated or truncated:
            info["record"] = st.record(info={"env": "BallInCupStep"})
            self._started = False
        return self._observation(), float(reward), terminated, truncated, info

    def _reference(self, k: int, a: np.ndarray):
        """The reference (q, qd, qdd) of tick ``k`` for acceleration ``a``."""
        dt = self.sim.dt
        if self.residual:
            self._res_qd = self._res_qd + a * dt
            self._res_q = self._res_q + self._res_qd * dt
            if k < len(self._base_q):
                q, qd, qdd = self._base_q[k] + self._res_q, self._base_qd[k] + self._res_qd, self._base_qdd[k] + a
            else:                                       # the settle time: hold the end posture
                q, qd, qdd = self._base_q[-1] + self._res_q, self._res_qd + 0.0, a + 0.0
        else:
            self._qd_ref = self._qd_ref + a * dt
            self._q_ref = self._q_ref + self._qd_ref * dt
            q, qd, qdd = self._q_ref, self._qd_ref, a
        q, qd, qdd, fault = self.guard(q, qd, qdd)
        if fault is not None and not self.residual:     # a stopped joint stays stopped
            self._q_ref, self._qd_ref = q.copy(), qd.copy()
        return q, qd, qdd

    def _observation(self) -> np.ndarray:
        st, dt = self.stepper, self.sim.dt
        n, rec = st.n, st.rec
        prev = max(n - 1, 0)
        ball, cup = rec["ball_pos"][n], rec["cup_pos"][n]
        parts = [rec["q"][n], rec["qd"][n], ball, (ball - rec["ball_pos"][prev]) / dt,
                 cup, (cup - rec["cup_pos"][prev]) / dt]
        if self.residual:
            k = min(n, len(self._base_phase) - 1)
            parts.append([self._base_phase[k] if n < len(self._base_phase) else 0.0])
        return np.concatenate(parts).astype(np.float64)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = StateRenderer(sim_config=self._config or None)
        rec, n = self.stepper.rec, self.stepper.n
        if not rec:
            return self._renderer.state(self.sim)
        return self._renderer.frame(rec["q"][n], rec["ball_pos"][n], rec["cup_pos"][n])

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
