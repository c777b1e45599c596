"""The episodic environment: one step is one whole movement (Kober & Peters' view of the task,
the way fancy_gym's black-box environments expose motion primitives).

==============  ==============================================================================
Observation     ``Box((n_joints + 3,), float64)``: the start posture (rad, within the URDF's
                position limits) and the ball's start position (m, world). Constant unless
                ``perturbed`` (then the ball's start swing varies with the seed).
Action          ``Box((n_joints * n_basis,), float64)``, the DMP's weights flattened joint after
                joint (7 x 31 = 217): with ``relative=True`` (default) the change to the imitated
                weights, bounds ``+-weight_bound``; with ``relative=False`` the weights themselves,
                bounds ``imitated +- weight_bound``. Actions outside the bounds are run as given
                (a policy-search method's Gaussian samples are not clipped); a movement that would
                break a joint's position, speed or torque limit is not run.
Reward          The rim reward ``exp(-alpha d^2)`` (alpha = 100 /m^2) at the first downward rim
                crossing, 0 without one or for a refused movement.
Terminated      Always True after the one step.
Truncated       False, except over ROS on a realtime graph when the arm did not track the
                movement (a safety stop, a late or starved control loop: ``tracking_fault``).
Info            ``t_c`` (s or None), ``miss_distance`` (m or None), ``success`` (bool: the ball in
                the cup for the last 0.5 s), ``refused`` (None, or why the limits check refused the
                movement), ``episode_params`` (the perturbations drawn), ``record`` (the
                EpisodeRecord: every tick's joints, ball and cup; None when refused; with the
                catch, ``record.info["catch"]``: its hand-off, plans and corrections),
                ``tracking_fault`` (None, or why the movement is not the policy's outcome: then
                the reward is 0, truncated True) and ``health`` (the torque node's record of the
                movement over ROS, else None).
==============  ==============================================================================

With ``catch="model"`` (default) the model-based catch (:mod:`ballcup_ros.task.catch`) follows
the DMP's swing-up, as in ``learn()``; ``catch="none"`` is the DMP alone.

It runs the episode implementation of ``learn()`` and ``rollout()``:
:class:`ballcup_ros.task.episode.DirectRobot` on :class:`ballcup_ros.sim.simulator.BallCupSim`,
scored by :func:`ballcup_ros.task.episode.evaluate`. ``reset(seed=k)`` with ``perturbed=True``
draws what ``rollout(seed=k)`` draws, so ``step(0)`` then returns ``rollout(seed=k)``'s reward.
"""
from __future__ import annotations

from typing import Optional

import gymnasium as gym
import numpy as np

from ballcup_ros.envs.rendering import StateRenderer
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.description import joint_limits
from ballcup_ros.robot.safety import TrajectoryRejected
from ballcup_ros.sim.simulator import BallCupSim
from ballcup_ros.task.catch.policy import with_catch
from ballcup_ros.task.episode import DirectRobot, default_dmp, evaluate

__all__ = ["BallInCupEnv", "DEFAULT_WEIGHT_BOUND"]

#: half-width of the action box, in DMP weight units (the shipped PoWER explores with sigma 30)
DEFAULT_WEIGHT_BOUND = 1000.0


class BallInCupEnv(gym.Env):
    """Ball-in-a-cup, one movement per step (see the module docstring's table).

    Parameters
    ----------
    relative : bool
        Actions are changes to the imitated weights (True) or the weights themselves.
    weight_bound : float
        Half-width of the action box (DMP weight units, > 0).
    perturbed : bool
        Randomise the toy per episode as ``rollout(seed=k)`` does (string length, ball mass and
        start swing, command delay, sensor noise; ``config/sim.yaml`` ``perturbation.*``).
    sim_config : mapping, optional
        Overrides of ``config/sim.yaml``.
    dmp : DMP, optional
        The imitated policy (default the shipped one, ``data/initial_dmp.yaml``).
    crossing_offset : float, optional
        m, the reward's crossing plane above the rim plane (default the learner's, the ball radius).
    catch : "model", "none" or mapping
        The catch after the swing-up (as ``learn(catch=...)``): ``"model"`` (default) or ``"none"``
        (the DMP alone); the action stays the DMP's weights.
    render_mode : str, optional
        ``"rgb_array"``: :meth:`render` returns the last episode's frame at its rim crossing (else
        its last tick), or the start state before any step, (480, 640, 3) uint8.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, *, relative: bool = True, weight_bound: float = DEFAULT_WEIGHT_BOUND,
                 perturbed: bool = False, sim_config: Optional[dict] = None, dmp: Optional[DMP] = None,
                 crossing_offset: Optional[float] = None, catch="model", render_mode: Optional[str] = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        if not (np.isfinite(weight_bound) and weight_bound > 0):
            raise ValueError(f"weight_bound must be a finite number > 0, got {weight_bound!r}")
        self.render_mode = render_mode
        self.relative, self.perturbed = bool(relative), bool(perturbed)
        self.crossing_offset = crossing_offset
        self.dmp = (default_dmp() if dmp is None else dmp).copy()
        self.policy = with_catch(self.dmp, catch)      # the DMP itself without a catch
        self.imitated = self.dmp.weights_flat.copy()
        config = dict(sim_config or {})
        if perturbed:
            config["perturbation"] = {**config.get("perturbation", {}), "enabled": True}
        self._config = config
        self.sim = self._make_sim()
        self.robot = DirectRobot(self.sim)
        n = self.dmp.n_weights
        low = np.full(n, -float(weight_bound))
        high = np.full(n, float(weight_bound))
        if not self.relative:
            low, high = low + self.imitated, high + self.imitated
        self.action_space = gym.spaces.Box(low, high, dtype=np.float64)
        lim = joint_limits(self.sim.robot.urdf_path)
        self.observation_space = gym.spaces.Box(
            np.concatenate([lim.lower, np.full(3, -np.inf)]),
            np.concatenate([lim.upper, np.full(3, np.inf)]), dtype=np.float64)
        self._renderer: Optional[StateRenderer] = None
        self._obs: Optional[np.ndarray] = None
        self._last_record = None
        self._last_tick: Optional[int] = None

    def _make_sim(self) -> BallCupSim:
        return BallCupSim(self._config or None)

    # -- the Gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Start an episode. With ``seed`` the simulator's generator restarts from
        ``numpy.random.default_rng(seed)`` as a new ``BallCupSim(rng=...)`` does (the draws of
        its construction included); without, it goes on. Returns ``(observation, info)``, the
        observation the start state the next :meth:`step` runs from."""
        super().reset(seed=seed)
        if seed is not None:
            self.sim.rng = np.random.default_rng(seed)
            self.sim.reset()                  # what BallCupSim's constructor draws
        self._obs = self._peek_start()
        self._last_record, self._last_tick = None, None
        return self._obs.copy(), {"episode_params": dict(self.sim.episode_params)}

    def _peek_start(self) -> np.ndarray:
        """The start state of the next episode: reset the sim and restore its generator, so the
        episode's own reset draws the same."""
        state = self.sim.rng.bit_generator.state
        self.sim.reset()
        self.sim.rng.bit_generator.state = state
        return np.concatenate([self.sim.q, self.sim.ball_pos])

    def weights(self, action) -> np.ndarray:
        """The DMP weights (n_joints, n_basis) an action stands for."""
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action: expected shape {self.action_space.shape} (the DMP's "
                             f"{self.dmp.n_joints} x {self.dmp.n_basis} weights, flat), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action: expected finite numbers (NaN or inf given)")
        flat = self.imitated + a if self.relative else a
        return flat.reshape(self.dmp.n_joints, self.dmp.n_basis)

    def step(self, action):
        """Run one movement; returns ``(observation, reward, terminated, truncated, info)``."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        weights = self.weights(action)
        try:
            record = self._run(weights)
        except TrajectoryRejected as exc:
            info = {"t_c": None, "miss_distance": None, "success": False, "refused": str(exc),
                    "episode_params": dict(self.sim.episode_params), "record": None,
                    "tracking_fault": None, "health": None}
            return self._obs.copy(), 0.0, True, False, info
        result = evaluate(record, self._cup(), self.crossing_offset)
        crossing = result.score.crossing
        self._last_record = record
        self._last_tick = crossing.index if crossing.index is not None else len(record.t) - 1
        fault = self._tracking_fault(record)
        info = {"t_c": result.t_c, "miss_distance": result.miss_distance, "success": result.success,
                "refused": None, "episode_params": dict(record.info.get("episode_params", {})),
                "record": record, "tracking_fault": fault, "health": record.info.get("health")}
        if fault is not None:       # the host's fault, not the policy's outcome
            return self._obs.copy(), 0.0, False, True, info
        return self._obs.copy(), float(result.reward), True, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = StateRenderer(sim_config=self._config or None)
        if self._last_record is None:
            return self._renderer.state(self.sim)
        return self._renderer.tick(self._last_record, self._last_tick)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- the transport -----------------------------------------------------------------------
    def _run(self, weights: np.ndarray):
        """One episode of the imitated DMP with ``weights``: its EpisodeRecord."""
        self.dmp.weights = weights
        return self.robot.run(self.policy)

    def _cup(self):
        return self.robot.cup_geometry

    def _tracking_fault(self, record) -> Optional[str]:
        """Why the arm did not do what the movement asked, or None (the direct path: never)."""
        return None
