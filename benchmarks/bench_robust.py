"""Does learning on the perturbed simulator give policies that survive perturbations? (direct path)

PoWER with the shipped settings from the shipped demonstration, on the same seeds, learned
several ways (``--variants``): the plain DMP or the perceptually coupled one (``coupled``:
weights and coupling gains together, ``learn(coupling=True)``), on the deterministic simulator
(what docs/learning.md measures) or on the simulator with its seeded episode-to-episode
perturbations on (ball start offset, string length, ball mass, sensor noise, command delay; a new
draw every episode, seeded by the run's seed), and on the perturbed one with ``k`` episodes per
explored parameter vector, their mean return told to PoWER (``/k3``: ``rollouts_per_sample=3``,
the same episode budget). Each final mean policy is then run on the same 20 perturbed simulators
as in docs/algorithms.md (perturbation seeds 10000..10019) and on the nominal one.

Writes docs/robustness.md and docs/robustness.json (the hand-written text after the
``bench_robust:end`` marker is kept). ``--reuse`` keeps the runs of the previous json that match
(same seed, episodes, evaluation, variant, simulator: learning is deterministic under its seed)
and runs only the rest.
usage: python benchmarks/bench_robust.py [--quick] [--seeds 10] [--first-seed 10] [--episodes 100] [--eval 20]
       [--address auto|HOST:PORT] [--num-cpus N] [--serial] [--resume]
       [--variants plain,coupled,plain/k3,coupled/k3,plain/re3,...] [--reuse] [--figure] [--out docs/robustness.md]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _sweep import add_arguments, sweep, where as _where  # noqa: E402
from _timing import machine, table  # noqa: E402
from bench_algorithms import censored_quartiles, perturbed_success_rate  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
MARKER = "<!-- bench_robust:end -->"
#: offset of the learning simulator's perturbation seed (disjoint from the evaluation's 10000+)
LEARN_SIM_SEED0 = 20_000


#: variant name -> (coupled, rollouts per sample)
VARIANTS = {"plain": (False, 1), "coupled": (True, 1), "plain/k3": (False, 3), "coupled/k3": (True, 3),
            "plain+gains": (True, 1), "plain+gains/s30": (True, 1), "plain/re2": (False, 1),
            "plain/re3": (False, 1), "plain+catch": (False, 1), "catch": (False, 1), "catch/r33": (False, 1)}
#: variants with the model-based catch (ballcup_ros.task.catch): (catch while learning, catch when
#: evaluated); the rest learn and run without one (catch "none", the DMP alone)
CATCH = {"plain+catch": ("none", "model"), "catch": ("model", "model"), "catch/r33": ("model", "model")}
#: the catch's reach while learning, where not its whole workspace: a share of ``catch.max_drop``,
#: ``catch.max_rise`` and ``catch.max_offset`` (evaluated with the whole catch)
LEARNING_REACH = {"catch/r33": 0.33}
#: the catch's settings that bound where it may move the cup
REACH_KEYS = ("catch.max_drop", "catch.max_rise", "catch.max_offset")
#: the perturbation draws the catch's parameters were tuned on (config/catch.yaml), with the final
#: policy of ``learn(100, seed=10, catch="none")``: 10000..10019 of the shipped and the harder set,
#: the string lengths 0.38..0.43 m, test/test_catch.py's 30000..30019; held-out draws start here
HELD_OUT_SEED0 = 40_000
#: the variants of ``--quick``: one of each kind of mechanism
QUICK_VARIANTS = ("plain", "coupled/k3", "plain/re2")
#: variants that re-run PoWER's best stored rollout every m-th episode (``reevaluate_every=m``)
REEVALUATE = {"plain/re2": 2, "plain/re3": 3}
#: the gains' exploration std of a variant, where not the default (DEFAULT_COUPLING_SIGMA)
COUPLING_SIGMA = {"plain+gains/s30": 30.0}
#: variants that first learn the plain DMP on the deterministic simulator (``--episodes``), then
#: only the coupling gains from that policy (the weights' exploration off) for ``--episodes`` more
TWO_STAGE = ("plain+gains", "plain+gains/s30")


def learning_catch(variant: str):
    """The catch ``variant`` learns with: ``"none"``, ``"model"`` or the shipped settings with
    their reach scaled (:data:`LEARNING_REACH`)."""
    spec = CATCH.get(variant, ("none", "none"))[0]
    reach = LEARNING_REACH.get(variant)
    if reach is None:
        return spec
    from ballcup_ros.task.catch.settings import catch_defaults
    settings = catch_defaults()
    settings.update({key: settings[key] * reach for key in REACH_KEYS})
    return settings


def one_run(job):
    seed, episodes, perturbed, variant, n_eval = job
    from ballcup_ros.learning.loop import learn
    from ballcup_ros.sim.config import HARDER_PERTURBATION
    from ballcup_ros.sim.simulator import BallCupSim
    from ballcup_ros.task.episode import DirectRobot, evaluate
    from ballcup_ros.task.catch.policy import with_catch
    coupled, k = VARIANTS[variant]
    learn_catch, eval_catch = learning_catch(variant), CATCH.get(variant, ("none", "none"))[1]
    t0 = time.perf_counter()
    sim = (BallCupSim({"perturbation": {"enabled": True}}, rng=np.random.default_rng(LEARN_SIM_SEED0 + seed))
           if perturbed else BallCupSim())
    if variant in TWO_STAGE:
        first = learn(episodes=episodes, seed=seed, sim=BallCupSim(), evaluate_final=False)
        h = learn(episodes=episodes, seed=seed, sim=sim, evaluate_final=False, dmp=first.policy,
                  coupling={"sigma": COUPLING_SIGMA[variant]} if variant in COUPLING_SIGMA else True, sigma=0.0)
        h.successes = np.concatenate([first.successes, h.successes])     # both stages, in order
    else:
        h = learn(episodes=episodes, seed=seed, sim=sim, evaluate_final=False, coupling=coupled or None,
                  rollouts_per_sample=k, reevaluate_every=REEVALUATE.get(variant, 0),
                  catch=None if coupled else learn_catch)
    policy = h.policy if coupled else with_catch(h.policy, eval_catch)
    robot = DirectRobot(BallCupSim())
    nominal = bool(evaluate(robot.run(policy), robot.cup_geometry).success)
    out = {"seed": seed, "perturbed": perturbed, "variant": variant, "episodes": episodes, "eval": n_eval,
           "successes": h.successes.astype(int).tolist(),
           "first_catch": h.first_catch, "regular_success": h.regular_success,
           "nominal_success": nominal, "eval_success_rate": perturbed_success_rate(policy, n_eval),
           "eval_hard_success_rate": perturbed_success_rate(policy, n_eval, HARDER_PERTURBATION),
           "policy_params": h.policy.params_flat.tolist(),
           "wall_time": time.perf_counter() - t0}
    out.update(held_out_rates(policy, n_eval))
    return out


def held_out_rates(policy, n_eval: int) -> dict:
    """Catch rates of ``policy`` on draws the catch was not tuned on (HELD_OUT_SEED0..) of the
    shipped and the harder set; with a catch, its facts over those episodes too: the episodes
    handed off, those whose correction was scaled back into the limits, the reference guard's
    clips and the torque saturations (both should be 0)."""
    from ballcup_ros.robot.safety import TrajectoryRejected
    from ballcup_ros.sim.config import HARDER_PERTURBATION
    from ballcup_ros.sim.simulator import BallCupSim
    from ballcup_ros.task.episode import DirectRobot, evaluate
    out, facts = {}, {"catch_episodes": 0, "catch_handed_off": 0, "catch_scaled_back": 0,
                      "catch_clipped_ticks": 0, "catch_torque_saturations": 0}
    for key, config in (("held_out_success_rate", {"perturbation": {"enabled": True}}),
                        ("held_out_hard_success_rate", HARDER_PERTURBATION)):
        caught = 0
        for j in range(n_eval):
            robot = DirectRobot(BallCupSim(config, rng=np.random.default_rng(HELD_OUT_SEED0 + j)))
            try:
                record = robot.run(policy)
            except TrajectoryRejected:
                continue
            caught += evaluate(record, robot.cup_geometry).success
            info = record.info.get("catch")
            if info is not None:
                facts["catch_episodes"] += 1
                facts["catch_handed_off"] += info["handed_off"]
                facts["catch_scaled_back"] += info["scaled_back"] > 0
                facts["catch_clipped_ticks"] += info["clipped_ticks"]
                facts["catch_torque_saturations"] += info["torque_saturations"]
        out[key] = caught / n_eval if n_eval else float("nan")
    if facts["catch_episodes"]:
        out.update(facts)
    return out


def held_out_job(job) -> dict:
    run, n_eval = job
    return held_out_rates(final_policy(run), n_eval)


def final_policy(run):
    """The final mean policy of a run of the json (a DMP or a CoupledPolicy)."""
    from ballcup_ros.learning.loop import initial_coupled_policy
    from ballcup_ros.task.episode import default_dmp
    policy = default_dmp()
    variant = run.get("variant", "plain")
    if variant in TWO_STAGE:            # its coupling was learned from the first stage's policy
        policy = default_dmp()
        policy.params_flat = np.asarray(run["policy_params"])[:policy.n_params]
        policy = initial_coupled_policy(policy)
    elif VARIANTS[variant][0]:
        policy = initial_coupled_policy(policy)
    policy.params_flat = np.asarray(run["policy_params"])
    if variant in CATCH:
        from ballcup_ros.task.catch.policy import with_catch
        policy = with_catch(policy, CATCH[variant][1])
    return policy


#: perturbation sizes of the figure: factors on every std (and the command delay's maximum) of
#: the shipped perturbation set
SIZE_SCALES = (0.0, 0.5, 1.0, 2.0, 3.0)


def scaled_perturbation(scale: float) -> dict:
    """The shipped perturbation set with every spread multiplied by ``scale``."""
    from ballcup_ros.sim.config import load_sim_config
    p = load_sim_config({})["perturbation"]
    return {"perturbation": {
        "enabled": True, "ball_start_std": p["ball_start_std"] * scale,
        "string_length_std": p["string_length_std"] * scale,
        "ball_mass_std": min(0.5, p["ball_mass_std"] * scale),
        "joint_position_noise_std": p["joint_position_noise_std"] * scale,
        "joint_velocity_noise_std": p["joint_velocity_noise_std"] * scale,
        "command_delay_max": int(round(p["command_delay_max"] * scale))}}


def size_curve(job):
    """Catch rate of a run's final policy on ``n`` episodes per perturbation size: size 0 is the
    nominal simulator (its run's ``nominal_success``), size 1 the shipped set (its
    ``eval_success_rate``, on the same seeds)."""
    run, n = job
    policy = final_policy(run)
    curve = {"0": float(run["nominal_success"]), "1": run["eval_success_rate"]}
    curve.update({f"{scale:g}": perturbed_success_rate(policy, n, scaled_perturbation(scale))
                  for scale in SIZE_SCALES if scale not in (0.0, 1.0)})
    return curve


def plot_size_curves(results, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for variant in VARIANTS:
        for perturbed, style in ((False, "-"), (True, "--")):
            rs = [r for r in results if r.get("variant") == variant and r["perturbed"] == perturbed
                  and "size_curve" in r]
            if not rs:
                continue
            curves = 100 * np.array([[r["size_curve"][f"{sc:g}"] for sc in SIZE_SCALES] for r in rs])
            q1, med, q3 = np.percentile(curves, [25, 50, 75], axis=0)
            line, = ax.plot(SIZE_SCALES, med, style, marker="o", label=f"{_label(variant, perturbed)} ({len(rs)} seeds)")
            ax.fill_between(SIZE_SCALES, q1, q3, color=line.get_color(), alpha=0.12)
    ax.set_xlabel("perturbation size (x the shipped set's spreads; 1 = docs/algorithms.md's set)")
    ax.set_ylabel("final mean policy catches [%]")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, title="variant, learned on (median, IQR band)", title_fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _key(run) -> tuple:
    return (run["seed"], run.get("episodes"), run.get("eval"), run.get("variant", "plain"), run["perturbed"])


def _jobs(args) -> list[tuple]:
    """(seed, episodes, perturbed, variant, eval) per run: every variant on the perturbed
    simulator, those with one rollout per sample and one stage on the deterministic one too (more
    rollouts of the same parameters on a deterministic simulator repeat the same return; the
    two-stage variants' first stage is the deterministic one)."""
    jobs = []
    for variant in args.variants:
        for perturbed in (False, True):
            if not perturbed and (VARIANTS[variant][1] > 1 or variant in TWO_STAGE or variant in REEVALUATE):
                continue
            if perturbed and variant in CATCH:      # the catch is its own answer to the perturbations
                continue
            jobs += [(s, args.episodes, perturbed, variant, args.eval)
                     for s in range(args.first_seed, args.first_seed + args.seeds)]
    return jobs


def _percent(rate) -> str:
    return "-" if rate is None or not np.isfinite(rate) else f"{100 * rate:.0f} %"


def _rates(rates: np.ndarray) -> str:
    """Median [IQR] (mean) of catch rates, in %."""
    rates = rates[np.isfinite(rates)]
    if not len(rates):
        return "-"
    q1, med, q3 = np.percentile(100 * rates, [25, 50, 75])
    return f"{med:.0f} % [{q1:.0f}-{q3:.0f}] ({100 * np.mean(rates):.0f} %)"


def _label(variant: str, perturbed: bool) -> str:
    return f"{variant}, {'perturbed' if perturbed else 'deterministic'}"


def report(results, args, wall) -> str:
    rows, per_seed = [], []
    for variant in args.variants:
        for perturbed in (False, True):
            rs = sorted((r for r in results if r.get("variant", "plain") == variant and r["perturbed"] == perturbed),
                        key=lambda r: r["seed"])
            if not rs:
                continue
            fc = censored_quartiles([r["first_catch"] for r in rs], args.episodes)
            rg = censored_quartiles([r["regular_success"] for r in rs], args.episodes)
            ev = np.array([r["eval_success_rate"] for r in rs])
            hard = np.array([r.get("eval_hard_success_rate", np.nan) for r in rs])
            held = np.array([r.get("held_out_success_rate", np.nan) for r in rs])
            held_hard = np.array([r.get("held_out_hard_success_rate", np.nan) for r in rs])
            rows.append((variant, "perturbed" if perturbed else "deterministic",
                         f"{sum(r['first_catch'] is not None for r in rs)}/{len(rs)}",
                         f"{fc[1]} [{fc[0]}-{fc[2]}]", f"{rg[1]} [{rg[0]}-{rg[2]}]",
                         f"{np.median([sum(r['successes']) for r in rs]):.0f}",
                         f"{sum(r['nominal_success'] for r in rs)}/{len(rs)}",
                         _rates(ev), _rates(hard), _rates(held), _rates(held_hard)))
            per_seed += [(r["seed"], _label(variant, perturbed), r["first_catch"] or "-", r["regular_success"] or "-",
                          sum(r["successes"]), "yes" if r["nominal_success"] else "no",
                          f"{100 * r['eval_success_rate']:.0f} %", _percent(r.get("eval_hard_success_rate")),
                          _percent(r.get("held_out_success_rate")), _percent(r.get("held_out_hard_success_rate")),
                          f"{r['wall_time']:.0f}") for r in rs]
    cmd = (f"python benchmarks/bench_robust.py --seeds {args.seeds} --first-seed {args.first_seed} "
           f"--episodes {args.episodes} --eval {args.eval} --variants {','.join(args.variants)}"
           + (f" --figure --figure-eval {args.figure_eval}" if args.figure else ""))
    return "\n".join([
        "# Learning on the perturbed simulator (PoWER, direct path)",
        "",
        f"Generated by `{cmd}` on {machine()}; this run took {wall / 60:.1f} min wall time with "
        f"{_where(args)} ({args.reused} runs reused from the previous run's json, the wall time per run "
        "is in the last table). PoWER with the shipped settings from the shipped demonstration, seeds "
        f"{args.first_seed}..{args.first_seed + args.seeds - 1}. Variants: `plain` the DMP's weights, "
        "`coupled` the weights and the perceptual coupling gains together (`learn(coupling=True)`, "
        "docs/dmp.md), `plain+gains` the plain DMP on the deterministic simulator, then from its final "
        "policy only the gains (the weights' exploration off; `/s30`: gains' std 30 instead of 300) for as many episodes again on the simulator "
        "named (its episode counts run over both stages, 2x the budget), `/k3` three episodes per explored parameter vector, their mean return told to "
        "PoWER (`rollouts_per_sample=3`, same episode budget), `/re2`, `/re3` every 2nd or 3rd episode re-runs "
        "PoWER's best stored rollout and ranks its memory by the mean return of each entry's evaluations "
        "(`reevaluate_every`, same episode budget). Learning on the perturbed simulator draws "
        f"new perturbations every episode (simulator seed {LEARN_SIM_SEED0} + run seed). Every final mean "
        f"policy is run on the nominal simulator and on the same {args.eval} perturbed simulators "
        "(perturbation seeds 10000.., as in docs/algorithms.md). Episode counts: median [IQR] over seeds, "
        f"a run that never got there counts as later than {args.episodes}.",
        "",
        table(["variant", "learned on", "seeds that caught", "first catch", "regular success (8 of 10)",
               "catches per run", "final mean policy catches (nominal sim)",
               f"final mean policy, {args.eval} episodes of the shipped perturbation set caught",
               f"final mean policy, {args.eval} episodes of the harder set caught",
               f"held-out draws: shipped set", "held-out draws: harder set"], rows),
        "",
        "Catch rates: median over seeds [IQR] (mean). The harder set is `ballcup_ros.sim.config.HARDER_PERTURBATION`: "
        "uniform draws, string length +-5 %, ball mass +-20 %, ball start up to 2 cm per axis, command delay "
        "0-2 ticks, ball and rim positions with 1 mm noise, 0-10 ms late, 5 % of the samples lost (the same "
        f"{args.eval} seeds).",
        "",
        *_catch_section(results, args),
        *_size_section(results, args),
        table(["seed", "learned", "first catch", "regular success", "catches", "nominal", "shipped set",
               "harder set", "held-out shipped", "held-out harder", "wall time [s]"], per_seed),
        "",
    ])


def _catch_section(results, args) -> list[str]:
    """The catch variants: what was tuned on what, and the catch's facts on the held-out draws."""
    rows = []
    for variant in [v for v in args.variants if v in CATCH]:
        rs = [r for r in results if r.get("variant") == variant and "catch_episodes" in r]
        if rs:
            n = sum(r["catch_episodes"] for r in rs)
            rows.append((_label(variant, rs[0]["perturbed"]), n, f"{100 * sum(r['catch_handed_off'] for r in rs) / n:.0f} %",
                         f"{100 * sum(r['catch_scaled_back'] for r in rs) / n:.0f} %",
                         sum(r["catch_clipped_ticks"] for r in rs), sum(r["catch_torque_saturations"] for r in rs)))
    if not rows:
        return []
    return ["## The model-based catch", "",
            "`plain+catch`: the plain DMP learned without a catch, run with the model-based catch "
            "(`ballcup_ros.task.catch`, `config/catch.yaml`); `catch`: PoWER learns the swing-up with the catch in "
            "the loop (`learn(catch=\"model\")`, the default), the reward unchanged; `catch/r33`: the same with a third of the "
            "catch's reach while learning (`catch.max_drop`, `max_rise`, `max_offset` x 0.33), evaluated with the whole "
            "catch. The catch's parameters were tuned "
            "with the final policy of `learn(100, seed=10, catch=\"none\")` on perturbation draws 10000..10019 of "
            "both sets (the columns `shipped` and `harder` above), string lengths 0.38..0.43 m and the draws "
            f"30000..30019 of test/test_catch.py; the `held-out` columns use draws {HELD_OUT_SEED0}.. of the same sets, "
            "which nothing was tuned on. On those held-out episodes of both sets:", "",
            table(["variant, learned on", "episodes", "handed off", "correction scaled back (a limit)",
                   "reference-guard clips [ticks]", "torque saturations [ticks]"], rows), ""]


def _size_section(results, args) -> list[str]:
    rows = []
    for variant in args.variants:
        for perturbed in (False, True):
            rs = [r for r in results if r.get("variant") == variant and r["perturbed"] == perturbed and "size_curve" in r]
            if rs:
                rows.append((_label(variant, perturbed), *(
                    _rates(np.array([r["size_curve"][f"{sc:g}"] for r in rs])) for sc in SIZE_SCALES)))
    if not rows:
        return []
    n = rows and next(r["size_eval"] for r in results if "size_curve" in r)
    return ["![catch rate against perturbation size](figures/robustness_vs_size.png)", "",
            f"Catch rate of the final mean policies against the size of the perturbations ({n} episodes per size "
            f"and policy, perturbation seeds 10000..; x0 is the nominal simulator, x1 the {args.eval} episodes of "
            "the table above; size = a factor on every spread of the shipped set, the command delay's maximum "
            "rounded): median over seeds [IQR] (mean).", "",
            table(["variant, learned on", *(f"x{sc:g}" for sc in SIZE_SCALES)], rows), ""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--eval", type=int, default=20)
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help=f"comma-separated, of {', '.join(VARIANTS)}")
    ap.add_argument("--reuse", action="store_true", help="keep the matching runs of the previous json")
    ap.add_argument("--held-out", default="plain",
                    help="comma-separated variants whose reused runs get the held-out evaluation too (runs made "
                    "now always do)")
    ap.add_argument("--figure", action="store_true",
                    help="catch rate against perturbation size (docs/figures/robustness_vs_size.png)")
    ap.add_argument("--figure-eval", type=int, default=10, help="episodes per perturbation size and policy")
    ap.add_argument("--out", default=str(DOCS / "robustness.md"), help="markdown output (a .json beside it)")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: 1 seed, 2 episodes, 1 evaluation episode, in this process (no Ray), the variants "
                    f"{','.join(QUICK_VARIANTS)} (unless --variants is given), with the figure")
    add_arguments(ap, "bench_robust")
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.episodes, args.eval, args.serial, args.figure, args.figure_eval = 1, 2, 1, True, True, 1
        if "--variants" not in " ".join(argv or sys.argv[1:]):
            args.variants = ",".join(QUICK_VARIANTS)
    args.variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown or not args.variants:
        ap.error(f"--variants: unknown {unknown}; allowed: {', '.join(VARIANTS)}")
    out = Path(args.out)
    if args.quick and not args.journal:
        args.journal = str(out.with_suffix(".jobs.jsonl"))
    out.parent.mkdir(parents=True, exist_ok=True)
    jobs = _jobs(args)
    known = {}
    if args.reuse and out.with_suffix(".json").exists():
        for run in json.loads(out.with_suffix(".json").read_text()):
            if "eval_hard_success_rate" in run:         # runs of this version (the harder set, the policy)
                known[_key(run)] = run
    reused = [known[(s, e, n, v, p)] for s, e, p, v, n in jobs if (s, e, n, v, p) in known]
    todo = [j for j in jobs if (j[0], j[1], j[4], j[3], j[2]) not in known]
    args.reused = len(reused)
    print(f"{len(jobs)} runs: {len(reused)} reused, {len(todo)} to run", flush=True)
    t0 = time.perf_counter()
    results = reused + sweep(one_run, [list(j) for j in todo], args, "bench_robust", describe=lambda j, r: (
        f"seed {r['seed']} {_label(r['variant'], r['perturbed'])}: {sum(r['successes'])} catches, "
        f"{100 * r['eval_success_rate']:.0f} % perturbed, {r['wall_time']:.0f} s"))
    wanted = {v.strip() for v in args.held_out.split(",") if v.strip()}
    todo = [r for r in results if r.get("variant", "plain") in wanted and "held_out_success_rate" not in r]
    if todo:
        print(f"held-out draws for {len(todo)} reused runs", flush=True)
        for r, rates in zip(todo, sweep(held_out_job, [[r, args.eval] for r in todo], args, "bench_robust",
                                        journal_suffix="_held_out")):
            r.update(rates)
    if args.figure:
        todo = [r for r in results if "size_curve" not in r or r.get("size_eval") != args.figure_eval]
        print(f"perturbation sizes: {len(todo)} policies x {len(SIZE_SCALES)} sizes x {args.figure_eval} episodes",
              flush=True)
        jobs = [(r, args.figure_eval) for r in todo]
        curves = sweep(size_curve, [list(j) for j in jobs], args, "bench_robust", journal_suffix="_sizes")
        for r, curve in zip(todo, curves):
            r["size_curve"], r["size_eval"] = curve, args.figure_eval
        plot_size_curves(results, DOCS / "figures" / "robustness_vs_size.png" if args.out == str(DOCS / "robustness.md")
                         else out.with_name("robustness_vs_size.png"))
    wall = time.perf_counter() - t0
    text = report(results, args, wall)
    old = out.read_text() if out.exists() else ""
    out.write_text(text + "\n" + MARKER + (old.split(MARKER, 1)[1] if MARKER in old else "\n"))
    out.with_suffix(".json").write_text(json.dumps(results))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
