"""ament_python package setup: console scripts to lib/ballcup_ros, data to share/ballcup_ros."""
import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "ballcup_ros"
HERE = Path(__file__).resolve().parent

# the one list of executables (also read by `python -m ballcup_ros`)
_ns: dict = {}
exec((HERE / PACKAGE / "ros" / "executables.py").read_text(encoding="utf-8"), _ns)
EXECUTABLES = _ns["EXECUTABLES"]


def _console_scripts() -> list[str]:
    """The executables' scripts. Built the ROS way (colcon, or ``setup.py install|develop``),
    they go to ``lib/ballcup_ros/`` under their ``ros2 run ballcup_ros <name>`` names (setup.cfg),
    off the user's PATH. Installed by pip into an environment whose ``bin/`` is on PATH, generic
    names (``sim``, ``demo``, ``fit``, ``replay``) would shadow other tools: there they are
    ``ballcup_ros-<name>`` (and ``python -m ballcup_ros <name>`` runs the same function)."""
    ros_build = any(cmd in sys.argv[1:] for cmd in ("install", "develop"))
    prefix = "" if ros_build else f"{PACKAGE}-"
    return [f"{prefix}{name} = {target}" for name, target in EXECUTABLES.items()]


def _files(pattern):
    return sorted(p for p in glob(pattern) if Path(p).is_file())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    # config/, urdf/ and data/ are symlinked into the package so that importlib.resources
    # finds them wherever the package is installed
    package_data={PACKAGE: ["config/*", "urdf/*", "data/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", _files("config/*")),
        (f"share/{PACKAGE}/urdf", _files("urdf/*")),
        (f"share/{PACKAGE}/data", _files("data/*")),
        (f"share/{PACKAGE}/launch", _files("launch/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="ballcup_ros maintainers",
    maintainer_email="maintainers@ballcup-ros.org",
    description="Ball-in-a-cup learning (DMP + PoWER) on ROS 2 Jazzy with MuJoCo and Pinocchio",
    license="Apache-2.0",
    entry_points={"console_scripts": _console_scripts()},
)
