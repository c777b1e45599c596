"""Input checks of the motion layer: arrays of numbers, shapes, finite values, time axes; each
raises ValueError naming the argument, what it got and what is expected."""
from __future__ import annotations

import math
from typing import Any

import numpy as np


def _as_float_array(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers, got {type(value).__name__}") from exc
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = tuple(int(i) for i in bad) if arr.ndim else ()
        raise ValueError(f"{name} must be finite, got {arr[tuple(bad)] if arr.ndim else arr} "
                         f"at index {where}")


def _check_shape(value: Any, shape: tuple, name: str, expected: str | None = None) -> np.ndarray:
    arr = _as_float_array(value, name)
    if arr.shape != tuple(shape):
        exp = expected or str(tuple(shape))
        raise ValueError(f"{name} must have shape {exp}, got {arr.shape}")
    _check_finite(arr, name)
    return arr


def _check_time(t: Any, name: str = "t", min_samples: int = 3) -> np.ndarray:
    arr = _as_float_array(t, name)
    if arr.ndim != 1:
        raise ValueError(f"{name} must have shape (n_samples,), got {arr.shape}")
    if arr.shape[0] < min_samples:
        raise ValueError(f"{name} must have at least {min_samples} samples, got {arr.shape[0]}")
    _check_finite(arr, name)
    step = np.diff(arr)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0))
        raise ValueError(f"{name} must be strictly increasing, but {name}[{i + 1}] = {arr[i + 1]!r} "
                         f"<= {name}[{i}] = {arr[i]!r}")
    return arr


def _check_positive(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a positive number, got {value!r}") from exc
    if isinstance(value, bool) or not math.isfinite(out) or out <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return out


def _check_count(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _readonly(arr: np.ndarray) -> np.ndarray:
    view = arr.view()
    view.flags.writeable = False
    return view
