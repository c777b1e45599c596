"""The arm's health per movement on a robot the project did not write (test/independent_arm.py at
250 Hz, the project's realtime ``torque`` and ``dmp``, the learner with ``use_sim:=false``):
on an idle host nothing is aborted; with CPU hogs this test starts (bounded in time, ended by
their PIDs) the start-up check refuses, and without it the starved movements are aborted as
tracking faults - recorded with their health, never told to the optimizer - until the run
stops after ``health.max_faults`` in a row. Run serially (real time)."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time

import pytest

from test_real_arm import _arm, _controllers, _exe, _records, _run_dir, _skip_unless_real_time

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

#: CPU-bound processes, each in a session of its own, that starve the project's controllers on this
#: 2-core machine; each ends by itself after HOG_S s
HOGS, HOG_S = 6, 120


@pytest.fixture(scope="module")
def graph(tmp_path_factory, kept_children):
    """The stand-in arm and the controllers on a domain of their own, for the whole module."""
    from conftest import SESSION_DDS, Spawner
    from _graph import swing_dmp
    from ballcup_ros.ros.dds import claim_domain_id, release_domain_id
    tmp = tmp_path_factory.mktemp("arm_health")
    dmp = tmp / "swing2.yaml"
    swing_dmp(duration=2.0).save(dmp)
    domain = claim_domain_id()
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"}
    env.update(SESSION_DDS, ROS_DOMAIN_ID=str(domain))
    (tmp / "children").mkdir()
    spawner = Spawner(env, tmp / "children", tmp)
    try:
        # the driver ahead of the host's other work, as a real arm's runs (the hogs starve the
        # project's controllers, not the arm)
        _, stats = _arm(spawner, env, tmp, "--niceness", "-10")
        # a starved dmp node sees stamp steps over its 0.05 s guard and aborts the motion (tested
        # on its own in test_real_arm.py); here the torque node's verdict is wanted
        _controllers(spawner, env, f"dmp_file:={dmp}", "settle_time:=0.5", "max_stamp_step:=0.5")
        kept = {c.popen.pid for c in spawner.children}
        kept_children.update(kept)
        yield spawner, env, stats, dmp, tmp
    finally:
        spawner.stop_all()
        kept_children.difference_update(kept if "kept" in locals() else ())
        release_domain_id(domain)


def _learner(graph, name, *params, timeout=150):
    spawner, env, _, dmp, tmp = graph
    out = tmp / name
    child = spawner.run(_exe("learner") + [
        "--ros-args", "-p", "use_sim:=false", "-p", "evaluate_final:=false", "-p", f"output_dir:={out}",
        "-p", f"dmp_file:={dmp}", "-p", "unattended:=true", "-p", "unattended_wait:=0.5",
        "-p", "robot_timeout:=20.0", *[a for p in params for a in ("-p", p)]], env=env, timeout=timeout)
    return child, out


class _Hogs:
    """HOGS busy processes, each ending after HOG_S s by itself, stopped by their PIDs."""

    def __enter__(self):
        code = f"import time\nend = time.monotonic() + {HOG_S}\nwhile time.monotonic() < end:\n    pass\n"
        # each in a session of its own, as programs started elsewhere are: the kernel's
        # autogroup scheduling shares the CPU between sessions, so hogs in pytest's session
        # would share one share
        self.procs = [subprocess.Popen([sys.executable, "-c", code], start_new_session=True) for _ in range(HOGS)]
        time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            if p.poll() is None:
                os.kill(p.pid, 9)
            p.wait(timeout=10)


def test_on_an_idle_host_the_check_passes_and_no_movement_is_aborted(graph, figures):
    learner, out = _learner(graph, "idle", "episodes:=2", "host_check.duration:=1.0")
    _skip_unless_real_time(graph[2], "the idle host's health")
    err = learner.stderr()
    if "the host cannot keep the control loop's rate" in err:
        pytest.skip(f"this host is not idle: the start-up check refused ({err[err.index('host check'):][:200]})")
    assert learner.returncode == 0, learner.output()
    assert "[learner] host check: the start posture held" in learner.stdout(), learner.stdout()
    bag_path = _run_dir(out) / "episodes"
    from ballcup_ros.io.bag import BagReader
    bag = BagReader(bag_path)
    eps = _records(bag, "episode")
    assert [e["kind"] for e in eps] == ["explore"] * 2 and not _records(bag, "aborted"), eps
    for ep in eps:
        h = ep["health"]
        assert h["timing"] == "realtime" and h["motion_id"] >= 0
        assert 3.5 < h["period_ms"] < 4.5                    # the driver's 250 Hz, from its stamps
        assert h["ticks"] > 0.9 * 2.5 / 0.004 and h["safety_stops"] == []
        assert h["late_share"] <= 0.05 and h["stale_share"] <= 0.05
    figures["arm health, idle host: late / stale share per episode"] = [
        (e["health"]["late_share"], e["health"]["stale_share"]) for e in eps]
    assert learner.stdout().count("  late ") == 2            # each progress line shows it
    # every movement's health is in the bag: the host check's holds, the resets and the episodes
    assert bag.message_count("/torque/health") >= 4


def test_a_starved_host_is_refused_at_start_up(graph, figures):
    with _Hogs():
        # a 1 s hold of the start posture measured 5.5-15.5 % late next to the hogs, the idle host
        # 0.0-0.6 %: the refusal is tested at 2 % (the 5 % default's verdict: test_tick_health.py)
        learner, out = _learner(graph, "refused", "episodes:=2", "host_check.duration:=1.0",
                                "health.max_late_share:=0.02", timeout=90)
    assert learner.returncode == 1, learner.output()
    err = learner.stderr()
    assert "the host cannot keep the control loop's rate" in err and "Check the host's load" in err, err
    assert "(> 2%" in err, err
    assert "episode 1/" not in learner.stdout()                # nothing ran
    figures["arm health, starved host: the start-up check"] = next(
        line for line in learner.stdout().splitlines() if "host check" in line)


def test_starved_movements_are_aborted_as_tracking_faults_and_never_told(graph, figures):
    with _Hogs():
        learner, out = _learner(graph, "starved", "episodes:=2", "host_check.duration:=0",
                                "health.max_faults:=2")
    from ballcup_ros.io.bag import BagReader
    bag = BagReader(_run_dir(out) / "episodes")
    aborted = _records(bag, "aborted")
    faults = [a for a in aborted if a.get("tracking_fault")]
    assert faults, learner.output()
    for a in faults:
        assert a["reason"].startswith("tracking fault: ") and a["health"]["timing"] == "realtime"
        assert (a["health"]["safety_stops"] or a["health"]["late_share"] > 0.05
                or a["health"]["stale_share"] > 0.05), a
    from ballcup_ros.ros.logic.tick_health import is_tracking_fault
    told = [e for e in _records(bag, "episode") if e["kind"] == "explore"]
    assert not [e for e in told if is_tracking_fault(e["health"], 0.05)], told      # 0 faulted told
    err = learner.stderr()
    assert re.search(r"episode aborted \(try \d\): tracking fault: ", err), err
    if len(told) < 2:                        # the run stopped, saying what to check
        assert learner.returncode == 1, learner.output()
        assert "2 movements in a row were tracking faults" in err and "the host's load" in err, err
        assert len(faults) >= 2                                # the last one recorded too
    state = bag.metadata("state")
    assert len(state) == len(told)                            # only told episodes reach the optimizer
    json.dumps(faults)                                        # the records are JSON
    figures["arm health, starved host: movements aborted as tracking faults / told / safety stops"] = (
        len(faults), len(told), sum(len(a["health"]["safety_stops"]) for a in faults))
    figures["arm health, starved host: late share of the aborted movements"] = [
        a["health"]["late_share"] for a in faults]


def test_a_teach_in_on_the_stand_in_records_the_torque_nodes_health_of_it(graph):
    """The teach-in on a real-arm path (the stand-in's clock, the realtime torque node in
    gravity compensation): the recording's joint-state stamps announced, its health recorded."""
    from ballcup_ros.io.bag import BagReader
    spawner, env, stats, _, tmp = graph
    out = tmp / "taught.mcap"
    child = spawner.run([sys.executable, "-m", "ballcup_ros", "teach_in", "--ros-args", "-p", f"output:={out}",
                         "-p", "duration:=1.0", "-p", "timeout:=30.0"], env=env, timeout=90)
    _skip_unless_real_time(stats, "the teach-in's health")
    assert child.returncode == 0, child.output()
    (_, record), = BagReader(out).metadata("teach_in")
    health = json.loads(record["health"])
    assert health["kind"] == "teach_in" and health["timing"] == "realtime", health
    assert 3.5 < health["period_ms"] < 4.5 and health["ticks"] > 0.8 * 250 and health["late_share"] <= 0.05
