"""The toy 1-D DMP reaching task shared by the optimizer tests (test_power, test_baselines)."""
import numpy as np

# -- a tiny self-contained 1-D DMP (point attractor + phase-gated forcing term) -------------------
# Schaal/Ijspeert form with the reference constants; the trajectory is linear in the weights,
# so the responses to each unit weight give y(t) = a + B theta exactly, and the optimum is known.

N_BASIS, DT, T = 10, 0.01, 1.0
AZ, BZ, AX = 25.0, 25.0 / 4, 25.0 / 3
CENTRES = np.exp(-AX * np.linspace(0.0, 1.0, N_BASIS))
WIDTHS = np.append(1.0 / (0.55 * np.diff(CENTRES)) ** 2, 1.0 / (0.55 * (CENTRES[-1] - CENTRES[-2])) ** 2)


def dmp_rollout(theta, y0=0.0, goal=1.0):
    """Euler-integrated 1-D DMP position, (T/DT,)."""
    y, z, x, ys = y0, 0.0, 1.0, []
    for _ in range(int(round(T / DT))):
        psi = np.exp(-0.5 * WIDTHS * (x - CENTRES) ** 2)
        f = psi @ theta * x / psi.sum()
        zd = AZ * (BZ * (goal - y) - z) + f
        y, z, x = y + z * DT, z + zd * DT, x - AX * x * DT
        ys.append(y)
    return np.array(ys)


_A = dmp_rollout(np.zeros(N_BASIS))
_B = np.stack([dmp_rollout(e) - _A for e in np.eye(N_BASIS)], axis=1)
VIA_IDX = [29, 59]                      # t = 0.3 s and 0.6 s
VIA_Y = np.array([1.3, 0.8])            # the reach must overshoot to 1.3, then dip to 0.8
C_TASK = 5.0


def toy_return(theta):
    """exp(-c * squared via-point error); its supremum is 1 (via points reachable)."""
    e = _A[VIA_IDX] + _B[VIA_IDX] @ theta - VIA_Y
    return float(np.exp(-C_TASK * e @ e))


START = toy_return(np.zeros(N_BASIS))   # ~0.376, the imitation-only start
