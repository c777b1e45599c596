"""Frames of the environments for ``render_mode="rgb_array"``: the MuJoCo offscreen renderer the
replay's videos use (:class:`ballcup_ros.io.render.EpisodeRenderer`), made on the first frame."""
from __future__ import annotations

import numpy as np

from ballcup_ros.io.render import EpisodeRenderer

__all__ = ["StateRenderer"]

#: m, the camera looks this far below the rim centre (the cup and the hanging ball in view)
_BELOW_RIM = np.array([0.0, 0.0, -0.15])


class StateRenderer:
    """Images (height, width, 3) uint8 of a simulator's state or of a recorded tick.

    Parameters
    ----------
    width, height : int
        Pixels (<= 640 x 480).
    sim_config : mapping, optional
        Overrides of ``config/sim.yaml`` (the ball and string drawn).
    """

    def __init__(self, width: int = 640, height: int = 480, sim_config=None):
        self._renderer = EpisodeRenderer(width, height, sim_config=sim_config)

    def frame(self, q, ball_pos, cup_pos) -> np.ndarray:
        """The arm at ``q`` (7,) rad with the ball at ``ball_pos`` (3,) m, the camera on the cup
        at ``cup_pos`` (3,) m."""
        return self._renderer.frame(q, ball_pos, np.asarray(cup_pos) + _BELOW_RIM)

    def state(self, sim) -> np.ndarray:
        """The frame of ``sim`` (a BallCupSim) now."""
        return self.frame(sim.q, sim.ball_pos, sim.cup_pos)

    def tick(self, record, k: int) -> np.ndarray:
        """The frame of row ``k`` of ``record`` (an EpisodeRecord)."""
        return self.frame(record.q[k], record.ball_pos[k], record.cup_pos[k])

    def close(self) -> None:
        self._renderer.close()
