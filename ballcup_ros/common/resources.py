"""Where the package's data lives: found through importlib.resources, so it works from a
source checkout, a pip install, a colcon install and ``python -m ballcup_ros`` alike
(no AMENT_PREFIX_PATH needed)."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["package_dir", "config_path", "urdf_path", "data_path"]


def package_dir() -> Path:
    """Directory of the installed ``ballcup_ros`` package."""
    return Path(str(resources.files("ballcup_ros")))


def _existing(path: Path, what: str) -> Path:
    if not path.exists():
        raise FileNotFoundError(f"{what} not found at {path}: the package data is missing "
                                "(re-install the package)")
    return path


def config_path(name: str) -> Path:
    """Path of a shipped file in ``config/`` (e.g. ``"sim.yaml"``)."""
    return _existing(package_dir() / "config" / name, f"config file {name!r}")


def urdf_path(name: str = "wam7.urdf") -> Path:
    """Path of the shipped robot description."""
    return _existing(package_dir() / "urdf" / name, f"robot description {name!r}")


def data_path(name: str) -> Path:
    """Path of a shipped data file in ``data/`` (demonstrations, fitted DMPs)."""
    return _existing(package_dir() / "data" / name, f"data file {name!r}")
