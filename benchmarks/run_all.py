"""Run every benchmark in turn (figures to docs/): `make bench`. Long: about 1.5-2 hours (SARSA and the algorithm comparison take most)."""
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = ["bench_sim.py", "bench_dmp.py", "bench_bag.py", "bench_graph.py", "bench_learning.py", "bench_algorithms.py",
              "bench_robust.py", "bench_sarsa.py", "bench_soak.py", "bench_hardware.py", "bench_gym.py"]

if __name__ == "__main__":
    failed = []
    for name in BENCHMARKS:
        print(f"== {name}", flush=True)
        if subprocess.call([sys.executable, str(HERE / name)]) != 0:
            failed.append(name)
    if failed:
        print("failed: " + ", ".join(failed), file=sys.stderr)
    sys.exit(1 if failed else 0)
