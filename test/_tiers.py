"""The suite's tiers, and the check that holds the fast one to its promise (a pytest plugin,
loaded by conftest.py).

A test is in the **fast tier** unless it carries one of the markers in :data:`TIER_MARKERS`:

``ros``       starts ROS 2 nodes or calls ``rclpy.init`` (in this process or a child)
``process``   starts another process (a colcon build, a benchmark, Ray, a Python child)
``realtime``  runs a loop on the wall clock whose outcome depends on the host keeping up
              (the suite runs these last, one at a time, with nothing else running)

``make test-fast`` runs the fast tier without its ``slow`` tests (``-m "not ros and not process
and not realtime and not slow"``): ``slow`` marks the longest direct-path runs (the golden runs,
the catch on 20 perturbed draws, resumes), which ``make test`` runs with the rest. They stay under
the fast tier's check.
While a fast-tier test runs - its set-up, call and tear-down, so a module fixture that starts
a graph counts too - starting a process (``subprocess``, ``os.fork``, ``os.posix_spawn``,
``os.system``) or initialising rclpy raises :class:`FastTierViolation`: the test fails, naming
the marker it needs. Nothing is patched for a test that carries a tier marker.
"""
from __future__ import annotations

import importlib.abc
import importlib.util
import os
import subprocess
import sys

import pytest

#: markers that take a test out of the fast tier
TIER_MARKERS = ("ros", "process", "realtime")

#: the marker of the fast tier's longest tests, left out of ``make test-fast``
SLOW = "slow"

#: the marker expression of ``make test-fast``: the fast tier without its slow tests
FAST_TIER = " and ".join(f"not {m}" for m in (*TIER_MARKERS, SLOW))


class FastTierViolation(RuntimeError):
    """A test of the fast tier started a process or initialised rclpy."""


def in_fast_tier(item) -> bool:
    return not any(item.get_closest_marker(m) for m in TIER_MARKERS)


class _Guard:
    """Blocks process starts and rclpy's initialisation while :attr:`active` names a test."""

    def __init__(self):
        self.active: str | None = None
        self._installed = False

    def _refuse(self, what: str, marker: str):
        if self.active is not None:
            raise FastTierViolation(f"{self.active} is in the fast tier but {what}: mark it "
                                    f"@pytest.mark.{marker} (test/_tiers.py)")

    def install(self) -> None:
        if self._installed:
            return
        self._installed = True
        guard = self
        popen_init = subprocess.Popen.__init__

        def checked_popen_init(self, *args, **kwargs):
            guard._refuse("started a process (subprocess)", "process")
            return popen_init(self, *args, **kwargs)
        subprocess.Popen.__init__ = checked_popen_init

        def wrap(name: str, what: str):
            original = getattr(os, name, None)
            if original is None:
                return

            def checked(*args, **kwargs):
                guard._refuse(what, "process")
                return original(*args, **kwargs)
            checked.__wrapped__ = original
            setattr(os, name, checked)
        for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp", "system"):
            wrap(name, f"started a process (os.{name})")
        for name in ("execv", "execve", "spawnv", "spawnve"):
            wrap(name, f"ran a program (os.{name})")
        self._patch_rclpy_when_imported()

    def _patch_rclpy(self, module) -> None:
        context = module.Context
        if getattr(context.init, "_tier_checked", False):
            return
        original = context.init
        guard = self

        def checked_init(ctx, *args, **kwargs):
            guard._refuse("initialised rclpy", "ros")
            return original(ctx, *args, **kwargs)
        checked_init._tier_checked = True
        context.init = checked_init

    def _patch_rclpy_when_imported(self) -> None:
        """Patch ``rclpy.context.Context.init`` now, or when rclpy is first imported (importing
        rclpy here would load it before the tests that check it is not needed)."""
        if "rclpy.context" in sys.modules:
            self._patch_rclpy(sys.modules["rclpy.context"])
            return
        guard = self

        class _Finder(importlib.abc.MetaPathFinder):
            def find_spec(self, fullname, path, target=None):
                if fullname != "rclpy.context":
                    return None
                sys.meta_path.remove(self)
                try:
                    spec = importlib.util.find_spec(fullname)
                finally:
                    sys.meta_path.insert(0, self)
                if spec is None or spec.loader is None:
                    return spec
                loader = spec.loader
                exec_module = loader.exec_module

                def exec_and_patch(module):
                    exec_module(module)
                    guard._patch_rclpy(module)
                    if self in sys.meta_path:
                        sys.meta_path.remove(self)
                loader.exec_module = exec_and_patch
                return spec
        sys.meta_path.insert(0, _Finder())


_GUARD = _Guard()


def pytest_configure(config):
    for name, text in (
            ("ros", "starts ROS 2 nodes or calls rclpy.init (loopback DDS, a domain of the session's)"),
            ("process", "starts another process (colcon, a benchmark, Ray, a Python child)"),
            ("realtime", "a wall-clock loop whose outcome needs the host to keep up: run last, alone"),
            (SLOW, "a direct run of several seconds or a build: make test runs it, make test-fast does not")):
        config.addinivalue_line("markers", f"{name}: {text}")
    _GUARD.install()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _GUARD.active = item.nodeid if in_fast_tier(item) else None
    try:
        return (yield)
    finally:
        _GUARD.active = None
