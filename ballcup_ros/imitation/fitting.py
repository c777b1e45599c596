"""Imitation from a recorded demonstration: read /joint_states from a bag, trim the rest before
and after the movement, fit the DMP and write it with its provenance (no ROS).

Trimming: joint speeds come from the messages' velocity field (or, where it is missing,
from position differences smoothed over 20 ms); the movement runs from ``margin`` before the
first sample where any joint is faster than ``threshold`` to ``margin`` after the last one
(within the recording). Times are the messages' header stamps.

Bad input - no /joint_states, other joints than the robot's, stamps not increasing,
non-finite positions, no movement - raises :class:`DemonstrationError` naming the problem;
nothing is written (the file is written under a temporary name and renamed when complete).
"""
from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ballcup_ros.io.bag import BagError, BagReader, bag_file
from ballcup_ros.motion.cross_validation import cross_validate_n_basis, imitation_error
from ballcup_ros.motion.dmp import DMP
from ballcup_ros.robot.description import robot_description
from ballcup_ros.sim.config import load_sim_config

__all__ = ["DemonstrationError", "Demonstration", "read_demonstration", "trim", "fit_bag", "DEFAULTS"]

JOINT_STATES = "/joint_states"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
DEFAULTS: dict[str, Any] = {
    "bag": "", "output": "initial_dmp.yaml", "n_basis": 31,
    "candidates": [11, 16, 21, 26, 31, 41, 51, 61, 81, 101],
    "method": "position", "trim_threshold": 0.05, "trim_margin": 0.1,
}


class DemonstrationError(ValueError):
    """A demonstration bag that cannot be imitated; the message names the problem."""
@dataclass
class Demonstration:
    """Joint states read from a bag.

    Attributes
    ----------
    t : ndarray, (n,)
        s since the first message (header stamps).
    q : ndarray, (n, 7)
        rad, in ``joint_names`` order.
    qd : ndarray, (n, 7) or None
        rad/s from the messages' velocity field, None where a message lacks it.
    stamps_ns : ndarray of int64, (n,)
        Header stamps (ns).
    bag_metadata : dict
        The bag's ``"bag"`` metadata record (empty when there is none).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray | None
    stamps_ns: np.ndarray
    bag_metadata: dict = field(default_factory=dict)


def read_demonstration(path, joint_names: Sequence[str] | None = None) -> Demonstration:
    """Read ``/joint_states`` of a bag, checked.

    Raises
    ------
    DemonstrationError
        The file is missing or not a bag, has no ``/joint_states``, a message has other
        joints than ``joint_names`` (default: the robot description's), a stamp is not later than
        the one before, a position is not finite, or there are fewer than 3 messages.
    """
    if joint_names is None:
        joint_names = robot_description().joint_names
    joint_names = list(joint_names)
    path = Path(path)
    if not path.exists():
        raise DemonstrationError(f"{path}: no such file or folder")
    try:
        reader = BagReader(path)            # the .mcap file or its bag folder
        reader.require_topics({JOINT_STATES: JOINT_STATE_TYPE})
    except BagError as exc:
        raise DemonstrationError(f"{path}: {exc}") from None
    stamps, qs, qds = [], [], []
    have_velocity = True
    index = None
    last_names = None
    try:
        for i, (_topic, _type, _log, msg) in enumerate(reader.messages([JOINT_STATES])):
            names = list(msg.name)
            if names != last_names:
                missing = [n for n in joint_names if n not in names]
                extra = [n for n in names if n not in joint_names]
                if missing or extra or len(names) != len(joint_names):
                    raise DemonstrationError(
                        f"{path}: /joint_states message {i} has the joints {names}, but the robot's "
                        f"are {joint_names} (the robot description's)"
                        + (f"; missing {missing}" if missing else "")
                        + (f"; unexpected {extra}" if extra else ""))
                index = np.array([names.index(n) for n in joint_names])
                last_names = names
            pos = np.asarray(msg.position, dtype=float)
            if pos.shape != (len(names),):
                raise DemonstrationError(f"{path}: /joint_states message {i} has {len(names)} names "
                                         f"but {pos.size} positions")
            if not np.all(np.isfinite(pos)):
                bad = [names[k] for k in np.nonzero(~np.isfinite(pos))[0]]
                raise DemonstrationError(f"{path}: /joint_states message {i} has non-finite positions "
                                         f"({', '.join(f'{n} = {pos[names.index(n)]}' for n in bad)})")
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            if stamps and stamp <= stamps[-1]:
                raise DemonstrationError(
                    f"{path}: time goes backwards in /joint_states: message {i} is stamped "
                    f"{stamp * 1e-9:.6f} s, not after message {i - 1} at {stamps[-1] * 1e-9:.6f} s")
            vel = np.asarray(msg.velocity, dtype=float)
            if vel.shape == (len(names),) and np.all(np.isfinite(vel)):
                qds.append(vel[index])
            else:
                have_velocity = False
            stamps.append(stamp)
            qs.append(pos[index])
    except BagError as exc:
        raise DemonstrationError(f"{path}: {exc}") from None
    if len(stamps) < 3:
        raise DemonstrationError(f"{path}: /joint_states has {len(stamps)} messages, at least 3 are needed")
    meta = reader.metadata("bag")
    stamps_ns = np.array(stamps, dtype=np.int64)
    return Demonstration(t=(stamps_ns - stamps_ns[0]) * 1e-9, q=np.array(qs),
                         qd=np.array(qds) if have_velocity else None, stamps_ns=stamps_ns,
                         bag_metadata=dict(meta[0][1]) if meta else {})


def _speed(demo: Demonstration) -> tuple[np.ndarray, str]:
    if demo.qd is not None:
        return np.abs(demo.qd).max(axis=1), "velocity field"
    qd = np.gradient(demo.q, demo.t, axis=0)
    dt = float(np.median(np.diff(demo.t)))
    k = max(1, int(round(0.02 / dt)))
    kernel = np.ones(k) / k
    qd = np.stack([np.convolve(qd[:, j], kernel, mode="same") for j in range(qd.shape[1])], axis=1)
    return np.abs(qd).max(axis=1), "position differences (20 ms average)"


def trim(demo: Demonstration, threshold: float = 0.05, margin: float = 0.1) -> tuple[slice, dict]:
    """The movement's samples: from ``margin`` s before the first sample where a joint is
    faster than ``threshold`` rad/s to ``margin`` s after the last one.

    Returns
    -------
    sl : slice
        Into the demonstration's samples.
    info : dict
        What was cut (threshold, margin, speed source, times, sample counts).

    Raises
    ------
    DemonstrationError
        No joint ever exceeds the threshold.
    """
    speed, source = _speed(demo)
    moving = np.nonzero(speed > threshold)[0]
    if moving.size == 0:
        raise DemonstrationError(f"no movement: no joint is ever faster than {threshold} rad/s "
                                 f"(peak {speed.max():.4f} rad/s)")
    t = demo.t
    t_on, t_off = t[moving[0]] - margin, t[moving[-1]] + margin
    i0 = int(np.searchsorted(t, t_on, side="left"))
    i1 = int(np.searchsorted(t, t_off, side="right"))
    sl = slice(i0, i1)
    info = {"threshold": float(threshold), "margin": float(margin), "speed_source": source,
            "first_moving_s": float(t[moving[0]]), "last_moving_s": float(t[moving[-1]]),
            "start_s": float(t[i0]), "end_s": float(t[i1 - 1]),
            "start_stamp_ns": int(demo.stamps_ns[i0]), "end_stamp_ns": int(demo.stamps_ns[i1 - 1]),
            "samples": int(i1 - i0), "samples_in_bag": int(len(t))}
    return sl, info


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def fit_bag(bag, output=None, *, n_basis: int | str = 31, candidates: Sequence[int] | None = None,
            method: str = "position", trim_threshold: float = 0.05, trim_margin: float = 0.1,
            command: str | None = None):
    """Fit a DMP to a demonstration bag; with ``output`` write it (atomically).

    Returns
    -------
    dmp : ballcup_ros.motion.dmp.DMP
        With ``metadata`` describing the fit.
    report : dict
        The same facts plus the arrays ``t``, ``q`` of the trimmed demonstration.
    """
    joint_names = robot_description().joint_names
    bag = Path(bag)
    demo = read_demonstration(bag, joint_names)
    sl, trim_info = trim(demo, trim_threshold, trim_margin)
    t, q = demo.t[sl], demo.q[sl]
    dt = float(load_sim_config()["control_period"])
    cv = None
    if isinstance(n_basis, str):
        if n_basis != "auto":
            raise DemonstrationError(f"n_basis must be an integer >= 2 or 'auto', got {n_basis!r}")
        cands = list(candidates or DEFAULTS["candidates"])
        t0 = time.perf_counter()
        best, errors = cross_validate_n_basis(t, q, cands, method=method, dt=dt)
        cv = {"candidates": cands, "held_out_rms": {str(k): float(v) for k, v in errors.items()},
              "choice": int(best), "folds": 5, "scheme": "blocks",
              "seconds": time.perf_counter() - t0}
        n_basis = best
    t0 = time.perf_counter()
    dmp = DMP(n_joints=q.shape[1], n_basis=int(n_basis), duration=float(t[-1] - t[0]), dt=dt)
    dmp.fit(t, q, method=method)
    fit_seconds = time.perf_counter() - t0
    err = imitation_error(dmp, t, q)
    meta = {
        "created_by": "ballcup_ros fit",
        "command": command or "",
        "source_bag": str(bag),
        "source_bag_resolved": str(bag.resolve()),
        "source_bag_name": bag.name,
        "source_bag_sha256": _sha256(bag_file(bag)),     # of the .mcap file
        "source_bag_metadata": demo.bag_metadata,
        "joint_names": list(joint_names),
        "n_basis": int(n_basis),
        "n_basis_choice": "cross-validation" if cv else "fixed",
        "cross_validation": cv,
        "method": method,
        "trimming": trim_info,
        "fit_error": {"rms": [float(v) for v in err["rms"]], "rms_all": err["rms_all"],
                      "max_abs": err["max_abs"],
                      "start_error": [float(v) for v in err["start_error"]],
                      "goal_error": [float(v) for v in err["goal_error"]]},
        "fit_seconds": fit_seconds,
    }
    dmp.metadata = meta
    if output is not None:
        output = Path(output)
        tmp = output.with_name(f".{output.stem}.partial-{os.getpid()}{output.suffix}")
        try:
            dmp.save(tmp)
            os.replace(tmp, output)
        finally:
            if tmp.exists():
                tmp.unlink()
    report = dict(meta, t=t, q=q)
    return dmp, report
