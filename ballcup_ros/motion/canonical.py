"""The DMP's canonical system and its gains (Ijspeert/Schaal 2007, the reference code's values):
the phase ``x(t) = exp(-alpha_x tau t)`` that every joint's transformation system shares, with
``tau = TAU_PER_DURATION / duration``."""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ALPHA_Z", "BETA_Z", "ALPHA_X", "TAU_PER_DURATION", "phase"]

ALPHA_Z = 25.0                    #: transformation-system gain (1/s in scaled time)
BETA_Z = ALPHA_Z / 4.0            #: 6.25, critically damped with ALPHA_Z
ALPHA_X = ALPHA_Z / 3.0           #: canonical-system decay, 8.33
TAU_PER_DURATION = 0.5            #: tau = TAU_PER_DURATION / duration (reference code)


def phase(t: Any, tau: float) -> np.ndarray:
    """Phase ``x(t) = exp(-alpha_x tau t)``; t in s from the movement start, any shape."""
    return np.exp(-ALPHA_X * tau * np.asarray(t, dtype=float))
