"""The layout of a policy on ``/dmp/weights`` and of the expected perception on
``/dmp/expected_perception`` (std_msgs/Float64MultiArray), both ends of the topics (no rclpy).

``/dmp/weights``, one row per joint, row-major, ``data_offset`` 0:

==========================  =====================================================================
layout.dim labels (sizes)   data
==========================  =====================================================================
``joints`` (n_joints),      a plain DMP: joint j's ``n_basis`` weights (the layout of every bag
``basis`` (n_basis)         recorded before the coupling existed; read as gains 0)
``joints`` (n_joints),      a perceptually coupled DMP (:mod:`ballcup_ros.task.coupled`): joint j's
``weights_gains``           ``n_basis`` weights, then its coupling gains ``K[j]`` (``n_features``
(n_basis + n_features *     x ``n_gain_basis``, feature after feature), ``n_features`` = 6 (ball
n_gain_basis)               minus rim centre, m, and its rate, m/s)
==========================  =====================================================================

``/dmp/expected_perception``: dims ``ticks`` (the movement's control ticks) x ``features`` (6):
the perceived features expected at each tick (:func:`ballcup_ros.task.coupled.expected_perception`).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ballcup_ros.task.coupled import policy_rows

__all__ = ["PLAIN_LABELS", "COUPLED_LABELS", "EXPECTED_LABELS", "policy_rows", "policy_layout",
           "parse_policy", "parse_expected", "expected_layout"]

PLAIN_LABELS = ("joints", "basis")
COUPLED_LABELS = ("joints", "weights_gains")
EXPECTED_LABELS = ("ticks", "features")


def policy_layout(n_joints: int, width: int, coupled: bool) -> list[tuple[str, int, int]]:
    """``(label, size, stride)`` of the two dims of a policy message with rows of ``width``."""
    labels = COUPLED_LABELS if coupled else PLAIN_LABELS
    return [(labels[0], n_joints, n_joints * width), (labels[1], width, width)]


def expected_layout(n_ticks: int, n_features: int) -> list[tuple[str, int, int]]:
    """``(label, size, stride)`` of the two dims of an expected-perception message."""
    return [(EXPECTED_LABELS[0], n_ticks, n_ticks * n_features), (EXPECTED_LABELS[1], n_features, n_features)]


def _dims(msg):
    dims = msg.layout.dim
    return [d.label for d in dims], [int(d.size) for d in dims]


def _data(msg, n: int, what: str) -> np.ndarray:
    data = np.asarray(msg.data, dtype=float)
    if data.size != n or msg.layout.data_offset != 0:
        raise ValueError(f"{what}: expected {n} values at offset 0, got {data.size} at offset "
                         f"{msg.layout.data_offset}")
    if not math.isfinite(data.sum()):
        raise ValueError(f"{what}: non-finite values")
    return data


def parse_policy(msg, n_joints: int, n_basis: int, n_features: int = 6) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """A ``/dmp/weights`` message -> weights (n_joints, n_basis) and gains (n_joints,
    n_features, n_gain_basis), or None for a plain DMP's message; ValueError naming the fault."""
    labels, sizes = _dims(msg)
    if labels == list(PLAIN_LABELS):
        if sizes != [n_joints, n_basis]:
            raise ValueError(f"layout must be dims joints={n_joints} x basis={n_basis}, "
                             f"got {list(zip(labels, sizes))}")
        return _data(msg, n_joints * n_basis, "weights").reshape(n_joints, n_basis), None
    if labels == list(COUPLED_LABELS):
        width = sizes[1]
        n_gains = width - n_basis
        if sizes[0] != n_joints or n_gains < n_features or n_gains % n_features:
            raise ValueError(f"layout must be dims joints={n_joints} x weights_gains={n_basis} + "
                             f"{n_features} x n_gain_basis, got {list(zip(labels, sizes))}")
        rows = _data(msg, n_joints * width, "weights and gains").reshape(n_joints, width)
        return (rows[:, :n_basis].copy(),
                rows[:, n_basis:].reshape(n_joints, n_features, n_gains // n_features).copy())
    raise ValueError(f"layout labels must be {list(PLAIN_LABELS)} (weights) or {list(COUPLED_LABELS)} "
                     f"(weights and coupling gains), got {labels}")


def parse_expected(msg, n_features: int = 6) -> np.ndarray:
    """A ``/dmp/expected_perception`` message -> (n_ticks, n_features); ValueError naming the fault."""
    labels, sizes = _dims(msg)
    if labels != list(EXPECTED_LABELS) or len(sizes) != 2 or sizes[1] != n_features or sizes[0] < 1:
        raise ValueError(f"layout must be dims ticks x features={n_features}, got {list(zip(labels, sizes))}")
    return _data(msg, sizes[0] * n_features, "expected perception").reshape(sizes[0], n_features)
