"""When the swing-up hands the ball over to the catch: the string slack and the flight high
enough (no ROS). Shared by the DMP's catch and SARSA's (:mod:`ballcup_ros.learning.swingup`), so
both read the flight the same way.

The string's length is measured, never read from a configuration: the distance from the
string's anchor (the cup's outer bottom centre, ``rim - rim_height * axis``) to the ball while
it hangs at rest at the episode's start.
"""
from __future__ import annotations

import math

import numpy as np

from ballcup_ros.task import ballistic

__all__ = ["HandOff", "anchor_of", "anchor_of_pose"]


def anchor_of(cup_pos: np.ndarray, cup_axis: np.ndarray, rim_height: float) -> np.ndarray:
    """The string's anchor (3,) m: ``rim_height`` below the rim centre along the cup's axis."""
    return cup_pos - rim_height * cup_axis


def anchor_of_pose(cup_pos: np.ndarray, quat_wxyz, rim_height: float) -> np.ndarray:
    """:func:`anchor_of` with the axis from the cup's unit quaternion (w, x, y, z): the third
    column of its rotation, in scalar arithmetic (a control tick's budget)."""
    w, x, y, z = (float(c) for c in quat_wxyz)
    n = w * w + x * x + y * y + z * z
    axis = np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y) / n])
    if n != 1.0:
        axis[:2] /= n
    return cup_pos - rim_height * axis


class HandOff:
    """Slack and apex tests against a string length measured at rest.

    Parameters
    ----------
    slack_margin : float
        m: the ball this much closer to the anchor than the string is long is flying.
    apex_margin : float
        m: the predicted apex must clear the rim plane by this.
    """

    def __init__(self, slack_margin: float, apex_margin: float):
        self.slack_margin, self.apex_margin = float(slack_margin), float(apex_margin)
        self.length = None

    @staticmethod
    def distance(ball_pos, anchor) -> float:
        """m from the anchor (3,) to the ball (3,), in scalar arithmetic (a tick's budget)."""
        dx, dy, dz = (float(ball_pos[i]) - float(anchor[i]) for i in range(3))
        return math.sqrt(dx * dx + dy * dy + dz * dz)

    def measure(self, ball_pos, anchor) -> float:
        """Take the string's length (m) from the ball hanging at rest below ``anchor``."""
        self.length = float(np.linalg.norm(np.asarray(ball_pos, dtype=float) - np.asarray(anchor, dtype=float)))
        return self.length

    def slack(self, ball_pos, anchor) -> bool:
        """The string is slack: the ball closer to the anchor than ``length - slack_margin``
        (:func:`ballcup_ros.task.ballistic.string_slack`'s test)."""
        return self.distance(ball_pos, anchor) < self.length - self.slack_margin

    def clears_rim(self, ball_pos, ball_vel, rim_z: float) -> bool:
        """The ballistic apex from ``ball_pos``, ``ball_vel`` is above ``rim_z + apex_margin``."""
        return ballistic.apex_height(ball_pos, ball_vel) > rim_z + self.apex_margin
