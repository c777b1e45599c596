"""How well a DMP imitates a demonstration, and the basis count chosen by cross-validation of the
held-out position error (contiguous blocks by default)."""
from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

from ballcup_ros.motion.checks import _as_float_array, _check_count, _check_finite, _check_shape, _check_time
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.motion.fitting import _check_method, _derivatives

__all__ = ["imitation_error", "cross_validate_n_basis"]


def imitation_error(dmp: DMP, t: Any, q: Any) -> dict:
    """How well ``dmp`` reproduces a demonstration.

    Parameters
    ----------
    dmp : DMP
    t : array_like, (n_samples,)
        Demonstration times in s (strictly increasing; the movement starts at ``t[0]``).
    q : array_like, (n_samples, n_joints)
        Demonstrated positions in rad.

    Returns
    -------
    dict
        ``rms`` (n_joints,) per-joint RMS position error in rad, ``rms_all`` RMS over all
        joints and samples, ``max_abs`` largest absolute error, ``start_error`` and
        ``goal_error`` (n_joints,) = rollout - demonstration at the first / last sample.
    """
    t = _check_time(t, min_samples=1)
    q = _check_shape(q, (t.shape[0], dmp.n_joints), "q",
                     f"(n_samples, n_joints) = {(t.shape[0], dmp.n_joints)}")
    err = dmp.position_at(t - t[0]) - q
    return {"rms": np.sqrt(np.mean(err ** 2, axis=0)), "rms_all": float(np.sqrt(np.mean(err ** 2))),
            "max_abs": float(np.abs(err).max()), "start_error": err[0], "goal_error": err[-1]}


def _fold_masks(n: int, folds: int, scheme: str, block: int | None) -> list[np.ndarray]:
    inner = np.arange(1, n - 1)                       # first and last sample always train
    if scheme == "interleaved":
        labels = inner % folds
    elif scheme == "blocks":
        size = block if block is not None else max(1, (n - 2) // (10 * folds))
        labels = (inner // size) % folds
    else:
        raise ValueError(f"scheme must be 'blocks' or 'interleaved', got {scheme!r}")
    masks = []
    for f in range(folds):
        held = np.zeros(n, dtype=bool)
        held[inner[labels == f]] = True
        masks.append(held)
    return masks


def cross_validate_n_basis(t: Any, q: Any, candidates: Iterable[int], folds: int = 5, *,
                           method: str | None = None, scheme: str = "blocks",
                           block: int | None = None, dt: float = 0.002,
                           regularization: float | None = None,
                           tolerance: float = 0.0) -> tuple[int, dict]:
    """Pick the basis count with the lowest held-out position error.

    Velocities and accelerations (needed by "lstsq"/"lwr" only) are estimated once from
    the whole demonstration. Then,
    for every candidate count and every fold, a DMP is fitted on the training samples only
    and rolled out from the start; its positions at the held-out samples are compared with
    the demonstration. The first and last samples (start, goal) are never held out.

    Parameters
    ----------
    t : array_like, (n_samples,)
        Demonstration times in s, strictly increasing.
    q : array_like, (n_samples, n_joints)
        Demonstrated positions in rad.
    candidates : iterable of int
        Basis counts to try (each >= 2).
    folds : int, default 5
        Number of folds (>= 2).
    method : {"position", "lstsq", "lwr"}, optional
        Imitation method (default ``DEFAULT_METHOD``).
    scheme : {"blocks", "interleaved"}, default "blocks"
        ``"blocks"``: the time axis is cut into contiguous blocks of ``block`` samples
        (default ``(n_samples - 2) // (10 * folds)``, i.e. 10 blocks per fold) dealt to
        the folds in turn, so each fold leaves gaps the basis functions must bridge - too
        many, too narrow basis functions then fail where they saw no data.
        ``"interleaved"``: sample i goes to fold ``i mod folds`` (tests interpolation
        between neighbouring samples only; prefers the largest counts on smooth data).
    block : int, optional
        Block length in samples for ``"blocks"``.
    dt : float, default 0.002
        Rollout step of the fitted DMPs, s.
    regularization : float, optional
        Passed to :meth:`DMP.fit`.
    tolerance : float, default 0.0
        Parsimony: return the smallest candidate whose error is within
        ``(1 + tolerance)`` times the lowest one. 0 = the lowest error itself (ties go to
        the smaller count).

    Returns
    -------
    best : int
        Candidate with the lowest held-out RMS error (see ``tolerance``).
    errors : dict
        ``{n_basis: held-out RMS error in rad}`` (over all folds, samples and joints),
        in the order of ``candidates``.
    """
    method = _check_method(method)
    t = _check_time(t)
    q = _as_float_array(q, "q")
    if q.ndim != 2 or q.shape[0] != t.shape[0]:
        raise ValueError(f"q must have shape (n_samples, n_joints) with n_samples = {t.shape[0]}, "
                         f"got {q.shape}")
    _check_finite(q, "q")
    candidates = [_check_count(c, "candidates[i]", 2) for c in candidates]
    if not candidates:
        raise ValueError("candidates must contain at least one basis count, got none")
    folds = _check_count(folds, "folds", 2)
    if block is not None:
        block = _check_count(block, "block", 1)
    n, nj = q.shape
    if n < folds + 2 + 3:
        raise ValueError(f"t must have at least {folds + 5} samples for {folds} folds, got {n}")
    if method == "position":
        qd = qdd = np.zeros_like(q)              # not used by "position"
    else:
        qd = _derivatives(t, q)
        qdd = _derivatives(t, qd)
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) \
            or not math.isfinite(tolerance) or tolerance < 0:
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
    masks = _fold_masks(n, folds, scheme, block)
    rel = t - t[0]
    errors: dict = {}
    for nb in candidates:
        sq, count = 0.0, 0
        for held in masks:
            train = ~held
            dmp = DMP(n_joints=nj, n_basis=nb, duration=float(rel[-1]), dt=dt)
            dmp.fit(t[train], q[train], qd[train], qdd[train], method=method,
                    regularization=regularization)
            err = dmp.position_at(rel[held]) - q[held]
            sq += float(np.sum(err ** 2))
            count += err.size
        errors[nb] = math.sqrt(sq / count)
    lowest = min(errors.values())
    best = min(nb for nb, e in errors.items() if e <= lowest * (1.0 + tolerance))
    return best, errors
