"""The transformation system's exact responses on the control grid: the free attractor and the
response to a unit weight of every basis function (first-order hold of the forcing), cached per
(duration, dt, n_basis). A rollout and the position least-squares imitation are products of these."""
from __future__ import annotations

import math
import threading
from collections import OrderedDict

import numpy as np

from ballcup_ros.motion.basis import _centres_widths, _features
from ballcup_ros.motion.canonical import ALPHA_X, ALPHA_Z, BETA_Z, TAU_PER_DURATION
from ballcup_ros.motion.checks import _readonly


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix (scaling and squaring, Taylor degree 20)."""
    norm = float(np.abs(m).sum(axis=1).max())
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0 else 0
    a = m / 2.0 ** s
    out = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for k in range(1, 21):
        term = term @ a / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


_RESPONSE_CACHE: "OrderedDict[tuple, dict]" = OrderedDict()
_RESPONSE_CACHE_SIZE = 16
_RESPONSE_LOCK = threading.Lock()


def _responses(duration: float, dt: float, n_basis: int, n_steps: int) -> dict:
    """Responses of the transformation system on the grid ``k dt``, k = 0..n_steps.

    Returns read-only arrays: ``t`` (n,), the free response factors ``p, pv, pa`` (n,)
    (position, velocity, acceleration of ``y - g`` per unit ``start - g``) and the
    responses ``Ry, Rv, Ra`` (n, n_basis) to a unit weight of each basis function, from
    rest. ``n = n_steps + 1``. Cached (LRU) because it depends on the timing only; a
    request shorter than a cached horizon gets prefix views (sample k does not depend on
    the horizon, bit for bit).
    """
    key = (float(duration), float(dt), int(n_basis))
    with _RESPONSE_LOCK:
        hit = _RESPONSE_CACHE.get(key)
        if hit is not None and hit["t"].shape[0] > n_steps:
            _RESPONSE_CACHE.move_to_end(key)
            return {k: v[:n_steps + 1] for k, v in hit.items()}
    tau = TAU_PER_DURATION / duration
    a, b = tau * ALPHA_Z, tau * tau * ALPHA_Z * BETA_Z      # ydd = -a yd - b (y - g) + tau^2 f
    w = 0.5 * a                                             # double root -w, w^2 = b
    n = n_steps + 1
    t = np.arange(n) * dt
    ex = np.exp(-w * t)
    p = (1.0 + w * t) * ex                                   # exp(A t) [1, 0]^T, first row
    pv = -(w * w) * t * ex
    pa = -a * pv - b * p
    c, d = _centres_widths(n_basis)
    x = np.exp(-ALPHA_X * tau * t)
    u = (tau * tau) * _features(x, c, d)                     # input tau^2 f per unit weight
    n_move = int(round(duration / dt))
    u[n_move + 1:] = 0.0                                     # forcing off after the duration
    # exact first-order-hold discretisation of [e, ed]' = A [e, ed] + [0, 1] u
    aug = np.zeros((4, 4))
    aug[0, 1], aug[1, 0], aug[1, 1], aug[1, 2], aug[2, 3] = 1.0, -b, -a, 1.0, 1.0 / dt
    g = _expm(aug * dt)
    g0, g1 = g[:2, 2], g[:2, 3]
    du = u[1:] - u[:-1]
    ry = np.zeros((n, n_basis))
    rv = np.zeros((n, n_basis))
    ry[1:] = g0[0] * u[:-1] + g1[0] * du
    rv[1:] = g0[1] * u[:-1] + g1[1] * du
    ry[n_move + 1:] = 0.0                                    # no input after sample n_move:
    rv[n_move + 1:] = 0.0                                    # the free attractor from the state at T
    # inclusive scan s_k = sum_j Phi^(k-j) r_j by doubling (Hillis-Steele), Phi^m closed form;
    # element k sees the same operations whatever n is (prefixes agree bit for bit)
    inc_y, inc_v, tmp = np.empty_like(ry), np.empty_like(ry), np.empty_like(ry)
    m = 1
    while m < n:
        hm = m * dt
        em = math.exp(-w * hm)
        p00, p01 = (1.0 + w * hm) * em, hm * em
        p10, p11 = -(w * w) * hm * em, (1.0 - w * hm) * em
        y_old, v_old = ry[:-m], rv[:-m]
        iy, iv, tm = inc_y[:n - m], inc_v[:n - m], tmp[:n - m]
        np.multiply(y_old, p00, out=iy)
        iy += np.multiply(v_old, p01, out=tm)
        np.multiply(y_old, p10, out=iv)
        iv += np.multiply(v_old, p11, out=tm)
        ry[m:] += iy
        rv[m:] += iv
        m *= 2
    ra = -a * rv - b * ry + u
    out = {"t": t, "p": p, "pv": pv, "pa": pa, "Ry": ry, "Rv": rv, "Ra": ra}
    out = {k: _readonly(v) for k, v in out.items()}
    with _RESPONSE_LOCK:
        old = _RESPONSE_CACHE.get(key)
        if old is None or old["t"].shape[0] < n:
            _RESPONSE_CACHE[key] = out
        _RESPONSE_CACHE.move_to_end(key)
        while len(_RESPONSE_CACHE) > _RESPONSE_CACHE_SIZE:
            _RESPONSE_CACHE.popitem(last=False)
    return out
