"""``fit`` - imitation: fit the initial DMP from a demonstration bag (no ROS graph needed).

Reads
  <bag>            bag (its folder or .mcap file) with /joint_states (sensor_msgs/JointState), e.g. from ``teach_in``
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

import math
import sys
from typing import Any, Sequence

import yaml

from ballcup_ros.common.params import ParameterError
from ballcup_ros.imitation.fitting import (
    DEFAULTS, Demonstration, DemonstrationError, fit_bag, read_demonstration, trim)
from ballcup_ros.motion.dmp import METHODS
from ballcup_ros.ros.nodes._ros import _wants_help

__all__ = ["DemonstrationError", "Demonstration", "read_demonstration", "trim", "fit_bag",
           "parse_arguments", "main", "DEFAULTS"]


# ----------------------------------------------------------------------------- command line

def parse_arguments(argv: Sequence[str]) -> dict:
    """``--ros-args -p name:=value ...`` and/or ``--name value`` / ``--name=value``.

    Values are YAML (as ROS parses them): ``n_basis:=31`` is an int, ``n_basis:=auto`` a
    string, ``candidates:=[11, 21, 31]`` a list. Remappings (``-r``) and ``--log-level``
    are accepted and ignored. Raises ParameterError on anything else.
    """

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
    if out["method"] not in METHODS:
        raise ParameterError("method", out["method"], "one of " + ", ".join(METHODS))
    return out


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if _wants_help(argv):
        print(__doc__)
        return 0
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
