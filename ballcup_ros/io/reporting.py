"""What the person running a learner sees: progress lines, a summary, and two plots
(learning curve; ball and cup paths of an episode). No ROS; matplotlib with the Agg backend."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

__all__ = ["Progress", "plot_learning_curve", "plot_episode_paths", "summary_text"]


def _fmt_duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """One line per episode: number, return, miss, catch, best so far, time left."""

    def __init__(self, total: int, start_index: int = 0):
        self.total, self.start_index = total, start_index
        self.best = -np.inf
        self.t0 = time.monotonic()
        self.done = 0

    def line(self, index: int, reward: float, success: bool, miss: Optional[float],
             attempts: int = 1) -> str:
        self.done += 1
        self.best = max(self.best, reward)
        per = (time.monotonic() - self.t0) / self.done
        left = per * (self.total - index - 1)
        miss_s = f"{miss * 100:5.1f} cm" if miss is not None else "   -    "
        retry = f"  ({attempts - 1} aborted tries)" if attempts > 1 else ""
        width = len(str(self.total))
        return (f"episode {index + 1:{width}d}/{self.total}  return {reward:.3f}  miss {miss_s}  "
                f"{'CATCH' if success else 'miss '}  best {self.best:.3f}  "
                f"{per:.2f} s/episode  ~{_fmt_duration(left)} left{retry}")


def summary_text(returns: Sequence[float], successes: Sequence[bool], first_catch, regular,
                 evaluation=None, seed=None, wall_time=None, output=None) -> str:
    r = np.asarray(returns, dtype=float)
    s = np.asarray(successes, dtype=bool)
    lines = [f"episodes: {len(r)}   seed: {seed}",
             f"catches: {int(s.sum())} ({100 * s.mean():.0f} %)" if len(s) else "catches: 0",
             f"best return: {r.max():.3f}" if len(r) else "best return: -",
             f"first catch: episode {first_catch}" if first_catch else "first catch: none",
             f"regular success (>= 8 of 10): episode {regular}" if regular else "regular success: not reached",
             f"last 10 episodes: {int(s[-10:].sum())}/10 catches" if len(s) >= 10 else ""]
    if evaluation is not None:
        miss = f", miss {evaluation.miss_distance * 100:.1f} cm" if evaluation.miss_distance is not None else ""
        lines.append(f"final mean policy (no exploration): return {evaluation.reward:.3f}{miss}, "
                     f"{'CATCH' if evaluation.success else 'no catch'}")
    if wall_time is not None:
        lines.append(f"wall time: {_fmt_duration(wall_time)}")
    if output is not None:
        lines.append(f"output: {output}")
    return "\n".join(line for line in lines if line)


def _pyplot():
    import matplotlib  # lazy: only the plots need matplotlib (slow to import)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


#: how the plots name the registered algorithms
ALGORITHM_NAMES = {"power": "PoWER", "reinforce": "REINFORCE", "enac": "eNAC", "erwr": "eRWR",
                   "fd": "finite differences", "cmaes": "CMA-ES", "sarsa": "SARSA"}


def plot_learning_curve(returns: Sequence[float], successes: Sequence[bool], path, *,
                        algorithm: str = "power", seed=None, title: str | None = None,
                        first_catch=None, regular=None) -> Path:
    """Return per episode, catches marked, and the success rate over a sliding window of 10.

    Titled by ``algorithm`` and ``seed`` (unless ``title`` is given); the legend sits below the
    axes, episode ticks are integers."""
    from matplotlib.ticker import MaxNLocator
    plt = _pyplot()
    r = np.asarray(returns, dtype=float)
    s = np.asarray(successes, dtype=bool)
    x = np.arange(1, len(r) + 1)
    fig, ax = plt.subplots(figsize=(8, 4.6), dpi=110)
    ax.plot(x, r, color="tab:blue", lw=1.2, label="return exp(-100 d²) at the rim crossing")
    ax.scatter(x[s], r[s], color="tab:green", s=18, zorder=3, label="catch")
    if len(s) >= 1:
        k = min(10, len(s))
        rate = np.convolve(s.astype(float), np.ones(k) / k, mode="full")[: len(s)]
        rate[: k - 1] = np.cumsum(s[: k - 1]) / np.arange(1, k)
        ax.plot(x, rate, color="tab:orange", lw=1.5, label=f"catch rate (last {k} episodes)")
    for at, name in ((first_catch, "first catch"), (regular, "regular success")):
        if at:
            ax.axvline(at, color="gray", ls="--", lw=0.8)
            ax.text(at, 1.02, f" {name} ({at})", fontsize=8, color="gray", va="bottom")
    ax.set_xlabel("episode")
    ax.set_ylabel("return, catch rate (0-1)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylim(-0.03, 1.1)
    ax.set_xlim(0.5, max(len(r), 1) + 0.5)
    name = ALGORITHM_NAMES.get(algorithm, algorithm)
    ax.set_title(title or (f"{name} on ball-in-a-cup" + ("" if seed is None else f", seed {seed}")))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_episode_paths(record, path, *, title: str = "ball and cup paths", crossing=None) -> Path:
    """Ball and rim-centre paths of one episode in the x-z plane and against time."""
    plt = _pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.2), dpi=110,
                                 gridspec_kw={"width_ratios": [1, 1.3]})
    ball, cup, t = record.ball_pos, record.cup_pos, record.t
    ax.plot(cup[:, 0], cup[:, 2], color="tab:orange", lw=1.5, label="rim centre")
    ax.plot(ball[:, 0], ball[:, 2], color="tab:blue", lw=1.0, label="ball")
    ax.scatter(ball[0, 0], ball[0, 2], color="tab:blue", s=15, marker="o")
    if crossing is not None and crossing.t_c is not None:
        ax.scatter(crossing.point[0], crossing.point[2], color="red", s=30, zorder=3,
                   label=f"rim crossing (miss {crossing.miss_distance * 100:.1f} cm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    height = np.einsum("ij,ij->i", ball - cup, record.cup_axis)
    bx.plot(t, height, color="tab:blue", label="ball height above the rim plane")
    bx.axhline(0, color="gray", lw=0.8)
    if crossing is not None and crossing.t_c is not None:
        bx.axvline(crossing.t_c, color="red", ls="--", lw=0.8, label=f"t_c = {crossing.t_c:.3f} s")
    bx.set_xlabel("t (s)")
    bx.set_ylabel("m")
    bx.legend(fontsize=8)
    bx.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
