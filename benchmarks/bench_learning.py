"""Learning ball-in-a-cup from the shipped demonstration: PoWER over many seeds (direct path).

For each seed, ``learn(episodes, seed)`` runs PoWER from the shipped imitated demonstration on
the deterministic simulator; the benchmark reports, per seed and as medians, the episode of the
first catch and of regular success (>= 8 of 10 consecutive catches) and the final mean policy's
outcome, and draws the learning curves (median and interquartile band of the return, the catch
rate across seeds). Seeds run in parallel worker processes.

Writes docs/learning.md and docs/figures/learning_curves.png.
usage: python benchmarks/bench_learning.py [--seeds 10] [--first-seed 10] [--episodes 100] [--workers 2] [--sigma S]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine, table  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"


def one_seed(job):
    seed, episodes, algorithm, options = job
    from ballcup_ros.learning.loop import learn
    t0 = time.perf_counter()
    h = learn(episodes=episodes, seed=seed, algorithm=algorithm, **options)
    ev = h.evaluation
    return {"seed": seed, "returns": h.returns.tolist(), "successes": h.successes.tolist(),
            "first_catch": h.first_catch, "regular_success": h.regular_success,
            "final_return": ev.reward if ev else None, "final_success": ev.success if ev else None,
            "final_miss": ev.miss_distance if ev else None, "wall_time": time.perf_counter() - t0,
            "crossing_offset": h.crossing_offset,
            "options": h.options}


def run(seeds, episodes, algorithm, options, workers):
    jobs = [(s, episodes, algorithm, options) for s in seeds]
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            return pool.map(one_seed, jobs)
    return [one_seed(j) for j in jobs]


def _median(xs, budget):
    """Median episode count with runs that never got there counted as later than ``budget``
    (shown as '>budget' when the median falls on them)."""
    vals = np.array([np.inf if x is None else float(x) for x in xs])
    med = float(np.median(vals)) if vals.size else np.inf
    return f">{budget}" if np.isinf(med) else f"{med:g}"


def plot(results, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    r = np.array([res["returns"] for res in results])
    s = np.array([res["successes"] for res in results], dtype=float)
    x = np.arange(1, r.shape[1] + 1)
    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=110)
    q25, q50, q75 = np.percentile(r, [25, 50, 75], axis=0)
    ax.fill_between(x, q25, q75, color="tab:blue", alpha=0.25, label="return, interquartile range")
    ax.plot(x, q50, color="tab:blue", lw=1.5, label="return, median over seeds")
    ax.plot(x, s.mean(axis=0), color="tab:green", lw=1.2, label="share of seeds that caught")
    ax.set_xlabel("episode")
    ax.set_ylim(-0.03, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--first-seed", type=int, default=10,
                    help="seeds first-seed .. first-seed + seeds - 1 (default 10..19, held out from "
                         "the tuning on 0..9)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--algorithm", default="power")
    ap.add_argument("--sigma", type=float, default=None, help="exploration std (default: learn()'s)")
    ap.add_argument("--out", default=str(DOCS / "learning.md"))
    args = ap.parse_args(argv)
    options = {} if args.sigma is None else {"sigma": args.sigma}
    t0 = time.perf_counter()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    results = run(seeds, args.episodes, args.algorithm, options, args.workers)
    wall = time.perf_counter() - t0
    fc = [r["first_catch"] for r in results]
    rs = [r["regular_success"] for r in results]
    rows = [(r["seed"], r["first_catch"] or "-", r["regular_success"] or "-",
             f"{r['final_return']:.3f}" if r["final_return"] is not None else "-",
             "yes" if r["final_success"] else "no", f"{sum(r['successes'])}/{args.episodes}",
             f"{r['wall_time']:.0f}") for r in results]
    caught = sum(1 for x in fc if x is not None)
    fig = DOCS / "figures" / "learning_curves.png"
    fig.parent.mkdir(parents=True, exist_ok=True)
    plot(results, fig, f"{args.algorithm} from the shipped demonstration, {args.seeds} seeds")
    text = "\n".join([
        f"# Learning from the shipped demonstration ({args.algorithm}, direct path)",
        "",
        f"Generated by `python benchmarks/bench_learning.py --seeds {args.seeds} --episodes {args.episodes}"
        f" --first-seed {args.first_seed}"
        f"{' --sigma ' + str(args.sigma) if args.sigma is not None else ''}` on {machine()}, "
        f"reward crossing plane {results[0]['crossing_offset']} m above the rim, "
        f"{wall:.0f} s wall time with {args.workers} workers. Options: `{results[0]['options']}`.",
        "",
        f"- seeds that caught the ball within {args.episodes} episodes: {caught}/{args.seeds}",
        f"- first catch, median episode: {_median(fc, args.episodes)} (a seed without a catch "
        f"counts as later than {args.episodes}; {args.seeds - caught} such)",
        f"- regular success (>= 8 of 10 consecutive catches), median episode: "
        f"{_median(rs, args.episodes)} ({sum(1 for x in rs if x is None)} seeds never)",
        f"- final mean policy catches: {sum(1 for r in results if r['final_success'])}/{args.seeds}",
        "",
        table(["seed", "first catch", "regular success", "final return", "final catch", "catches", "s"], rows),
        "",
        "![learning curves](figures/learning_curves.png)",
        "",
        "Targets (issue 5): median first catch within 30 episodes, median regular success within 60, "
        "every seed catches within 100. The seed's real robot: first catch after ~42-45 episodes, "
        "regular success ~75, converged ~100.",
        "",
    ])
    out = Path(args.out)
    marker = "<!-- bench_learning:end -->"       # the hand-written reading below it is kept
    old = out.read_text() if out.exists() else ""
    out.write_text(text + "\n" + marker + (old.split(marker, 1)[1] if marker in old else "\n"))
    (DOCS / "learning_results.json").write_text(json.dumps(results))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
