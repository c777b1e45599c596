"""Smoke runs of the benchmarks' --quick modes (the full runs live in benchmarks/, not here)."""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_algorithm_benchmark_quick_mode_reports_every_algorithm(spawn, tmp_path):
    out = tmp_path / "algorithms.md"
    child = spawn.run([sys.executable, str(ROOT / "benchmarks" / "bench_algorithms.py"), "--quick",
                       "--workers", "1", "--out", str(out)], timeout=300)
    assert child.returncode == 0, child.output()
    text = out.read_text()
    for algorithm in ("power", "reinforce", "enac", "erwr", "fd", "cmaes"):
        assert f"| {algorithm} |" in text
    assert (tmp_path / "figures" / "algorithms_curves.png").stat().st_size > 1000
    assert out.with_suffix(".json").exists()
