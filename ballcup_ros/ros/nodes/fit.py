"""``fit`` - imitation: fit the initial DMP from a demonstration bag (no ROS graph needed).

Reads
  <bag>            MCAP bag with /joint_states (sensor_msgs/JointState), e.g. from ``teach_in``
                   or ``make_demo``; other topics are ignored
Writes
  <output>         DMP file (YAML for .yaml/.yml, JSON otherwise) that the ``dmp`` node and the
                   learners load: weights, start, goal, duration, n_basis, and metadata (source
                   bag and its sha256, the bag's "bag" record, fit error, trimming, cross-validation)
Parameters (``--ros-args -p name:=value`` or ``--name value``)
  bag              str    the demonstration bag (required)
  output           str    DMP file to write (default ``initial_dmp.yaml``)
  n_basis          int or ``auto``  basis functions per joint (default 31, the seed's count);
                   ``auto`` picks it by cross-validation (``ballcup_ros.motion.dmp.cross_validate_n_basis``,
                   5 folds of contiguous blocks) among ``candidates``
  candidates       int[]  counts tried by ``auto`` (default 11, 16, 21, 26, 31, 41, 51, 61, 81, 101)
  method           str    imitation method of ``ballcup_ros.motion.dmp`` (default ``position``)
  trim_threshold   float  rad/s: the movement is where some joint is faster than this (default 0.05)
  trim_margin      float  s of rest kept before the first and after the last such sample (0.1)

Trimming: joint speeds come from the messages' velocity field (or, where it is missing,
from position differences smoothed over 20 ms); the movement runs from ``trim_margin``
before the first sample where any joint is faster than ``trim_threshold`` to
``trim_margin`` after the last one (within the recording). Times are the messages'
header stamps. The joints are matched by name with ``joint_names`` of config/sim.yaml.

Bad input - no /joint_states, other joints than the robot's, stamps not increasing,
non-finite positions, no movement - is reported naming the problem, exits with status 2
and writes nothing (the file is written under a temporary name and renamed when complete).

usage: ros2 run ballcup_ros fit --ros-args -p bag:=demo.mcap [-p n_basis:=auto] [-p output:=dmp.yaml]
       python -m ballcup_ros fit --bag demo.mcap --n-basis auto --output dmp.yaml
"""
from __future__ import annotations

import hashlib
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["DemonstrationError", "Demonstration", "read_demonstration", "trim", "fit_bag",
           "parse_arguments", "main", "DEFAULTS"]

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
        joints than ``joint_names`` (default: config/sim.yaml), a stamp is not later than
        the one before, a position is not finite, or there are fewer than 3 messages.
    """
    from ballcup_ros.io.bag import BagError, BagReader
    if joint_names is None:
        from ballcup_ros.sim.config import load_sim_config
        joint_names = load_sim_config()["joint_names"]
    joint_names = list(joint_names)
    path = Path(path)
    if not path.is_file():
        raise DemonstrationError(f"{path}: no such file")
    try:
        reader = BagReader(path)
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
                        f"are {joint_names} (config/sim.yaml joint_names)"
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
    from ballcup_ros.motion.dmp import DMP, cross_validate_n_basis, imitation_error
    from ballcup_ros.sim.config import load_sim_config
    cfg = load_sim_config()
    bag = Path(bag)
    demo = read_demonstration(bag, cfg["joint_names"])
    sl, trim_info = trim(demo, trim_threshold, trim_margin)
    t, q = demo.t[sl], demo.q[sl]
    dt = float(cfg["control_period"])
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
        "source_bag_sha256": _sha256(bag),
        "source_bag_metadata": demo.bag_metadata,
        "joint_names": list(cfg["joint_names"]),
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


# ----------------------------------------------------------------------------- command line

def parse_arguments(argv: Sequence[str]) -> dict:
    """``--ros-args -p name:=value ...`` and/or ``--name value`` / ``--name=value``.

    Values are YAML (as ROS parses them): ``n_basis:=31`` is an int, ``n_basis:=auto`` a
    string, ``candidates:=[11, 21, 31]`` a list. Remappings (``-r``) and ``--log-level``
    are accepted and ignored. Raises ParameterError on anything else.
    """
    import yaml

    from ballcup_ros.common.params import ParameterError
    values: dict[str, Any] = {}
    args = list(argv)
    i, in_ros = 0, False
    known = set(DEFAULTS)

    def put(name: str, raw: str):
        name = name.replace("-", "_")
        if name not in known:
            raise ParameterError(name, raw, "a parameter of fit: " + ", ".join(sorted(known)))
        try:
            values[name] = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError:
            values[name] = raw
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in ("-p", "--param"):
            if i + 1 >= len(args) or ":=" not in args[i + 1]:
                raise ParameterError(a, args[i + 1] if i + 1 < len(args) else "", "name:=value")
            name, raw = args[i + 1].split(":=", 1)
            put(name, raw)
            i += 1
        elif in_ros and a in ("-r", "--remap", "--log-level"):
            i += 1
        elif a.startswith("--") and not in_ros:
            if "=" in a:
                name, raw = a[2:].split("=", 1)
            else:
                if i + 1 >= len(args):
                    raise ParameterError(a[2:], "", "a value after " + a)
                name, raw = a[2:], args[i + 1]
                i += 1
            put(name, raw)
        else:
            raise ParameterError("argument", a, "--ros-args -p name:=value or --name value")
        i += 1
    out = dict(DEFAULTS, **values)
    if not out["bag"] or not isinstance(out["bag"], str):
        raise ParameterError("bag", out["bag"], "the path of a demonstration bag (-p bag:=FILE)")
    if not isinstance(out["output"], str) or not out["output"]:
        raise ParameterError("output", out["output"], "a file path")
    nb = out["n_basis"]
    if not (nb == "auto" or (isinstance(nb, int) and not isinstance(nb, bool) and nb >= 2)):
        raise ParameterError("n_basis", nb, "an integer >= 2 or 'auto'")
    cands = out["candidates"]
    if not (isinstance(cands, list) and cands and all(isinstance(c, int) and c >= 2 for c in cands)):
        raise ParameterError("candidates", cands, "a list of integers >= 2")
    for name in ("trim_threshold", "trim_margin"):
        v = out[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ParameterError(name, v, "a number >= 0")
        out[name] = float(v)
    from ballcup_ros.motion.dmp import METHODS
    if out["method"] not in METHODS:
        raise ParameterError("method", out["method"], "one of " + ", ".join(METHODS))
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from ballcup_ros.ros.nodes._ros import _wants_help
    if _wants_help(argv):
        print(__doc__)
        return 0
    from ballcup_ros.common.params import ParameterError
    try:
        p = parse_arguments(argv)
    except ParameterError as exc:
        print(f"[fit] error: {exc}", file=sys.stderr)
        return 2
    command = "ros2 run ballcup_ros fit " + " ".join(argv)
    try:
        dmp, rep = fit_bag(p["bag"], p["output"], n_basis=p["n_basis"], candidates=p["candidates"],
                           method=p["method"], trim_threshold=p["trim_threshold"],
                           trim_margin=p["trim_margin"], command=command)
    except DemonstrationError as exc:
        print(f"[fit] error: {exc}; nothing written", file=sys.stderr)
        return 2
    except ValueError as exc:       # the DMP refused the data (it names the problem)
        print(f"[fit] error: {exc}; nothing written", file=sys.stderr)
        return 2
    tr, fe = rep["trimming"], rep["fit_error"]
    if rep["cross_validation"]:
        cv = rep["cross_validation"]
        table = ", ".join(f"{k}: {v:.2e}" for k, v in cv["held_out_rms"].items())
        print(f"[fit] cross-validation ({cv['folds']} folds, held-out RMS rad): {table} -> n_basis = {cv['choice']}")
    print(f"[fit] {p['bag']}: movement {tr['start_s']:.3f}..{tr['end_s']:.3f} s of "
          f"{tr['samples_in_bag']} samples ({tr['samples']} kept, speed > {tr['threshold']} rad/s "
          f"+- {tr['margin']} s)")
    print(f"[fit] {dmp.n_joints} x {dmp.n_basis} weights ({rep['method']}), duration {dmp.duration:.3f} s, "
          f"fit {rep['fit_seconds'] * 1e3:.1f} ms: RMS {fe['rms_all']:.5f} rad (worst joint "
          f"{max(fe['rms']):.5f}), max {fe['max_abs']:.5f} rad")
    print(f"[fit] wrote {p['output']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
