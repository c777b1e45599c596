"""Test-session set-up shared by every test: loopback-only DDS, a ROS domain of the session's own,
and child processes that never outlive the test that started them.

At import time (pytest imports this file before any test module, so before anything imports
rclpy) the project's DDS defaults are applied to ``os.environ`` for the whole session through
:func:`ballcup_ros.ros.dds.apply_dds_defaults`: discovery on localhost, the shipped Fast DDS
profile (127.0.0.1 + shared memory), Fast DDS. Where ``ROS_DOMAIN_ID`` is unset, this file
claims a domain id in 1..100 that no other test session on this machine holds (an exclusive
``flock`` on ``$TMPDIR/ballcup_ros-domain-locks/<id>.lock``, released when the session ends,
however it ends), so parallel sessions never meet; each pytest-xdist worker is a session of its
own and claims its own domain (a ``ROS_DOMAIN_ID`` you set applies to a run without workers).
Other values already set in the environment are respected, as is ``BALLCUP_ROS_NETWORK=robot``
(then nothing is set: you own the DDS settings); the pytest header shows what the session uses.

Fixtures
--------
``ros_env``
    ``dict`` for child processes: a copy of ``os.environ`` with the session's DDS settings.
    Modify it freely (it is a fresh copy per test).
``spawn``
    Starts child processes (:class:`Spawner`); each child's stdout/stderr go to files, every
    child runs in its own process group, and at the end of the test each group gets SIGINT,
    a few seconds' grace, then SIGKILL. Children's output is attached to the report of a
    failed test. ``spawn.exe("demo", "--duration", "1")`` runs
    ``python -m ballcup_ros demo --duration 1``; ``spawn([argv...])`` runs anything;
    ``spawn.run([...], timeout=60)`` starts and waits.
``session_domain_id``
    The session's ``ROS_DOMAIN_ID`` (int, or None when unset under ``BALLCUP_ROS_NETWORK=robot``).
``free_domain_id``
    Another domain id, claimed like the session's, for tests that need a second, separate graph.
``figures``
    A ``dict``: ``figures["colcon build [s]"] = 12.3`` prints it in the summary (also from
    pytest-xdist workers: it travels in the test's report).

A session finaliser (and ``atexit``, for interrupted runs) SIGKILLs the process group of every
child still alive, so that no node keeps publishing on a domain after its test.
"""
from __future__ import annotations

import atexit
import errno
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import pytest

from ballcup_ros.ros import dds as _ros_env

REPO = Path(__file__).resolve().parents[1]

#: environment variables that make up the session's DDS settings
DDS_VARS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE",
            "FASTDDS_DEFAULT_PROFILES_FILE", "RMW_IMPLEMENTATION")
#: seconds between SIGINT and SIGKILL when a test ends
STOP_GRACE = 5.0

# --------------------------------------------------------------------------------------------
# ROS domain ids, claimed per session on this machine
# --------------------------------------------------------------------------------------------
# the claim lives in ballcup_ros.ros.dds, so entry points and test sessions share one registry
claim_domain_id = _ros_env.claim_domain_id
release_domain_id = _ros_env.release_domain_id
_held = _ros_env._held


# --------------------------------------------------------------------------------------------
# The session's DDS settings, applied before anything imports rclpy
# --------------------------------------------------------------------------------------------
_RCLPY_EARLY = "rclpy" in sys.modules
#: set to the id a session claimed, so that its pytest-xdist workers (started with its
#: environment) know the domain is not the user's and claim one each
_CLAIMED_VAR = "BALLCUP_TEST_CLAIMED_DOMAIN"
_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER and os.environ.get("ROS_DOMAIN_ID") == os.environ.get(_CLAIMED_VAR):
    del os.environ["ROS_DOMAIN_ID"]                 # the controller's: claim one of this worker's own
_USER_SET = {k: os.environ[k] for k in DDS_VARS if os.environ.get(k)}
_ROBOT = os.environ.get(_ros_env.NETWORK_SWITCH, "").strip().lower() == "robot"
if _WORKER and "ROS_DOMAIN_ID" in _USER_SET and not _ROBOT:
    # parallel workers on one domain would answer each other's graphs
    del os.environ["ROS_DOMAIN_ID"], _USER_SET["ROS_DOMAIN_ID"]
if not _ROBOT and not os.environ.get("ROS_DOMAIN_ID"):
    os.environ["ROS_DOMAIN_ID"] = os.environ[_CLAIMED_VAR] = str(claim_domain_id())
_ros_env.apply_dds_defaults(announce=False)
#: the session's DDS settings (what children get)
SESSION_DDS = {k: os.environ[k] for k in DDS_VARS if k in os.environ}


def _domain_or_none() -> int | None:
    value = SESSION_DDS.get("ROS_DOMAIN_ID")
    return int(value) if value and value.strip().isdigit() else None


def pytest_report_header(config):
    domain = SESSION_DDS.get("ROS_DOMAIN_ID", "unset (ROS default 0)")
    if "ROS_DOMAIN_ID" in _USER_SET:
        origin = "from your environment"
    elif _domain_or_none() in _held:
        origin = "claimed for this session"
    else:
        origin = ""
    lines = [f"ballcup_ros DDS: ROS_DOMAIN_ID={domain} {origin}".rstrip(),
             "ballcup_ros DDS: " + ", ".join(f"{k}={SESSION_DDS.get(k, '<unset>')}"
                                             for k in DDS_VARS[1:])]
    if _ROBOT:
        lines.append(f"ballcup_ros DDS: WARNING {_ros_env.NETWORK_SWITCH}=robot: the project's "
                     "loopback defaults are OFF, test nodes use your network settings")
    kept = [k for k in _USER_SET if k != "ROS_DOMAIN_ID"]
    if kept:
        lines.append("ballcup_ros DDS: kept from your environment: " + ", ".join(kept))
    if _RCLPY_EARLY:
        lines.append("ballcup_ros DDS: WARNING rclpy was imported before test/conftest.py")
    return lines


# --------------------------------------------------------------------------------------------
# Child processes
# --------------------------------------------------------------------------------------------
_LIVE: set["Child"] = set()     # every child not yet stopped, for the session finaliser


class Child:
    """A child process in its own process group, output captured to files."""

    def __init__(self, argv: Sequence[str], name: str, env: Mapping[str, str], cwd: Path | str,
                 out_dir: Path, stdin=subprocess.DEVNULL):
        self.argv = [str(a) for a in argv]
        self.name = name
        self.stdout_path = out_dir / f"{name}.stdout"
        self.stderr_path = out_dir / f"{name}.stderr"
        self.killed = False   # True when SIGINT was not enough
        with open(self.stdout_path, "wb") as out, open(self.stderr_path, "wb") as err:
            self.popen = subprocess.Popen(self.argv, env=dict(env), cwd=str(cwd), stdin=stdin,
                                          stdout=out, stderr=err, start_new_session=True)
        self.pid = self.pgid = self.popen.pid
        _LIVE.add(self)

    # -- state and output --------------------------------------------------------------------
    @property
    def returncode(self) -> int | None:
        return self.popen.returncode

    def poll(self) -> int | None:
        return self.popen.poll()

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def output(self) -> str:
        """Command, exit status, stdout and stderr, for assertion messages."""
        return (f"$ {' '.join(self.argv)}\n[{self.name}: pid {self.pid}, "
                f"returncode {self.returncode}{', killed' if self.killed else ''}]\n"
                f"--- stdout ---\n{self.stdout()}--- stderr ---\n{self.stderr()}")

    def __repr__(self):
        return f"<Child {self.name} pid={self.pid} returncode={self.returncode}>"

    # -- waiting -----------------------------------------------------------------------------
    def wait(self, timeout: float) -> int:
        """Wait for the exit status; raises ``subprocess.TimeoutExpired`` (child left running,
        the fixture stops it)."""
        return self.popen.wait(timeout)

    def wait_for(self, pattern: str, timeout: float, stream: str = "stdout") -> re.Match:
        """Wait until ``pattern`` (regex) appears in the child's stdout (or ``"stderr"``).

        Fails the test with the child's output when the child exits first or on timeout.
        """
        rx = re.compile(pattern)
        read = self.stdout if stream == "stdout" else self.stderr
        deadline = time.monotonic() + timeout
        while True:
            m = rx.search(read())
            if m:
                return m
            if self.poll() is not None:
                m = rx.search(read())   # written just before exiting
                if m:
                    return m
                pytest.fail(f"{self.name} exited before printing {pattern!r}\n{self.output()}")
            if time.monotonic() > deadline:
                pytest.fail(f"{self.name}: no {pattern!r} after {timeout} s\n{self.output()}")
            time.sleep(0.02)

    # -- stopping ----------------------------------------------------------------------------
    def send_signal(self, sig: int) -> None:
        """Signal the whole process group."""
        _killpg(self.pgid, sig)

    def stop(self, grace: float = STOP_GRACE) -> int | None:
        """SIGINT the group, wait ``grace`` s for the child, then SIGKILL whatever is left of the
        group (also grandchildren of an exited child). Returns the exit status."""
        if self.poll() is None:
            self.send_signal(signal.SIGINT)
            try:
                self.popen.wait(grace)
            except subprocess.TimeoutExpired:
                self.killed = True
                warnings.warn(f"{self.name} (pid {self.pid}) was still running {grace} s after "
                              "SIGINT: killed", stacklevel=2)
        _killpg(self.pgid, signal.SIGKILL)
        try:
            self.popen.wait(5.0)
        except subprocess.TimeoutExpired:   # unkillable (D state): nothing more we can do
            pass
        _LIVE.discard(self)
        return self.returncode


def _killpg(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except OSError as exc:   # ESRCH: the group is gone; EPERM: it is not ours any more
        if exc.errno not in (errno.ESRCH, errno.EPERM):
            raise


class Spawner:
    """Starts children for one test; see the module docstring."""

    def __init__(self, env: Mapping[str, str], out_dir: Path, cwd: Path):
        self.env = dict(env)
        self.out_dir = out_dir
        self.cwd = cwd
        self.children: list[Child] = []

    def __call__(self, argv: Sequence[str], *, name: str | None = None,
                 env: Mapping[str, str] | None = None, extra_env: Mapping[str, str] | None = None,
                 cwd: Path | str | None = None, stdin=subprocess.DEVNULL) -> Child:
        """Start ``argv``. ``env`` replaces the session environment (default: ``ros_env``),
        ``extra_env`` is laid over it; ``cwd`` defaults to the test's ``tmp_path``."""
        full_env = dict(self.env if env is None else env)
        full_env.update(extra_env or {})
        full_env.setdefault("PYTHONUNBUFFERED", "1")       # output reaches the files at once
        full_env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
        full_env.setdefault("ROS_LOG_DIR", str(self.out_dir / "ros_log"))   # not ~/.ros/log
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", name or Path(str(argv[0])).name)[:40]
        n = sum(1 for c in self.children if c.name.rsplit(".", 1)[0] == base)
        child = Child(argv, f"{base}.{n}", full_env, cwd or self.cwd, self.out_dir, stdin)
        self.children.append(child)
        return child

    def exe(self, executable: str, *args: str, **kwargs) -> Child:
        """``python -m ballcup_ros <executable> args...`` (``name`` defaults to the executable)."""
        kwargs.setdefault("name", executable)
        return self([sys.executable, "-m", "ballcup_ros", executable, *args], **kwargs)

    def run(self, argv: Sequence[str], *, timeout: float = 60.0, **kwargs) -> Child:
        """Start ``argv`` and wait for it to exit; fails the test (with output) on timeout."""
        child = self(argv, **kwargs)
        try:
            child.wait(timeout)
        except subprocess.TimeoutExpired:
            child.stop()
            pytest.fail(f"{child.name} did not exit within {timeout} s\n{child.output()}")
        return child

    def stop_all(self, grace: float = STOP_GRACE) -> None:
        """Stop every child of this test, newest first."""
        for child in reversed(self.children):
            child.stop(grace)


def _kill_leftovers() -> None:
    for child in list(_LIVE):
        _killpg(child.pgid, signal.SIGKILL)
        try:
            child.popen.wait(2.0)
        except subprocess.TimeoutExpired:
            pass
        _LIVE.discard(child)


atexit.register(_kill_leftovers)


def _on_sigterm(signum, frame):
    """pytest itself terminated (e.g. a CI time-out): atexit would not run, so kill the children
    here, then die of SIGTERM as before."""
    _kill_leftovers()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.kill(os.getpid(), signal.SIGTERM)


if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:   # leave anyone else's handler alone
    try:
        signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:   # not the main thread
        pass


# --------------------------------------------------------------------------------------------
# Fixtures and hooks
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="session", autouse=True)
def _no_leftover_children():
    """Session finaliser: SIGKILL the process group of any child still alive."""
    yield
    _kill_leftovers()


def _live_children() -> list[tuple[int, str]]:
    """(pid, command) of every process whose parent is this pytest process and that still
    runs (zombies, already dead, are left to their Popen)."""
    me, out = os.getpid(), []
    for entry in os.listdir("/proc") if os.path.isdir("/proc") else ():
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            state, ppid = stat[stat.rindex(")") + 2:].split()[:2]
            if int(ppid) == me and state != "Z":
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                out.append((int(entry), cmd.strip()))
        except (OSError, ValueError):
            continue
    return out


#: children that a module- or session-scoped fixture keeps on purpose (a local Ray's processes)
KEPT_CHILDREN: set[int] = set()


@pytest.fixture(scope="session")
def kept_children() -> set[int]:
    """The pids a longer-lived fixture starts and stops itself: add them after starting, remove
    them after stopping (the per-test check below leaves them alone meanwhile)."""
    return KEPT_CHILDREN


@pytest.fixture(autouse=True)
def _no_child_survives_the_test(request):
    """After every test (and its fixtures' teardown) no child process of pytest may still run:
    a leaked node would keep publishing on its domain. Leftovers are killed and the test errors."""
    yield
    left = [(pid, cmd) for pid, cmd in _live_children() if pid not in KEPT_CHILDREN]
    if left:
        for pid, _ in left:
            try:
                os.killpg(pid, signal.SIGKILL)
            except OSError:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
        pytest.fail(f"{request.node.nodeid} left child processes running (killed now): {left}")


@pytest.fixture(scope="session")
def session_domain_id() -> int | None:
    return _domain_or_none()


@pytest.fixture
def free_domain_id(session_domain_id):
    """A second domain id, unused by this and any other session, held for the test."""
    exclude = () if session_domain_id is None else (session_domain_id,)
    domain = claim_domain_id(exclude)
    yield domain
    release_domain_id(domain)


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for child processes: ``os.environ`` with the session's DDS settings."""
    env = dict(os.environ)
    env.pop("PYTEST_CURRENT_TEST", None)
    env.update(SESSION_DDS)
    return env


@pytest.fixture
def spawn(ros_env, tmp_path, request):
    """Start child processes that are stopped (SIGINT, then SIGKILL) when the test ends."""
    out_dir = tmp_path / "children"
    out_dir.mkdir()
    spawner = Spawner(ros_env, out_dir, tmp_path)
    request.node._ballcup_children = spawner.children
    yield spawner
    spawner.stop_all()


_FIGURES: dict[str, object] = {}
#: the user property that carries a figure from a test's report to the summary (pytest-xdist
#: workers send reports, not their memory, to the process that prints the summary)
_FIGURE_PROPERTY = "ballcup_ros figure"


@pytest.fixture
def figures(request) -> dict[str, object]:
    """Figures worth a line in the terminal summary (no assertions on them): a dict the test
    fills; its items reach the summary through the test's report."""
    mine: dict[str, object] = {}
    yield mine
    for key, value in mine.items():
        request.node.user_properties.append((_FIGURE_PROPERTY, (key, repr(value) if not isinstance(
            value, (int, float, str, list, tuple, type(None))) else value)))


def pytest_runtest_logreport(report):
    if report.when == "teardown":
        for name, item in report.user_properties:
            if name == _FIGURE_PROPERTY:
                key, value = item
                _FIGURES[key] = value


def pytest_terminal_summary(terminalreporter):
    if _FIGURES:
        terminalreporter.section("ballcup_ros figures")
        for key, value in _FIGURES.items():
            terminalreporter.line(f"{key}: {value}")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """Attach the output of the test's children to the report of a failed phase."""
    report = yield
    if report.failed:
        for child in getattr(item, "_ballcup_children", ()):
            try:
                text = child.output()
            except OSError:
                continue
            report.sections.append((f"child process {child.name}", text))
    return report
