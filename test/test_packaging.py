"""Packaging: `python -m ballcup_ros <exe>` and `ros2 run ballcup_ros <exe>` run the same thing.

A colcon build (colcon from PyPI, run by this venv's interpreter) into a temporary folder must
give an ament_python package: every executable at ``lib/ballcup_ros/<exe>``, the ament index
marker, ``share/ballcup_ros/``; found the way ``ros2 run`` finds it (AMENT_PREFIX_PATH, then the
ament index), each executable starts, imports the installed package and finds its data there.
"""
from __future__ import annotations

import configparser
import os
import re
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import ballcup_ros
from ballcup_ros.ros.executables import EXECUTABLES

REPO = Path(__file__).resolve().parents[1]
PKG = "ballcup_ros"
REQUIRED_EXEC_DEPENDS = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "trajectory_msgs",
                         "std_srvs", "rosgraph_msgs")


def _py(*code_lines: str) -> list[str]:
    return [sys.executable, "-c", "\n".join(code_lines)]


# --------------------------------------------------------------------------------------------
# colcon build, once per module
# --------------------------------------------------------------------------------------------
class Install:
    """A colcon install tree and the environment ``. install/setup.sh`` gives."""

    def __init__(self, ws: Path, seconds: float, env: dict[str, str]):
        self.ws = ws
        self.base = ws / "install"
        self.prefix = self.base / PKG              # isolated layout: install/<pkg>
        self.seconds = seconds
        self.env = env


def _sourced_env(setup_sh: Path, base_env: dict[str, str]) -> dict[str, str]:
    """The environment after ``. install/setup.sh`` (what install/setup.bash does, in sh)."""
    out = subprocess.run(["sh", "-c", '. "$1" && env -0', "sh", str(setup_sh)], env=base_env,
                         capture_output=True, timeout=60, check=True).stdout
    pairs = (item.split(b"=", 1) for item in out.split(b"\0") if b"=" in item)
    return {k.decode(): v.decode() for k, v in pairs}


@pytest.fixture(scope="module")
def colcon_env(tmp_path_factory) -> dict[str, str]:
    """Environment for colcon: this venv's interpreter, no user colcon defaults, the ROS
    wheels in the venv as the underlay (like a sourced /opt/ros/jazzy)."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env.pop("PYTEST_CURRENT_TEST", None)
    env.pop("COLCON_PREFIX_PATH", None)
    env["COLCON_HOME"] = str(tmp_path_factory.mktemp("colcon_home"))   # ignore ~/.colcon
    env["AMENT_PREFIX_PATH"] = sys.prefix
    return env


@pytest.fixture(scope="module")
def install(tmp_path_factory, colcon_env) -> Install:
    ws = tmp_path_factory.mktemp("colcon_ws")
    cmd = [sys.executable, "-m", "colcon", "--log-base", str(ws / "log"), "build",
           "--paths", str(REPO), "--build-base", str(ws / "build"),
           "--install-base", str(ws / "install"), "--event-handlers", "console_direct+"]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ws, env=colcon_env, capture_output=True, text=True,
                          timeout=600)
    seconds = time.monotonic() - t0
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout}\n{proc.stderr}"
    assert "Failed to parse ROS package manifest" not in proc.stdout + proc.stderr, proc.stderr
    env = _sourced_env(ws / "install" / "setup.sh", colcon_env)
    return Install(ws, seconds, env)


def ros2_run_lookup(package: str, executable: str, ament_prefix_path: str) -> Path:
    """Find an executable as ``ros2 run`` does: the first prefix on AMENT_PREFIX_PATH whose
    ament index has the package's marker, then ``<prefix>/lib/<package>/<executable>``."""
    for prefix in ament_prefix_path.split(os.pathsep):
        if not prefix:
            continue
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", package)
        if marker.is_file():
            exe = Path(prefix, "lib", package, executable)
            if exe.is_file() and os.access(exe, os.X_OK):
                return exe
            raise LookupError(f"no executable {executable!r} in {exe.parent}")
    raise LookupError(f"package {package!r} not found on AMENT_PREFIX_PATH={ament_prefix_path}")


# --------------------------------------------------------------------------------------------
# the colcon install
# --------------------------------------------------------------------------------------------
@pytest.mark.process
def test_colcon_identifies_an_ament_python_package(colcon_env, spawn):
    """colcon takes a package.xml it cannot parse (e.g. a bad e-mail) for a plain Python one,
    with only a warning: ask colcon's own package identification what it sees."""
    code = ("from colcon_core.package_identification import identify, "
            "get_package_identification_extensions\n"
            f"d = identify(get_package_identification_extensions(), {str(REPO)!r})\n"
            "print(d.type, d.name)\n")
    child = spawn.run([sys.executable, "-c", code], env=colcon_env, timeout=120)
    assert child.returncode == 0, child.output()
    assert child.stdout().split() == ["ros.ament_python", PKG], child.output()
    assert "Failed to parse ROS package manifest" not in child.stderr(), child.output()


@pytest.mark.process
@pytest.mark.slow
@pytest.mark.parametrize("exe", sorted(EXECUTABLES))
def test_executable_installed_to_lib_pkg(install, exe):
    path = install.prefix / "lib" / PKG / exe
    assert path.is_file(), sorted(p.name for p in path.parent.glob("*"))
    assert os.access(path, os.X_OK)


@pytest.mark.process
@pytest.mark.slow
def test_installed_scripts_use_the_venv_interpreter(install):
    """colcon writes the interpreter that ran it into the shebang: it must be this venv's, or
    `ros2 run` would start the scripts without mujoco, pinocchio and the ROS wheels."""
    venv_bin = Path(sys.executable).parent
    assert sys.prefix != sys.base_prefix, "the tests must run from the project's venv"
    for exe in EXECUTABLES:
        first = (install.prefix / "lib" / PKG / exe).read_text().splitlines()[0]
        assert first.startswith("#!"), first
        interp = Path(first[2:].strip().split()[0])
        assert interp.parent == venv_bin and interp.name.startswith("python"), first
        assert os.access(interp, os.X_OK), first


@pytest.mark.process
@pytest.mark.slow
def test_ament_index_and_share(install, figures):
    figures["colcon build of ballcup_ros [s]"] = round(install.seconds, 1)
    share = install.prefix / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / PKG).is_file()
    # the ament_python hook: only a package colcon took for ament_python gets it (a plain
    # Python package would not be put on AMENT_PREFIX_PATH by install/setup.sh)
    assert (share / PKG / "hook" / "ament_prefix_path.dsv").is_file()
    assert (share / PKG / "package.xml").is_file()
    assert (share / PKG / "urdf" / "wam7.urdf").is_file()
    shipped = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    installed = sorted(p.name for p in (share / PKG / "config").glob("*.yaml"))
    assert shipped and installed == shipped
    assert (share / PKG / "config" / "fastdds_loopback.xml").is_file()


@pytest.mark.process
@pytest.mark.slow
def test_console_scripts_are_the_executables_table(install):
    """The installed entry points are ballcup_ros.ros.executables.EXECUTABLES, the table that
    `python -m ballcup_ros` reads: both run the same function."""
    eps = list(install.prefix.glob("lib/python*/site-packages/ballcup_ros-*/entry_points.txt"))
    assert len(eps) == 1, eps
    cp = configparser.ConfigParser(delimiters=("=",))
    cp.optionxform = str
    cp.read(eps[0])
    assert {k: v.replace(" ", "") for k, v in cp["console_scripts"].items()} == EXECUTABLES


@pytest.mark.process
@pytest.mark.slow
def test_setup_sh_puts_install_first_on_the_paths(install):
    env = install.env
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep)[0] == str(install.prefix)
    site = list(install.prefix.glob("lib/python*/site-packages"))
    assert len(site) == 1
    assert env["PYTHONPATH"].split(os.pathsep)[0] == str(site[0])


@pytest.mark.process
@pytest.mark.slow
def test_ros2_run_lookup_agrees_with_ament_index(install, spawn, tmp_path):
    """Our lookup and ament_index_python (what ros2 run uses) find the same prefix."""
    for exe in EXECUTABLES:
        assert ros2_run_lookup(PKG, exe, install.env["AMENT_PREFIX_PATH"]) == \
            install.prefix / "lib" / PKG / exe
    child = spawn.run(_py("from ament_index_python.packages import get_package_prefix",
                          f"print(get_package_prefix({PKG!r}))"), env=install.env, timeout=60)
    assert child.returncode == 0, child.output()
    assert child.stdout().strip() == str(install.prefix)


@pytest.mark.process
@pytest.mark.slow
@pytest.mark.parametrize("exe", sorted(EXECUTABLES))
def test_ros2_run_style_start_with_help(install, spawn, exe):
    path = ros2_run_lookup(PKG, exe, install.env["AMENT_PREFIX_PATH"])
    child = spawn.run([str(path), "--help"], env=install.env, name=exe, timeout=60)
    assert child.returncode == 0, child.output()
    assert child.stdout().strip(), child.output()


@pytest.mark.process
@pytest.mark.slow
def test_installed_package_is_imported_with_its_data(install, spawn):
    """With the sourced install, Python imports the installed package (not the source tree or
    the venv's editable install) and finds its data inside the install tree."""
    child = spawn.run(_py("import ballcup_ros, ballcup_ros.common.resources as r",
                          "print(ballcup_ros.__file__)",
                          "print(r.config_path('sim.yaml').resolve())",
                          "print(r.config_path('fastdds_loopback.xml').resolve())",
                          "print(r.urdf_path().resolve())"),
                      env=install.env, timeout=60)
    assert child.returncode == 0, child.output()
    lines = child.stdout().split()
    assert len(lines) == 4, child.output()
    base = install.base.resolve()
    for line in lines:
        assert Path(line).resolve().is_relative_to(base), f"{line} is not in {base}"


@pytest.mark.process
@pytest.mark.slow
@pytest.mark.skipif("demo" not in EXECUTABLES, reason="no demo executable")
def test_installed_demo_runs(install, spawn):
    path = ros2_run_lookup(PKG, "demo", install.env["AMENT_PREFIX_PATH"])
    child = spawn.run([str(path), "--duration", "0.2"], env=install.env, timeout=120)
    assert child.returncode == 0, child.output()
    assert "simulated" in child.stdout(), child.output()


# --------------------------------------------------------------------------------------------
# python -m ballcup_ros
# --------------------------------------------------------------------------------------------
@pytest.mark.process
def test_main_without_arguments_prints_usage_and_exits_2(spawn):
    child = spawn.run([sys.executable, "-m", PKG], timeout=60)
    assert child.returncode == 2, child.output()
    assert "usage" in (child.stdout() + child.stderr()).lower(), child.output()


@pytest.mark.process
def test_main_help_lists_the_executables(spawn):
    child = spawn.run([sys.executable, "-m", PKG, "--help"], timeout=60)
    assert child.returncode == 0, child.output()
    for exe in EXECUTABLES:                              # each with what it is, on one line
        assert re.search(rf"^\s*{re.escape(exe)}\s+\S.{{10,}}$", child.stdout(), re.M), child.output()


@pytest.mark.process
@pytest.mark.parametrize("exe", ["learner", "sim", "sarsa_learner", "replay", "teach_in"])
def test_an_argument_before_ros_args_exits_2_showing_the_command_meant(spawn, exe):
    """`learner episodes:=5` would run 100 episodes: rcl ignores what is not a ROS argument."""
    child = spawn.exe(exe, "episodes:=5", "--ros-args", "-p", "seed:=1")
    assert child.wait(60) == 2, child.output()
    assert f"python -m ballcup_ros {exe} --ros-args -p seed:=1 -p episodes:=5" in child.stderr(), child.output()


@pytest.mark.process
def test_main_unknown_executable_exits_2_naming_it(spawn):
    child = spawn.run([sys.executable, "-m", PKG, "no_such_exe"], timeout=60)
    assert child.returncode == 2, child.output()
    assert "no_such_exe" in child.stderr(), child.output()


@pytest.mark.process
@pytest.mark.parametrize("exe", sorted(EXECUTABLES))
def test_main_executable_help_exits_0(spawn, exe):
    child = spawn.exe(exe, "--help")
    assert child.wait(60) == 0, child.output()
    assert child.stdout().strip(), child.output()


@pytest.mark.process
@pytest.mark.skipif("demo" not in EXECUTABLES, reason="no demo executable")
def test_demo_runs_without_ament_prefix_path_outside_the_repo(spawn, ros_env, tmp_path):
    """Package data is found through importlib.resources: no AMENT_PREFIX_PATH, no repo cwd."""
    env = {k: v for k, v in ros_env.items() if k != "AMENT_PREFIX_PATH"}
    assert not tmp_path.resolve().is_relative_to(REPO)
    child = spawn.exe("demo", env=env, cwd=tmp_path)
    assert child.wait(180) == 0, child.output()
    assert "simulated" in child.stdout(), child.output()


# --------------------------------------------------------------------------------------------
# package.xml and setup.cfg
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def manifest() -> ET.Element:
    return ET.parse(REPO / "package.xml").getroot()


def test_package_xml_format_3_ament_python(manifest):
    assert manifest.tag == "package" and manifest.get("format") == "3"
    assert manifest.findtext("name") == PKG
    assert manifest.findtext("export/build_type") == "ament_python"
    assert manifest.findtext("version") == ballcup_ros.__version__


def test_package_xml_maintainer_email_is_valid(manifest):
    maintainers = manifest.findall("maintainer")
    assert maintainers
    for m in maintainers:
        assert re.fullmatch(r"[A-Za-z0-9._%+-]+@[A-Za-z0-9.-]+\.[A-Za-z]{2,}", m.get("email", "")), \
            m.get("email")
    # the parser colcon-ros uses: an invalid manifest makes colcon fall back to plain Python
    catkin_package = pytest.importorskip("catkin_pkg.package")
    pkg = catkin_package.parse_package(str(REPO / "package.xml"))
    pkg.validate()
    assert pkg.name == PKG and pkg.get_build_type() == "ament_python"


def test_package_xml_exec_depends(manifest):
    deps = {e.text.strip() for e in manifest.findall("exec_depend")} | \
           {e.text.strip() for e in manifest.findall("depend")}
    missing = [d for d in REQUIRED_EXEC_DEPENDS if d not in deps]
    assert not missing, f"package.xml lacks <exec_depend> for {missing}"


#: rosdep keys (python.yaml) and Jazzy packages (jazzy/distribution.yaml) package.xml may name,
#: verified in ros/rosdistro at 8468e88ccd523427f9131e39d2af0938f1c298b2 (a key that does not
#: exist makes ``rosdep install`` fail on a system ROS)
ROSDEP_KEYS = {"python3-numpy", "python3-yaml", "python3-matplotlib", "python3-mujoco-pip",
               "python3-gymnasium-pip", "python3-pytest", "python3-pytest-xdist", "python3-rosbags-pip",
               "python3-websockets", "pinocchio"}
JAZZY_PACKAGES = {"rclpy", "ament_index_python", "std_msgs", "sensor_msgs", "geometry_msgs", "trajectory_msgs",
                  "std_srvs", "visualization_msgs", "rosgraph_msgs", "builtin_interfaces", "tf2_msgs"}


def _dependency_table() -> dict[str, tuple[list[str], str]]:
    """docs/install.md's table: requirement name -> (package.xml keys or [] for pip only, kind)."""
    text = (REPO / "docs" / "install.md").read_text()
    body = text.split("<!-- dependencies:begin -->")[1].split("<!-- dependencies:end -->")[0]
    table = {}
    for line in body.strip().splitlines()[2:]:
        req, keys, kind = (c.strip() for c in line.strip().strip("|").split("|"))
        names = re.findall(r"`([^`]+)`", req)
        mapped = [] if keys == "pip only" else re.findall(r"`([^`]+)`", keys)
        for name in names:
            table[name.lower()] = (mapped, kind.split()[0])
    return table


def test_requirements_package_xml_and_the_install_table_agree_both_ways(manifest):
    reqs = {re.split(r"[\[=<> ]", line.strip())[0].lower() for line in
            (REPO / "requirements.txt").read_text().splitlines() if line.strip() and not line.startswith("#")}
    table = _dependency_table()
    assert set(table) == reqs, (sorted(reqs - set(table)), sorted(set(table) - reqs))   # each line, once
    exec_keys = {e.text.strip() for e in manifest.findall("exec_depend")}
    test_keys = {e.text.strip() for e in manifest.findall("test_depend")}
    named = {k for keys, _ in table.values() for k in keys}
    assert named == exec_keys | test_keys, (sorted(named - exec_keys - test_keys), sorted(exec_keys | test_keys - named))
    for name, (keys, kind) in table.items():
        where = test_keys if kind == "test" else exec_keys
        assert set(keys) <= where, (name, keys, kind)            # an exec dependency as exec_depend, ...
    assert exec_keys | test_keys <= ROSDEP_KEYS | JAZZY_PACKAGES, sorted((exec_keys | test_keys) - ROSDEP_KEYS - JAZZY_PACKAGES)


def test_setup_cfg_installs_scripts_to_lib_pkg():
    cp = configparser.ConfigParser(interpolation=None)
    cp.read(REPO / "setup.cfg")
    assert cp.get("develop", "script_dir") == f"$base/lib/{PKG}"
    assert cp.get("install", "install_scripts") == f"$base/lib/{PKG}"


def test_ament_index_marker_in_source():
    assert (REPO / "resource" / PKG).is_file()


@pytest.mark.process
def test_no_merge_conflict_markers_in_tracked_text_files():
    import subprocess
    root = Path(__file__).resolve().parents[1]
    files = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True).stdout.split()
    bad = []
    for name in files:
        path = root / name
        if path.suffix not in {".py", ".md", ".yaml", ".xml", ".txt", ".cfg", ".sh", ""} or not path.is_file():
            continue
        for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if line.startswith(("<<<<<<< ", ">>>>>>> ")):
                bad.append(f"{name}:{i}")
    assert not bad, f"merge conflict markers: {bad}"


@pytest.mark.parametrize("argv, generic", [(["setup.py", "install", "--prefix", "x"], True),
                                           (["setup.py", "develop"], True),
                                           (["setup.py", "editable_wheel"], False),
                                           (["setup.py", "bdist_wheel"], False)])
def test_generic_names_only_where_ros2_run_finds_them(argv, generic):
    """colcon (setup.py install|develop) puts `sim`, `learner`, ... into lib/ballcup_ros/, off
    PATH; a pip install (a wheel, editable or not) would put them on PATH: there they are
    prefixed, so that `sim`, `demo`, `fit`, `replay` shadow nothing."""
    import runpy
    from unittest import mock
    captured = {}
    with mock.patch("setuptools.setup", lambda **kw: captured.update(kw)), mock.patch.object(sys, "argv", argv):
        runpy.run_path(str(REPO / "setup.py"))
    names = [s.split(" = ")[0] for s in captured["entry_points"]["console_scripts"]]
    assert sorted(names) == sorted(n if generic else f"ballcup_ros-{n}" for n in EXECUTABLES)


@pytest.mark.process
def test_the_colcon_recipe_runs_as_written(spawn, colcon_env, tmp_path):
    """docs/install.md's "colcon-without-ros recipe" block, run line for line by bash from the
    repository (only TMPDIR points into this test's folder)."""
    text = (REPO / "docs" / "install.md").read_text()
    block = text.split("# colcon-without-ros recipe\n", 1)[1].split("```", 1)[0]
    env = dict(colcon_env, TMPDIR=str(tmp_path))
    child = spawn.run(["bash", "-ec", block], env=env, cwd=REPO, timeout=600)
    assert child.returncode == 0, child.output()
    assert "simulated" in child.stdout(), child.output()
