"""SARSA swing-up + analytic catch (Nemec et al. 2010): nominal model, then the sim-to-real step.

For each seed: ``learn_sarsa(episodes, seed)`` on the nominal simulator from an empty table;
then, starting from that table, ``changed_episodes`` more on a changed simulator (the
controller keeps the nominal model: string 0.35 m instead of 0.40 m, a 1.5x heavier ball) -
the seed's "initialise from simulation, continue on the real robot" step - and, for
comparison, the same number of episodes on the changed simulator from an empty table.
Reports episodes to the first catch, regular success, the catch rate over the last 50
episodes and the greedy policy's outcome, beside PoWER's figures from docs/learning.md.

Writes docs/sarsa.md (design + results), docs/sarsa_results.json and
docs/figures/sarsa_learning.png.
usage: python benchmarks/bench_sarsa.py [--seeds 3] [--episodes 300] [--changed-episodes 150]
       [--no-scratch] [--from-json] [--address auto|HOST:PORT] [--num-cpus N] [--serial] [--resume]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _sweep import add_arguments, sweep  # noqa: E402
from _timing import machine, table  # noqa: E402
from bench_algorithms import censored_quartiles  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: the "real robot": what differs from the model the controller was built on
CHANGED = {"string": {"length": 0.35}, "ball": {"mass": 0.03}}


def _summary(h, wall):
    ev = h.evaluation
    s = h.successes
    outcomes = {k: h.outcomes.count(k) for k in sorted(set(h.outcomes))}
    return {"returns": h.returns.tolist(), "successes": s.tolist(), "outcomes": outcomes,
            "first_catch": h.first_catch, "regular_success": h.regular_success,
            "catches": int(s.sum()), "last50_rate": float(s[-50:].mean()),
            "greedy_success": bool(ev.success) if ev else None,
            "greedy_outcome": ev.details["outcome"] if ev else None, "wall_time": wall}


def one_seed(job):
    seed, episodes, changed_episodes, scratch = job
    from ballcup_ros.sim.simulator import BallCupSim
    from ballcup_ros.learning.swingup import learn_sarsa
    out = {"seed": seed}
    t0 = time.perf_counter()
    nominal = learn_sarsa(episodes, seed)
    out["nominal"] = _summary(nominal, time.perf_counter() - t0)
    t0 = time.perf_counter()
    changed = learn_sarsa(changed_episodes, seed + 1000, sim=BallCupSim(CHANGED), agent=nominal.agent)
    out["changed_from_nominal"] = _summary(changed, time.perf_counter() - t0)
    if scratch:
        t0 = time.perf_counter()
        fresh = learn_sarsa(changed_episodes, seed + 2000, sim=BallCupSim(CHANGED))
        out["changed_from_scratch"] = _summary(fresh, time.perf_counter() - t0)
    return out


def plot(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 4.2), dpi=110)
    colors = {"nominal": "tab:blue", "changed_from_nominal": "tab:orange", "changed_from_scratch": "tab:gray"}
    offset = len(results[0]["nominal"]["successes"])
    for res in results:
        for key, color in colors.items():
            if key not in res:
                continue
            s = np.asarray(res[key]["successes"], dtype=float)
            rate = np.convolve(s, np.ones(20) / 20, mode="full")[:len(s)]
            x = np.arange(1, len(s) + 1) + (offset if key != "nominal" else 0)
            label = {"nominal": "nominal model (from an empty table)",
                     "changed_from_nominal": "changed model, from the nominal table",
                     "changed_from_scratch": "changed model, from an empty table"}[key]
            ax.plot(x, rate, color=color, lw=1.2, alpha=0.8,
                    label=label if res is results[0] else None)
    ax.axvline(offset + 0.5, color="k", lw=0.8, ls=":")
    ax.set_xlabel("episode (changed-model runs drawn after the nominal run)")
    ax.set_ylabel("catch rate, last 20 episodes")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("SARSA swing-up + analytic catch, one line per seed")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _med(xs, budget):
    """Median episode; a run that never got there counts as later than its ``budget``."""
    return censored_quartiles(xs, budget)[1] if xs else "-"


def write_doc(results, args, wall):
    from ballcup_ros.learning.swingup import load_sarsa_config
    cfg = load_sarsa_config()
    rows = []
    for r in results:
        for key, name in (("nominal", "nominal, empty table"), ("changed_from_nominal", "changed, nominal table"),
                          ("changed_from_scratch", "changed, empty table")):
            if key not in r:
                continue
            x = r[key]
            rows.append((r["seed"], name, len(x["successes"]), x["first_catch"] or "-",
                         x["regular_success"] or "-", f"{x['catches']}", f"{100 * x['last50_rate']:.0f} %",
                         "catch" if x["greedy_success"] else (x["greedy_outcome"] or "-"),
                         ", ".join(f"{k} {v}" for k, v in x["outcomes"].items()), f"{x['wall_time']:.0f}"))
    nom = [r["nominal"] for r in results]
    chg = [r["changed_from_nominal"] for r in results]
    scr = [r["changed_from_scratch"] for r in results if "changed_from_scratch" in r]
    power = json.loads((DOCS / "learning_results.json").read_text()) if (DOCS / "learning_results.json").exists() else []
    p_fc = [p["first_catch"] for p in power]
    p_rate = [float(np.mean(p["successes"][-50:])) for p in power]
    lines = [
        "# The value-function route: SARSA swing-up + analytic catch (Nemec et al. 2010)",
        "",
        "Issue 8. The task is split in two, as in Nemec et al. (2010) on a Mitsubishi PA10: a **swing-up**",
        "learned by tabular SARSA that brings the ball above the cup, and a **fixed catch** that predicts",
        "the ball's flight as a ballistic point mass once the string is slack and moves the cup under it.",
        "It runs on the same simulated arm, the same torque controller and the same reward as the",
        "PoWER route (`ballcup_ros.learning.swingup`, `ballcup_ros.learning.sarsa`, `ballcup_ros.task.ballistic`,",
        "`ballcup_ros.robot.kinematics`; executable `sarsa_learner`; `learn(algorithm=\"sarsa\")`).",
        "",
        "## Design (choices the paper leaves open)",
        "",
        "**Per control tick (2 ms)** the episode controller (`SwingUpCatch.tick`) reads what the topics",
        "carry - joint states, ball and cup (rim-centre) positions, the cup's orientation - and answers",
        "with one joint reference `(q, qd, qdd)`; the computed-torque controller (the `torque` node over",
        "ROS, `InverseDynamics.computed_torque` directly) turns it into torques. Velocities of the cup",
        "and the ball are finite differences of positions (a motion-capture stream has no velocities).",
        "",
        f"**State** (4 variables): the cup's position `x` along `direction` = {cfg['direction']} (world, sideways:",
        "the arm has room both ways there; forwards it reaches its stretched singularity after ~0.14 m)",
        "relative to where it started, its velocity `xd`, the ball's angle `phi` from the cup's downward",
        "axis in the plane of that direction (anchor-to-ball vector) and its rate `phid`. Bins (inner",
        "edges; the outer bins are unbounded, so every state has a cell):",
        "",
        table(["variable", "edges", "bins"], [
            ("x (m)", cfg["bins.x"], len(cfg["bins.x"]) + 1), ("xd (m/s)", cfg["bins.xd"], len(cfg["bins.xd"]) + 1),
            ("phi (rad)", cfg["bins.phi"], len(cfg["bins.phi"]) + 1),
            ("phid (rad/s)", cfg["bins.phid"], len(cfg["bins.phid"]) + 1)]),
        "",
        "3 x 3 x 6 x 6 = **324 states**, Nemec's count. The `phi` edges stop at +-1.5 rad because the",
        "hand-off comes at about 2 rad: bins beyond it would never be decided in",
        "(`test_discretisation_covers_the_reachable_state_range` checks that every bin of every",
        "variable is reached and that the reached states stay within the physical bounds).",
        "",
        f"**Actions**: 5 cup accelerations {cfg['accelerations']} m/s^2 along `direction`, chosen every",
        f"`decision_period` = {cfg['decision_period']} s and held in between (a decision every tick would make",
        "credit assignment 25 times longer; the pendulum's period is 1.27 s). The cup's other position",
        "axes and its orientation are held by a PD law; **differential IK** on the Pinocchio model",
        "(rim-centre frame Jacobian J, drift dJ qd, damped least squares, a posture task in the null",
        "space) gives the joint accelerations, integrated into the joint reference (`CupReference`).",
        f"A weak centring spring-damper is added to every action, a = a_i - {cfg['centring.kp']} x - {cfg['centring.kd']} xd",
        "(`centring.kp`, `centring.kd`): it does not limit the swing (a held 3 m/s^2 balances it",
        "0.6 m out) but keeps random exploration from drifting the cup out of its range.",
        "",
        "**Hand-off**: the string is slack (ball closer to the anchor than the string length measured",
        f"at rest minus {cfg['catch.slack_margin']} m) and the ballistic apex is more than {cfg['catch.apex_margin']} m above the rim",
        "(a lower apex leaves the catch too little flight time to reverse the cup's sideways motion:",
        "with 0.03 m most hand-offs were missed by ~10 cm, see below).",
        "**Catch** (fixed, not learned): every tick, from the ball's position and velocity, the",
        "closed-form descending crossing of the rim's horizontal plane (`ballistic.crossing_down`);",
        "the cup's reference follows the cubic from its current state to that point at that time with",
        f"the ball's horizontal velocity (limited to {cfg['catch.max_velocity']} m/s, acceleration to {cfg['catch.max_acceleration']} m/s^2, target clipped to",
        f"the workspace), re-planned every tick; after the crossing the cup comes to rest. The episode",
        f"ends {cfg['catch.hold_time']} s after the predicted crossing and is scored like PoWER's.",
        "",
        "**Episode ends early** when the cup leaves +-x_limit = "
        f"{cfg['x_limit']} m (the workspace) or after swing_timeout = {cfg['swing_timeout']} s without a hand-off; the cup",
        "is then brought to rest for 0.6 s.",
        "",
        "**Rewards** (SARSA's, per decision; the reported return is still the rim reward):",
        "",
        table(["what", "reward"], [
            ("energy shaping, every decision: w (gamma Phi(s') - Phi(s)), Phi = swing energy / energy to the top", f"w = {cfg['reward.energy']}"),
            ("a new maximum height of the ball over the anchor (per string length gained)", cfg["reward.progress"]),
            ("hand-off (ballistic flight with apex above the rim)", cfg["reward.handoff"]),
            ("at the end of a catch: times the rim reward exp(-100 d^2)", cfg["reward.catch"]),
            ("ball in the cup throughout the last 0.5 s", cfg["reward.success"]),
            ("the cup left the workspace (terminal)", cfg["reward.workspace"]),
            ("no hand-off within the swing timeout (terminal)", cfg["reward.timeout"])]),
        "",
        "The shaping is potential-based (Ng, Harada and Russell 1999): its sum over a swing-up",
        "telescopes to w (Phi_end - Phi_start) (with gamma = 1), so it cannot be farmed by swinging back",
        "and forth; each decision that pumps energy into the swing is paid at once, so SARSA no longer",
        "has to pass the whole swing-up's credit back from its end. Phi = (1 - cos phi)/2 + L phid^2/(4 g)",
        "(0 hanging at rest, 1 at the top at rest). The potential of the state the swing-up ends in is",
        "kept, not zeroed as Ng et al.'s policy-invariance needs: the energy reached at the hand-off is",
        "paid too, as part of the swing-up's goal.",
        "",
        "The catch's outcome is the reward of the last swing-up decision (delivered when the episode",
        "ends): the swing-up learns to hand off balls the fixed catch can catch.",
        "",
        f"**SARSA(lambda)**: alpha {cfg['alpha']}, gamma {cfg['gamma']} per decision, lambda {cfg['lam']} ({cfg['traces']} traces),",
        f"epsilon {cfg['epsilon']} x {cfg['epsilon_decay']}^episode down to {cfg['epsilon_min']}, table initialised to {cfg['q_init']}; one seeded",
        "numpy Generator per run draws every exploration and tie-break. The table is saved with its bins",
        "and hyper-parameters (`.npz`); loading a table of other bins is refused.",
        "",
        "Over ROS the `sarsa_learner` answers each `/joint_states` (with the `/ball/pose` and `/cup/pose` of",
        "its stamp) with one `/dmp/reference` of that stamp - the lockstep protocol - through the same",
        "`torque` node; the direct and the ROS path give the same ball path and the same table bit for",
        "bit (`test/test_sarsa_ros.py`).",
        "",
        "## Results",
        "",
        f"Generated by `python benchmarks/bench_sarsa.py --seeds {args.seeds} --episodes {args.episodes} "
        f"--changed-episodes {args.changed_episodes}` on {machine()}, {wall:.0f} s wall time. Direct path,",
        f"deterministic simulator. Changed model (the \"real robot\"): `{json.dumps(CHANGED)}` - the controller,",
        "the torque node and the hand-off threshold keep the nominal model (the catch uses the string length",
        "measured at rest).",
        "",
        table(["seed", "run", "episodes", "first catch", "regular success", "catches", "last 50",
               "greedy policy", "outcomes", "s"], rows),
        "",
        f"- nominal, first catch (median over seeds): episode {_med([x['first_catch'] for x in nom], args.episodes)}; "
        f"regular success (8 of 10): episode {_med([x['regular_success'] for x in nom], args.episodes)}; "
        f"catch rate over the last 50: {100 * np.mean([x['last50_rate'] for x in nom]):.0f} %",
        f"- changed model from the nominal table, first catch: {_med([x['first_catch'] for x in chg], args.changed_episodes)} extra episodes; "
        f"catch rate over its last 50: {100 * np.mean([x['last50_rate'] for x in chg]):.0f} %",
    ]
    if scr:
        lines.append(f"- changed model from an empty table, first catch: {_med([x['first_catch'] for x in scr], args.changed_episodes)}; "
                     f"catch rate over its last 50: {100 * np.mean([x['last50_rate'] for x in scr]):.0f} %")
    if power:
        lines.append(f"- PoWER from the shipped demonstration (docs/learning.md, {len(power)} seeds x "
                     f"{len(power[0]['successes'])} episodes, the same simulator and reward): "
                     f"{sum(1 for x in p_fc if x)} of {len(power)} seeds catch, first catch {_med(p_fc, len(power[0]['successes']))}; "
                     f"catch rate over the last 50: {100 * np.mean(p_rate):.0f} %")
    lines += [
        "- the seed's anchors (Nemec et al.): 220-300 episodes in simulation, 40-90 more on the real robot.",
        "",
        "![SARSA learning](figures/sarsa_learning.png)",
        "",
        "Where the nominal run \"regular success\" says `-`, the catch rate never held 8 of 10; the",
        "episode outcomes tell how the rest ended (workspace: the cup left its range; timeout: no",
        "hand-off within the swing timeout; missed: handed off, not caught).",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--changed-episodes", type=int, default=150)
    ap.add_argument("--no-scratch", action="store_true", help="skip the changed-model run from an empty table")
    ap.add_argument("--from-json", action="store_true", help="rewrite the docs from docs/sarsa_results.json")
    add_arguments(ap, "bench_sarsa")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.from_json:
        saved = json.loads((DOCS / "sarsa_results.json").read_text())
        results, wall = saved["results"], saved["wall_time"]
        args.seeds = len(results)                     # describe the run the file holds
        args.episodes = len(results[0]["nominal"]["successes"])
        args.changed_episodes = len(results[0]["changed_from_nominal"]["successes"])
    else:
        jobs = [(s, args.episodes, args.changed_episodes, not args.no_scratch) for s in range(args.seeds)]
        results = sweep(one_seed, [list(j) for j in jobs], args, "bench_sarsa",
                        describe=lambda j, r: f"seed {j[0]}")
        wall = time.perf_counter() - t0
        (DOCS / "sarsa_results.json").write_text(json.dumps({"results": results, "wall_time": wall,
                                                            "changed": CHANGED}))
    fig = DOCS / "figures" / "sarsa_learning.png"
    fig.parent.mkdir(parents=True, exist_ok=True)
    plot(results, fig)
    text = write_doc(results, args, wall)
    out = DOCS / "sarsa.md"
    marker = "<!-- bench_sarsa:end -->"            # the hand-written reading below it is kept
    old = out.read_text() if out.exists() else ""
    out.write_text(text + "\n" + marker + (old.split(marker, 1)[1] if marker in old else "\n"))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
