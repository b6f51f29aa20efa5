"""The experiments' figures: score curves and bars with their confidence bands, and runs."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.common import Result, RunConfig
from scenario.files import Scenario


def plot_lines(
    res: Result, x: str, ys: Sequence[str], cfg: RunConfig, *, xlabel: str, logx: bool = False
) -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    xs = [r[x] for r in res.rows]
    for y in ys:
        vals = [np.nan if r[y] is None else r[y] for r in res.rows]
        ax.plot(xs, vals, "-o", label=y)
        ci = [r.get(f"{y}_ci") for r in res.rows]
        if all(c is not None for c in ci):
            ax.fill_between(xs, [c[0] for c in ci], [c[1] for c in ci], alpha=0.2)
    if logx:
        ax.set_xscale("log")
    ax.set(xlabel=xlabel, ylabel="normalized score", title=f"{res.name}: {res.title}")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    cfg.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(cfg.out / f"{res.name}.png", dpi=100)
    plt.close(fig)


def plot_run(s: Scenario, pos: np.ndarray, res: Result, cfg: RunConfig, what: str) -> None:
    from coordinator.plot import plot_trajectories

    cfg.out.mkdir(parents=True, exist_ok=True)
    labels = [f"{a.id} ({str(a.prior).split(':')[0]})" for a in s.agents]
    plot_trajectories(
        s, pos, cfg.out / f"{res.name}.png", title=f"{res.name}, seed 0: {what}", labels=labels
    )


def plot_bars(res: Result, x: str, ys: Sequence[str], cfg: RunConfig) -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    xs = np.arange(len(res.rows))
    w = 0.8 / len(ys)
    for j, y in enumerate(ys):
        ax.bar(xs + j * w, [r[y] for r in res.rows], w, label=y)
    ax.set_xticks(xs + w * (len(ys) - 1) / 2, [r[x] for r in res.rows])
    ax.set(ylabel="normalized score", title=f"{res.name}: {res.title}")
    ax.title.set_fontsize(9)
    ax.legend()
    fig.tight_layout()
    cfg.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(cfg.out / f"{res.name}.png", dpi=100)
    plt.close(fig)
