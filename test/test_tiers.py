"""The suite's tiers hold: a fast-tier test (a slow one too) that starts a process or initialises rclpy fails,
naming the marker it needs; with the marker it runs (test/_tiers.py)."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from _tiers import FAST_TIER, TIER_MARKERS

TEST_DIR = Path(__file__).resolve().parent

CASES = '''
import subprocess, sys, os
import pytest

def test_starts_a_process():
    subprocess.run([sys.executable, "-c", "pass"], check=True)

def test_forks():
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)

def test_initialises_rclpy():
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    rclpy.shutdown(context=ctx)

@pytest.fixture(scope="module")
def child():
    return subprocess.run([sys.executable, "-c", "print(1)"], capture_output=True).stdout

def test_a_module_fixture_that_starts_a_process(child):
    assert child

@pytest.mark.process
def test_marked_process():
    subprocess.run([sys.executable, "-c", "pass"], check=True)

@pytest.mark.ros
def test_marked_ros():
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    rclpy.shutdown(context=ctx)

def test_pure():
    assert sum(range(4)) == 6

@pytest.mark.slow
def test_slow_starts_a_process():
    subprocess.run([sys.executable, "-c", "pass"], check=True)
'''


@pytest.mark.process
def test_the_fast_tier_refuses_processes_and_rclpy_and_marked_tests_run(tmp_path, ros_env):
    (tmp_path / "test_cases.py").write_text(CASES)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-p", "_tiers", "-p", "no:cacheprovider",
                           "-p", "no:xdist", "-q", "-rA", str(tmp_path / "test_cases.py")],
                          cwd=tmp_path, env=dict(ros_env, PYTHONPATH=str(TEST_DIR)),
                          capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    for name, marker in (("test_starts_a_process", "process"), ("test_forks", "process"),
                         ("test_initialises_rclpy", "ros"),
                         ("test_a_module_fixture_that_starts_a_process", "process"),
                         ("test_slow_starts_a_process", "process")):
        assert f"{name} is in the fast tier" in out, out
        assert re.search(rf"(FAILED|ERROR) test_cases.py::{name} - _tiers\.Fas", out), out
        assert f"{name} is in the fast tier but" in out and f"mark it @pytest.mark.{marker}" in out, out
    for name in ("test_marked_process", "test_marked_ros", "test_pure"):
        assert f"PASSED test_cases.py::{name}" in out, out
    assert "4 failed, 3 passed, 1 error" in out, out


def test_make_test_fast_is_the_fast_tier_without_its_slow_tests():
    assert FAST_TIER == "not ros and not process and not realtime and not slow"
    assert TIER_MARKERS == ("ros", "process", "realtime")
