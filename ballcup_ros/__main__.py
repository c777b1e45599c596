"""``python -m ballcup_ros <executable> [args] [--ros-args ...]``.

Runs the same function as ``ros2 run ballcup_ros <executable>`` after a colcon build.
"""
from __future__ import annotations

import importlib
import sys

from ballcup_ros.ros.dds import apply_dds_defaults
from ballcup_ros.ros.executables import EXECUTABLES, SUMMARIES


def _usage() -> str:
    width = max(len(n) for n in EXECUTABLES)
    names = "\n".join(f"  {name:<{width}}  {SUMMARIES.get(name, '')}" for name in EXECUTABLES)
    return (f"usage: python -m ballcup_ros <executable> [--ros-args -p name:=value ...]\n"
            f"       (ros2 run ballcup_ros <executable> after a colcon build; <executable> --help for its "
            f"topics and parameters)\nexecutables:\n{names}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    target = EXECUTABLES.get(name)
    if target is None:
        print(f"ballcup_ros: unknown executable {name!r}\n{_usage()}", file=sys.stderr)
        return 2
    if not ({"-h", "--help"} & set(rest[: rest.index("--ros-args")] if "--ros-args" in rest else rest)):
        apply_dds_defaults()        # before anything imports rclpy; children inherit it
    module, func = target.split(":")
    sys.argv = [name, *rest]
    return int(getattr(importlib.import_module(module), func)(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
