"""ament_python package setup: console scripts to lib/ballcup_ros, data to share/ballcup_ros."""
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "ballcup_ros"
HERE = Path(__file__).resolve().parent

# the one list of executables (also read by `python -m ballcup_ros`)
_ns: dict = {}
exec((HERE / PACKAGE / "ros" / "executables.py").read_text(encoding="utf-8"), _ns)
EXECUTABLES = _ns["EXECUTABLES"]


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
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
