"""PoWER against the policy-search family it generalises, on ball-in-a-cup (direct path).

Every algorithm starts from the same policy (the DMP weights imitated from the shipped
demonstration), gets the same reward, the same exploration scale rule (``sigma`` spread by the
phase, ``ballcup_ros.learning.loop.exploration_sigma``) and the same episode budget. Per algorithm and
seed: ``learn(episodes, seed, algorithm)``; then the final mean policy runs on the same 20
perturbed simulators for every algorithm (the sim's seeded perturbations: ball start offset,
string length, ball mass, sensor noise, command delay; perturbation seeds 10000..10019).

Tuning (``--tune``): every algorithm gets the same effort - its ``sigma`` from {8, 15, 30}
(30 = the shipped default) on three tuning seeds (100, 101, 102, disjoint from the benchmark
seeds), picked by the mean return of the last 10 episodes; where the best sigma is at an edge of
what was tried, half the smallest (or twice the largest) is tried too, at most twice. The other
options are the defaults chosen on the toy task (docs/baselines.md). The choice is written to
docs/figures/algorithms_tuning.json and used by the benchmark run. ``--reuse`` keeps the tuning
scores and benchmark runs of the previous run's files that match and runs only the rest.

Writes docs/algorithms.md and docs/figures/algorithms_curves.png (``--quick``: a smoke run that
writes to a temporary folder unless ``--out`` is given).
usage: python benchmarks/bench_algorithms.py [--seeds 10] [--episodes 100] [--eval 20]
       [--algorithms power,reinforce,enac,erwr,fd,cmaes] [--tune] [--reuse] [--quick]
       [--address auto|HOST:PORT] [--num-cpus N] [--serial] [--resume]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _sweep import add_arguments, sweep, where as _where  # noqa: E402
from _timing import machine, table  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
ALGORITHMS = ["power", "reinforce", "enac", "erwr", "fd", "cmaes"]
TUNING_SEEDS = [100, 101, 102]
TUNING_SIGMAS = [8.0, 15.0, 30.0]
#: how often the sigma grid may grow past an edge where the best value sits
MAX_EXTENSIONS = 2
EVAL_SEED0 = 10_000
TUNING_FILE = DOCS / "figures" / "algorithms_tuning.json"


def perturbed_success_rate(policy, n_eval: int, perturbation=None, seed0: int = EVAL_SEED0) -> float:
    """Share of ``n_eval`` perturbed episodes (perturbation seeds EVAL_SEED0 + j) a policy
    catches: the shipped DMP with weights ``policy`` (n_joints, n_basis), or a policy itself
    (a DMP or a CoupledPolicy, e.g. ``History.policy``). ``perturbation``: a sim configuration
    (default the shipped perturbation set, ``{"perturbation": {"enabled": True}}``)."""
    from ballcup_ros.task.episode import DirectRobot, default_dmp, evaluate
    from ballcup_ros.sim.simulator import BallCupSim
    if isinstance(policy, (np.ndarray, list)):
        dmp = default_dmp()
        dmp.weights = np.asarray(policy)
    else:
        dmp = policy
    from ballcup_ros.robot.safety import TrajectoryRejected
    caught = 0
    for j in range(n_eval):
        sim = BallCupSim(perturbation or {"perturbation": {"enabled": True}},
                         rng=np.random.default_rng(seed0 + j))
        robot = DirectRobot(sim)
        try:
            caught += evaluate(robot.run(dmp), robot.cup_geometry).success
        except TrajectoryRejected:          # the policy left the joint limits: not run, no catch
            pass
    return caught / n_eval if n_eval else float("nan")


def one_run(job):
    """One learning run and its final policy on ``n_eval`` perturbed episodes; an error is the
    sweep's to report (the other jobs go on and are journaled; ``--resume`` runs it again)."""
    algorithm, seed, episodes, options, n_eval = job
    from ballcup_ros.learning.loop import learn
    t0 = time.perf_counter()
    # the algorithms compared on the DMP alone (open loop), as docs/algorithms.md was measured
    h = learn(episodes=episodes, seed=seed, algorithm=algorithm, evaluate_final=False, catch="none", **options)
    rate = perturbed_success_rate(h.weights, n_eval)
    return {"algorithm": algorithm, "seed": seed, "options": options,
            "returns": h.returns.tolist(), "successes": h.successes.astype(int).tolist(),
            "first_catch": h.first_catch, "regular_success": h.regular_success,
            "eval_success_rate": rate, "n_eval": n_eval, "rejected": sum(1 for e in h.episodes if e.rejected),
            "wall_time": time.perf_counter() - t0}


def _job_key(job) -> str:
    algorithm, seed, episodes, options, n_eval = job
    return json.dumps([algorithm, seed, episodes, {k: float(v) for k, v in options.items()}, n_eval])


def run_jobs(jobs, args, journal_suffix=""):
    """``one_run`` over ``jobs`` as a sweep (``args``: the sweep options; None = serially)."""
    return sweep(one_run, [list(j) for j in jobs], args, "bench_algorithms", journal_suffix=journal_suffix,
                 describe=lambda j, r: f"{j[0]} seed {j[1]}: {sum(r['successes'])} catches")


def censored_quartiles(values, budget):
    """Median and interquartile range of episode counts where None = never within ``budget``
    (counted as infinitely late): returns three strings, '>budget' where censored."""
    never = 1e9                              # later than any budget; keeps the interpolation finite
    x = np.array([never if v is None else float(v) for v in values])
    q = np.percentile(x, [25, 50, 75]) if len(x) else [math.nan] * 3
    return [f">{budget}" if v > budget else f"{v:g}" for v in q]


def tune(algorithms, episodes, args, known=None):
    """Each algorithm's sigma, by the same rule for all: start from TUNING_SIGMAS; while the best
    is at an edge of what was tried, try half the smallest (or twice the largest) sigma too, at
    most MAX_EXTENSIONS times. Score: mean return of the last 10 episodes over TUNING_SEEDS.
    ``known`` maps "<algorithm> sigma=<sigma>" to scores of an earlier run with the same seeds
    and episodes (reused, not re-run). Returns (choice, scores)."""
    scores = dict(known or {})
    grids = {a: list(TUNING_SIGMAS) for a in algorithms}
    for round_ in range(MAX_EXTENSIONS + 1):
        todo = [(a, sg) for a in algorithms for sg in grids[a] if _key(a, sg) not in scores]
        results = run_jobs([(a, s, episodes, {"sigma": sg}, 0) for a, sg in todo for s in TUNING_SEEDS],
                           args, journal_suffix=f"_tuning{round_}")
        for a, sg in todo:
            rs = [r for r in results if r["algorithm"] == a and r["options"]["sigma"] == sg]
            scores[_key(a, sg)] = float(np.mean([np.mean(r["returns"][-10:]) for r in rs]))
        grew = False
        for a in algorithms:
            best = max(grids[a], key=lambda sg: scores[_key(a, sg)])
            if best == min(grids[a]):
                grids[a].insert(0, best / 2)
                grew = True
            elif best == max(grids[a]):
                grids[a].append(best * 2)
                grew = True
        if not grew:
            break
    choice = {a: {"sigma": max((sg for sg in grids[a] if _key(a, sg) in scores),
                               key=lambda sg: scores[_key(a, sg)])} for a in algorithms}
    return choice, {k: scores[k] for k in sorted(scores, key=_score_order)}


def _key(algorithm, sigma) -> str:
    return f"{algorithm} sigma={float(sigma)}"


def _score_order(key: str):
    a, sg = key.split(" sigma=")
    return (ALGORITHMS.index(a) if a in ALGORITHMS else len(ALGORITHMS), float(sg))


def plot(results, algorithms, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.4), dpi=110)
    for i, a in enumerate(algorithms):
        rs = [r for r in results if r["algorithm"] == a]
        if not rs:
            continue
        r = np.array([x["returns"] for x in rs])
        s = np.array([np.maximum.accumulate(x["successes"]) for x in rs], dtype=float)
        ep = np.arange(1, r.shape[1] + 1)
        q25, q50, q75 = np.percentile(r, [25, 50, 75], axis=0)
        color = f"C{i}"
        ax.fill_between(ep, q25, q75, color=color, alpha=0.15)
        ax.plot(ep, q50, color=color, lw=1.5, label=a)
        bx.plot(ep, s.mean(axis=0), color=color, lw=1.5, label=a)
    ax.set(xlabel="episode", ylabel="return (median, IQR band)", ylim=(-0.03, 1.05), title=title)
    bx.set(xlabel="episode", ylabel="share of seeds with a first catch", ylim=(-0.03, 1.05),
           title="seeds that have caught the ball")
    for x in (ax, bx):
        x.grid(alpha=0.3)
        x.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def report(results, algorithms, args, wall, tuning, out_md: Path, fig: Path) -> str:
    rows = []
    for a in algorithms:
        rs = [r for r in results if r["algorithm"] == a]
        fc = censored_quartiles([r["first_catch"] for r in rs], args.episodes)
        rg = censored_quartiles([r["regular_success"] for r in rs], args.episodes)
        ev = [r["eval_success_rate"] for r in rs]
        caught = sum(r["first_catch"] is not None for r in rs)
        from ballcup_ros.learning.exploration import default_options
        sigma = rs[0]["options"].get("sigma", default_options(a).get("sigma", "-")) if rs else "-"
        rows.append((a, sigma, f"{caught}/{len(rs)}",
                     f"{fc[1]} [{fc[0]}-{fc[2]}]", f"{rg[1]} [{rg[0]}-{rg[2]}]",
                     f"{np.median([sum(r['successes']) for r in rs]):.0f}",
                     f"{100 * np.mean(ev):.0f} % (median {100 * np.median(ev):.0f} %)"))
    cmd = (f"python benchmarks/bench_algorithms.py --seeds {args.seeds} --first-seed {args.first_seed} --episodes {args.episodes} "
           f"--eval {args.eval}" + (" --tune" if tuning else "") + (" --quick" if args.quick else ""))
    reused = getattr(args, "reused", 0)
    text = "\n".join([
        "# PoWER and the policy-search family on ball-in-a-cup (direct path)",
        "",
        f"Generated by `{cmd}` on {machine()}, {wall / 60:.1f} min wall time on {_where(args)}"
        + (f" ({reused} of the {len(results)} runs reused from the previous run's file with `--reuse`)."
           if reused else "."),
        f"{args.seeds} seeds ({args.first_seed}..{args.first_seed + args.seeds - 1}) x {len(algorithms)} algorithms x {args.episodes} episodes, "
        f"each from the shipped imitated demonstration; the final mean policy of each run is then run "
        f"on the same {args.eval} perturbed simulators (perturbation seeds {EVAL_SEED0}..{EVAL_SEED0 + args.eval - 1}).",
        f"Exploration: `sigma` per algorithm ({'chosen by --tune, ' + json.dumps(tuning) if tuning else 'the defaults'}), "
        "spread over the weights by the phase at each basis centre, for every algorithm alike.",
        "",
        "Episode counts are medians with the interquartile range; a run that never got there counts as "
        f"later than the budget (shown as >{args.episodes}).",
        "",
        table(["algorithm", "sigma", "seeds that caught", "first catch", "regular success (8 of 10)",
               "catches per run", f"final mean policy, {args.eval} perturbed episodes caught"], rows),
        "",
        f"![learning curves]({fig.relative_to(out_md.parent) if fig.is_relative_to(out_md.parent) else fig})",
        "",
    ])
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--eval", type=int, default=20, help="perturbed evaluation episodes per run")
    ap.add_argument("--first-seed", type=int, default=10,
                    help="seeds first-seed .. first-seed + seeds - 1 (default 10..19: held out from "
                         "PoWER's tuning on 0..9)")
    ap.add_argument("--algorithms", default=",".join(ALGORITHMS))
    ap.add_argument("--tune", action="store_true", help="choose each algorithm's sigma first (same effort for all)")
    ap.add_argument("--reuse", action="store_true",
                    help="keep the runs (and tuning scores) of the last run's files that match, run only the rest")
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 seeds, 4 episodes, 1 evaluation episode")
    ap.add_argument("--out", default=None, help="markdown output (default docs/algorithms.md; --quick: a temp dir)")
    add_arguments(ap, "bench_algorithms")
    args = ap.parse_args(argv)
    algorithms = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    from ballcup_ros.learning.policy_search import available_optimizers
    unknown = [a for a in algorithms if a not in available_optimizers()]
    if unknown:
        ap.error(f"--algorithms: unknown {unknown}; available: {available_optimizers()}")
    if args.quick:
        args.seeds, args.episodes, args.eval = 2, 4, 1
    out_md = Path(args.out) if args.out else (Path(tempfile.mkdtemp()) / "algorithms.md" if args.quick
                                               else DOCS / "algorithms.md")
    if args.quick and not args.journal:
        args.journal = str(out_md.with_suffix(".jobs.jsonl"))
    fig = out_md.parent / "figures" / "algorithms_curves.png"
    fig.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tuning, scores = {}, {}
    if args.tune:
        known = {}
        if args.reuse and TUNING_FILE.exists():
            old = json.loads(TUNING_FILE.read_text())
            if old.get("seeds") == TUNING_SEEDS and old.get("episodes") == args.episodes:
                known = old["scores"]
        tuning, scores = tune(algorithms, args.episodes, args, known)
        TUNING_FILE.parent.mkdir(parents=True, exist_ok=True)
        TUNING_FILE.write_text(json.dumps({"choice": tuning, "scores": scores, "seeds": TUNING_SEEDS,
                                           "sigmas": sorted({float(k.split("sigma=")[1]) for k in scores}),
                                           "episodes": args.episodes}, indent=1))
        print("tuning:", json.dumps(scores, indent=1), flush=True)
    elif not args.quick and TUNING_FILE.exists():
        tuning = json.loads(TUNING_FILE.read_text())["choice"]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(a, s, args.episodes, tuning.get(a, {}), args.eval) for s in seeds for a in algorithms]
    done = {}
    if args.reuse and out_md.with_suffix(".json").exists():
        for r in json.loads(out_md.with_suffix(".json").read_text()):
            if r.get("n_eval", args.eval) == args.eval and "error" not in r:
                done[_job_key((r["algorithm"], r["seed"], len(r["returns"]), r["options"], args.eval))] = r
    todo = [j for j in jobs if _job_key(j) not in done]
    args.reused = len(jobs) - len(todo)
    print(f"{args.reused} runs reused, {len(todo)} to run", flush=True)
    fresh = {_job_key(j): r for j, r in zip(todo, run_jobs(todo, args))}
    results = [done.get(_job_key(j)) or fresh[_job_key(j)] for j in jobs]
    wall = time.perf_counter() - t0
    write_report(results, algorithms, args, wall, tuning, scores, out_md, fig)
    return 0


def write_report(results, algorithms, args, wall, tuning, scores, out_md, fig):
    plot(results, algorithms, fig, f"{args.seeds} seeds, from the shipped demonstration")
    text = report(results, algorithms, args, wall, tuning, out_md, fig)
    if scores:
        text += "\n## Tuning (mean return of the last 10 episodes, seeds " + ", ".join(map(str, TUNING_SEEDS)) + ")\n\n"
        text += table(["algorithm, sigma", "score"], [(k, f"{v:.3f}") for k, v in scores.items()]) + "\n"
    marker = "<!-- bench_algorithms:end -->"
    old = out_md.read_text() if out_md.exists() else ""
    tail = old.split(marker, 1)[1] if marker in old else ""
    out_md.write_text(text + "\n" + marker + tail)
    out_md.with_suffix(".json").write_text(json.dumps(results))
    print(text)


if __name__ == "__main__":
    sys.exit(main())
