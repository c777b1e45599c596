"""Sweeps (ballcup_ros.scale): the journal survives a kill, a resumed sweep recomputes nothing,
a failed job loses none of the others, and the same jobs on a local Ray (num_cpus=2) give bit for
bit what they give run one by one in this process. The local Ray binds only loopback. Ray's
start-up is paid once, by the module's fixture (~8-15 s here)."""
from __future__ import annotations

import importlib.util
import io
import json
import os
import time

import pytest

from ballcup_ros.scale.jobs import learning_job, learning_run
from ballcup_ros.scale.journal import Journal, job_key
from ballcup_ros.scale.progress import Progress, format_duration
from ballcup_ros.scale.sweep import SweepFailed, run_sweep

CALLS = []
ENV_BEFORE = dict(os.environ)


def square(job):
    CALLS.append(job)
    if job.get("fail"):
        raise RuntimeError(f"job {job['x']} was told to fail")
    return {"x": job["x"], "square": job["x"] ** 2, "pair": (job["x"], -job["x"])}


def _quiet():
    return io.StringIO()


# -- journal, progress, serial sweeps (no Ray) ---------------------------------------------------

def test_job_keys_are_canonical_and_jobs_must_be_json():
    assert job_key({"b": 1, "a": [1, 2]}) == job_key({"a": [1, 2], "b": 1})
    assert job_key(["power", 3]) == job_key(("power", 3))
    with pytest.raises(TypeError, match="JSON data"):
        job_key({"f": object()})


def test_the_journal_keeps_finished_jobs_and_drops_a_line_cut_by_a_kill(tmp_path):
    path = tmp_path / "j.jsonl"
    j = Journal(path)
    j.add({"x": 1}, {"v": 1.5})
    j.add({"x": 2}, {"v": float("nan")})
    with path.open("a") as f:
        f.write('{"job": {"x": 3}, "result": {"v"')     # the write a kill cut short
    again = Journal(path, resume=True)
    assert {"x": 1} in again and {"x": 2} in again and {"x": 3} not in again
    assert again[{"x": 1}] == {"v": 1.5}
    again.add({"x": 3}, {"v": 3.0})
    assert Journal(path, resume=True)[{"x": 3}] == {"v": 3.0}
    assert {"x": 1} not in Journal(path)                 # without resume: a new journal


def test_progress_shows_done_total_and_an_eta_at_the_pace_so_far():
    now = [0.0]
    out = _quiet()
    p = Progress(4, "study", stream=out, clock=lambda: now[0])
    assert p.eta() is None
    now[0] = 30.0
    p.finished("seed 1")
    assert p.eta() == pytest.approx(90.0)
    line = out.getvalue()
    assert "1/4 done" in line and "ETA 1m30s" in line and "seed 1" in line and line.endswith("\n")
    assert format_duration(4000) == "1h06m" and format_duration(5) == "5s"


def test_a_failed_job_loses_none_of_the_others_and_a_resumed_sweep_runs_only_what_is_left(tmp_path):
    journal = tmp_path / "sweep.jsonl"
    jobs = [{"x": 1}, {"x": 2, "fail": True}, {"x": 3}]
    CALLS.clear()
    with pytest.raises(SweepFailed, match="1 job") as err:
        run_sweep(square, jobs, journal=journal, serial=True, stream=_quiet())
    assert "told to fail" in err.value.failures[0][1]
    assert len(journal.read_text().splitlines()) == 2    # the two that finished, on disk
    CALLS.clear()
    fixed = [{"x": 1}, {"x": 2}, {"x": 3}]
    out = _quiet()
    results = run_sweep(square, fixed, journal=journal, resume=True, serial=True, stream=out)
    assert CALLS == [{"x": 2}]                           # only the job not yet done
    assert "2 from the journal, 1 to run" in out.getvalue()
    assert [r["square"] for r in results] == [1, 4, 9]
    assert results[0]["pair"] == [1, -1]                 # as the journal gives it back: JSON


def test_bad_sweeps_are_refused():
    with pytest.raises(ValueError, match="twice"):
        run_sweep(square, [{"x": 1}, {"x": 1}], serial=True, stream=_quiet())
    with pytest.raises(ValueError, match="journal"):
        run_sweep(square, [{"x": 1}], resume=True, serial=True, stream=_quiet())
    with pytest.raises(SweepFailed) as err:          # that job's failure; the others go on
        run_sweep(lambda job: {"v": object()} if job["x"] == 1 else {"v": 2}, [{"x": 1}, {"x": 2}],
                  serial=True, stream=_quiet())
    assert [job for job, _ in err.value.failures] == [{"x": 1}] and "not JSON" in err.value.failures[0][1]
    out = _quiet()
    assert run_sweep(square, [{"x": 3}], serial=True, stream=out, describe=lambda j, r: 1 / 0)[0]["square"] == 9
    assert "describe failed" in out.getvalue()


# -- on a local Ray ------------------------------------------------------------------------------

def _listening():
    """(address, port) of every listening TCP socket of this machine, from /proc."""
    out = set()
    for name in ("tcp", "tcp6"):
        try:
            lines = open(f"/proc/net/{name}").read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            if state == "0A":
                addr, port = local.split(":")
                out.add((addr, int(port, 16)))
    return out


def _is_loopback(hex_addr: str) -> bool:
    if len(hex_addr) == 8:                               # IPv4, little-endian
        return hex_addr.endswith("7F")
    return hex_addr.endswith("0100007F") and hex_addr.startswith("0000000000000000FFFF0000") or \
        hex_addr == "00000000000000000000000001000000"   # ::ffff:127.0.0.1, ::1


def _children():
    from conftest import _live_children
    return {pid for pid, _ in _live_children()}


@pytest.fixture(scope="module")
def local_ray(kept_children):
    import ray
    from ballcup_ros.common.local_ray import ray_session
    before, had = _listening(), _children()
    t0 = time.perf_counter()
    with ray_session(num_cpus=2):
        startup = time.perf_counter() - t0
        print(f"\nlocal Ray started in {startup:.1f} s")
        new = _listening() - before
        ours = _children() - had
        kept_children.update(ours)
        yield {"ray": ray, "new_listeners": new, "startup": startup}
    deadline = time.monotonic() + 20
    while ours & _children() and time.monotonic() < deadline:
        time.sleep(0.2)
    kept_children.difference_update(ours)


@pytest.mark.process
def test_the_local_ray_listens_on_loopback_only(local_ray):
    new = local_ray["new_listeners"]
    assert new, "Ray's servers were not seen listening"
    assert all(_is_loopback(addr) for addr, _ in new), sorted(new)
    assert local_ray["ray"].cluster_resources().get("CPU") == 2


@pytest.mark.process
def test_learning_runs_on_ray_are_bit_for_bit_the_same_jobs_run_serially(local_ray, tmp_path):
    """eNAC's least squares sum differently on two BLAS threads (this process) than on one (a Ray
    worker) from its first update on (episode 11 here): the sweep runs every job on one thread."""
    jobs = [learning_job(a, s, 12, catch="none") for a in ("power", "enac") for s in (0, 1)]   # the DMP alone: quicker
    serial = run_sweep(learning_run, jobs, serial=True, stream=_quiet())
    on_ray = run_sweep(learning_run, jobs, journal=tmp_path / "j.jsonl", stream=_quiet())
    drop = lambda rs: [{k: v for k, v in r.items() if k != "wall_time"} for r in rs]  # noqa: E731
    assert drop(on_ray) == drop(serial)
    assert [r["returns"] for r in on_ray][0] != [r["returns"] for r in on_ray][1]    # seeds differ
    assert all(len(r["returns"]) == 12 and r["weights"] for r in on_ray)
    lines = [json.loads(x) for x in (tmp_path / "j.jsonl").read_text().splitlines()]
    assert sorted(job_key(x["job"]) for x in lines) == sorted(job_key(j) for j in jobs)


@pytest.mark.process
def test_a_benchmark_module_not_installed_on_the_workers_runs_and_a_failure_names_its_job(local_ray, tmp_path):
    src = tmp_path / "bench_made_up.py"
    src.write_text("OFFSET = 100\n\n\ndef job(j):\n    if j['x'] < 0:\n        raise ValueError('negative x')\n"
                   "    return {'y': j['x'] + OFFSET}\n")
    spec = importlib.util.spec_from_file_location("bench_made_up", src)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert run_sweep(mod.job, [{"x": 1}, {"x": 2}], stream=_quiet()) == [{"y": 101}, {"y": 102}]
    with pytest.raises(SweepFailed) as err:
        run_sweep(mod.job, [{"x": 3}, {"x": -1}], journal=tmp_path / "f.jsonl", stream=_quiet())
    assert [job for job, _ in err.value.failures] == [{"x": -1}]
    assert "negative x" in err.value.failures[0][1]
    assert Journal(tmp_path / "f.jsonl", resume=True)[{"x": 3}] == {"y": 103}


@pytest.mark.process
def test_rays_processes_run_with_the_loopback_environment(local_ray, kept_children):
    """Ray's own processes (the dashboard process too, which asks cloud metadata servers) got the
    settings that keep them on loopback."""
    from ballcup_ros.common.local_ray import LOOPBACK_ENV
    seen = 0
    for pid in kept_children:
        try:
            cmd = open(f"/proc/{pid}/cmdline", "rb").read()
            env = dict(x.split("=", 1) for x in open(f"/proc/{pid}/environ", "rb").read().decode(
                errors="replace").split("\0") if "=" in x)
        except OSError:
            continue
        if b"dashboard" in cmd or b"gcs_server" in cmd or b"raylet" in cmd:
            seen += 1
            assert {k: env.get(k) for k in LOOPBACK_ENV} == LOOPBACK_ENV, cmd[:120]
    assert seen >= 2


def test_a_local_ray_is_never_a_cluster_found_by_chance(monkeypatch):
    """With RAY_ADDRESS pointing somewhere, the local session still starts its own Ray."""
    import ray
    from ballcup_ros.common import local_ray
    calls = []
    monkeypatch.setenv("RAY_ADDRESS", "ray-head.invalid:6379")
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda **kw: calls.append((kw, os.environ.get("RAY_ADDRESS"))))
    monkeypatch.setattr(ray, "shutdown", lambda: None)
    with local_ray.ray_session(num_cpus=1):
        pass
    (kw, seen), = calls
    assert kw["address"] == "local" and seen is None
    assert os.environ["RAY_ADDRESS"] == "ray-head.invalid:6379"


@pytest.mark.process
def test_workers_beyond_rays_cpus_are_refused(local_ray):
    from ballcup_ros.learning.batch import RayRollouts
    from ballcup_ros.sim.config import load_sim_config
    with pytest.raises(ValueError, match="2 CPUs"):
        RayRollouts(3, load_sim_config())


def test_a_journal_started_anew_keeps_the_earlier_one(tmp_path):
    path = tmp_path / "j.jsonl"
    Journal(path).add({"x": 1}, {"v": 1})
    again = Journal(path)                                # no resume: a new journal ...
    assert {"x": 1} not in again and again.kept == tmp_path / "j.1.jsonl"
    assert Journal(again.kept, resume=True)[{"x": 1}] == {"v": 1}     # ... the old one kept


@pytest.mark.process
def test_the_loopback_environment_is_not_left_in_this_process(local_ray):
    from ballcup_ros.common.local_ray import LOOPBACK_ENV
    assert all(os.environ.get(k) == ENV_BEFORE.get(k) for k in LOOPBACK_ENV)


# -- batches of rollouts for one learner ---------------------------------------------------------

def _same_run(a, b):
    import numpy as np
    return np.array_equal(a.returns, b.returns) and np.array_equal(a.weights, b.weights)


def _actor_pids(**kwargs):
    from ballcup_ros.learning.loop import learn
    pids = []
    history = learn(on_episode=lambda log, record: pids.append(record.info.get("actor_pid")), **kwargs)
    return history, pids


@pytest.mark.process
def test_a_batch_of_one_on_ray_actors_is_bit_for_bit_learn_without_batch(local_ray):
    from ballcup_ros.learning.loop import learn
    plain = learn(episodes=3, seed=5, evaluate_final=False)
    on_ray, pids = _actor_pids(episodes=3, seed=5, evaluate_final=False, batch=1, workers=2)
    assert _same_run(on_ray, plain)
    assert None not in pids and os.getpid() not in pids                 # the episodes ran on actors


@pytest.mark.process
def test_a_batch_on_two_ray_actors_equals_the_same_batch_run_in_this_process(local_ray):
    from ballcup_ros.learning.loop import learn
    serial, here = _actor_pids(episodes=5, seed=2, evaluate_final=False, batch=2)
    on_ray, pids = _actor_pids(episodes=5, seed=2, evaluate_final=False, batch=2, workers=2)
    assert _same_run(on_ray, serial)
    assert set(here) == {None} and len(set(pids)) == 2 and None not in pids    # both actors, none here
    assert len(on_ray.returns) == 5                              # the last batch holds one sample
    assert [e.details["batch"] for e in on_ray.episodes] == [2, 2, 2, 2, 1]
    # two samples asked from the same policy, then told: not the episode-by-episode run
    assert not _same_run(serial, learn(episodes=5, seed=2, evaluate_final=False))


def test_a_refused_movement_in_a_batch_is_scored_zero_and_told():
    import numpy as np
    from ballcup_ros.learning.loop import LearningLoop
    from ballcup_ros.learning.power import PoWER
    from ballcup_ros.robot.safety import TrajectoryRejected, Violation
    from ballcup_ros.task.episode import DirectRobot, default_dmp

    robot = DirectRobot()

    class SecondRefused:
        def run_many(self, policies):
            return [robot.run(policies[0]),
                    TrajectoryRejected([Violation("j1", "position", 3.0, 2.6, 0.5)])]

    dmp = default_dmp()
    optimizer = PoWER(dmp.weights_flat, sigma=1.0, rng=np.random.default_rng(0))
    loop = LearningLoop(robot, dmp, optimizer, robot.cup_geometry)
    first, second = loop.step_batch(2, SecondRefused())
    assert first.rejected is None and second.rejected and "j1 position" in second.rejected
    assert second.reward == 0.0 and optimizer.n_episodes == 2


@pytest.mark.parametrize("bad, match", [
    (dict(batch=0), "batch must be an integer"), (dict(batch=1.5), "batch must be an integer"),
    (dict(batch=True), "batch must be an integer"),
    (dict(batch=2, algorithm="sarsa"), "learns inside one episode"),
    (dict(batch=2, rollouts_per_sample=2), "not with rollouts_per_sample"),
    (dict(batch=2, reevaluate_every=2), "not with rollouts_per_sample, reevaluate_every"),
    (dict(workers=2, record="x.mcap"), "not with rollouts_per_sample, reevaluate_every, record"),
    (dict(workers=2, algorithm="sarsa"), "learns inside one episode"),
    *[(dict(batch=2, algorithm=a), "cannot take several samples") for a in ("reinforce", "enac", "erwr", "fd", "cmaes")],
])
def test_bad_batches_are_refused_before_anything_runs(bad, match):
    from ballcup_ros.learning.loop import learn
    with pytest.raises(ValueError, match=match):
        learn(episodes=2, **bad)


def test_samples_of_a_batch_logged_before_one_that_ends_the_run_are_told():
    import numpy as np
    from ballcup_ros.learning.loop import LearningLoop
    from ballcup_ros.learning.power import PoWER
    from ballcup_ros.task.episode import DirectRobot, default_dmp

    robot = DirectRobot()

    class SecondInterrupted:
        def run_many(self, policies):
            return [robot.run(policies[0]), KeyboardInterrupt()]

    dmp = default_dmp()
    optimizer = PoWER(dmp.weights_flat, sigma=1.0, rng=np.random.default_rng(0))
    loop = LearningLoop(robot, dmp, optimizer, robot.cup_geometry)
    with pytest.raises(KeyboardInterrupt):
        loop.step_batch(2, SecondInterrupted())
    assert len(loop.logs) == 1 and optimizer.n_episodes == 1


@pytest.mark.ros
def test_learner_runs_side_by_side_in_ray_workers_each_on_a_ros_domain_of_its_own(local_ray):
    """Two learners over topics at once, one per Ray worker: each claims its own domain (neither
    the test session's) and learns what learn() learns, so neither heard the other."""
    from ballcup_ros.learning.loop import learn
    from ballcup_ros.ros.sweep_jobs import learner_job, learner_run
    seeds = (4, 5)
    # the DMP alone: what is tested is the domains, not the catch (quicker episodes)
    results = run_sweep(learner_run, [learner_job(s, 2, evaluate_final=False, record=False, **{"catch.mode": "none"})
                                      for s in seeds], stream=_quiet())
    domains = [r["domain"] for r in results]
    assert len(set(domains)) == 2 and str(domains[0]) != os.environ.get("ROS_DOMAIN_ID"), domains
    for seed, r in zip(seeds, results):
        assert r["returns"] == learn(2, seed=seed, evaluate_final=False, catch="none").returns.tolist()


@pytest.mark.parametrize("address, loopback", [
    ("127.0.0.1:6390", True), ("localhost:6379", True), ("[::1]:6379", True),
    ("ray-head.invalid:6379", False), ("auto", False)])
def test_a_cluster_on_loopback_is_joined_on_loopback(address, loopback):
    from ballcup_ros.common.local_ray import _on_loopback
    assert _on_loopback(address) is loopback
