"""Smoke runs of the benchmarks' --quick modes (the full runs live in benchmarks/, not here)."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.process
def test_algorithm_benchmark_quick_mode_reports_every_algorithm(spawn, tmp_path):
    out = tmp_path / "algorithms.md"
    child = spawn.run([sys.executable, str(ROOT / "benchmarks" / "bench_algorithms.py"), "--quick",
                       "--serial", "--out", str(out)], timeout=300)
    assert child.returncode == 0, child.output()
    text = out.read_text()
    for algorithm in ("power", "reinforce", "enac", "erwr", "fd", "cmaes"):
        assert f"| {algorithm} |" in text
    assert (tmp_path / "figures" / "algorithms_curves.png").stat().st_size > 1000
    assert out.with_suffix(".json").exists()


def _bench_algorithms():
    import importlib.util
    spec = importlib.util.spec_from_file_location("bench_algorithms", ROOT / "benchmarks" / "bench_algorithms.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sigma_tuning_grows_past_an_edge_by_the_same_rule_for_every_algorithm(monkeypatch):
    """A made-up score peaked at sigma 3 for one algorithm and 20 for another: the grid
    {8, 15, 30} grows downwards (4, then 2) for the first and not for the second; scores known
    from an earlier run are not run again."""
    import math
    bench = _bench_algorithms()
    peak = {"power": 20.0, "erwr": 3.0}
    ran = []

    def fake_run_jobs(jobs, args, journal_suffix=""):  # noqa: ARG001
        ran.extend((a, o["sigma"]) for a, _s, _e, o, _n in jobs)
        return [{"algorithm": a, "options": o, "returns": [-abs(math.log(o["sigma"] / peak[a]))] * 10}
                for a, _s, _e, o, _n in jobs]

    monkeypatch.setattr(bench, "run_jobs", fake_run_jobs)
    choice, scores = bench.tune(["power", "erwr"], 10, None, known={"power sigma=30.0": -0.4})
    assert choice == {"power": {"sigma": 15.0}, "erwr": {"sigma": 4.0}}
    assert sorted({sg for a, sg in ran if a == "erwr"}) == [2.0, 4.0, 8.0, 15.0, 30.0]
    assert sorted({sg for a, sg in ran if a == "power"}) == [8.0, 15.0]      # 30 was known
    assert len(ran) == len(bench.TUNING_SEEDS) * 7
    assert scores["power sigma=30.0"] == -0.4 and "erwr sigma=2.0" in scores


@pytest.mark.process
def test_robustness_benchmark_smoke_run_reports_every_variant_and_reuses_runs(spawn, tmp_path):
    out = tmp_path / "robustness.md"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_robust.py"), "--quick", "--out", str(out)]
    child = spawn.run(cmd, timeout=600)
    assert child.returncode == 0, child.output()
    assert (tmp_path / "robustness_vs_size.png").stat().st_size > 0
    text = out.read_text()
    assert "| plain, perturbed | " in text              # the catch rate per perturbation size
    assert "| plain | deterministic | " in text and "| plain | perturbed | " in text
    assert "| coupled/k3 | perturbed | " in text and "| coupled/k3 | deterministic |" not in text
    assert "| plain/re2 | perturbed | " in text
    import json
    runs = json.loads(out.with_suffix(".json").read_text())
    assert sorted((r["variant"], r["perturbed"]) for r in runs) == [
        ("coupled/k3", True), ("plain", False), ("plain", True), ("plain/re2", True)]
    assert all(len(r["successes"]) == 2 for r in runs)
    again = spawn.run(cmd + ["--variants", "plain", "--reuse"], timeout=300)
    assert again.returncode == 0 and "2 runs: 2 reused, 0 to run" in again.stdout(), again.output()
    bad = spawn.run(cmd + ["--variants", "plain,fancy"], timeout=60)
    assert bad.returncode == 2 and "fancy" in bad.stderr()