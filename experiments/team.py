"""Part B of the paper (§V): five agents. The sample budget (B1), the worlds (B2), and
informed agents mixed into a uniform team (B3)."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.common import (
    INFORMED,
    UNIFORM,
    Claim,
    Result,
    RunConfig,
    seeds_of,
    uniform_vs_informed,
    with_priors,
)
from experiments.plots import plot_bars, plot_lines
from experiments.score import baseline_utilities, fly, normalized, run_utility
from scenario.files import load_scenario


def b1(cfg: RunConfig) -> Result:
    """Five agents in Env1: the score against D (panel B1)."""
    res = Result(
        "B1", "Five agents in Env1: score against D (beta 0.1)", ["D", "uniform", "informed"]
    )
    seeds = seeds_of(cfg)
    base = load_scenario("env1-team").with_overrides(beta=0.1)
    bl = baseline_utilities(base, seeds)
    Ds = (25, 400) if cfg.quick else (25, 50, 100, 200, 400)
    for D in tqdm(Ds, desc="B1", file=sys.stderr):
        res.rows.append(uniform_vs_informed(base.with_overrides(num_samples=D), seeds, bl, D=D))
    last = res.rows[-1]
    res.claims.append(
        Claim(
            "At D = 400 five informed agents outscore five uniform ones",
            "about 0.80 vs about 0.40",
            f"{last['informed']:.2f} vs {last['uniform']:.2f}",
            last["informed"] > last["uniform"],
        )
    )
    plot_lines(res, "D", ["uniform", "informed"], cfg, xlabel="samples D", logx=True)
    return res


def b2(cfg: RunConfig) -> Result:
    """Five agents in each of Env1-Env3 at D = 400 (panel B2)."""
    res = Result("B2", "Five agents across Env1-Env3 at D = 400", ["world", "uniform", "informed"])
    seeds = seeds_of(cfg)[: max(2, cfg.seeds // (2 if cfg.quick else 1))]
    held = []
    for env in tqdm(("env1", "env2", "env3"), desc="B2", file=sys.stderr):
        base = load_scenario(f"{env}-team").with_overrides(beta=0.1, num_samples=400)
        bl = baseline_utilities(base, seeds)
        res.rows.append(uniform_vs_informed(base, seeds, bl, world=env))
        held.append(res.rows[-1]["informed"] > res.rows[-1]["uniform"])
    e3 = res.rows[-1]
    res.claims.append(
        Claim(
            "Informed-BR outscores Uniform-BR in every world, with five agents",
            "yes; Env3 about 0.5 vs 0.2",
            ", ".join(f"{r['world']} {r['informed']:.2f} vs {r['uniform']:.2f}" for r in res.rows),
            all(held),
        )
    )
    res.claims.append(
        Claim(
            "Env3 is hardest for both",
            "both lower in Env3",
            f"Env3 {e3['informed']:.2f} / {e3['uniform']:.2f}",
            e3["informed"] <= max(r["informed"] for r in res.rows[:2])
            and e3["uniform"] <= max(r["uniform"] for r in res.rows[:2]),
        )
    )
    plot_bars(res, "world", ["uniform", "informed"], cfg)
    return res


def b3(cfg: RunConfig) -> Result:
    """k of five uniform agents replaced by informed ones: group and subgroup scores (panels B3)."""
    res = Result(
        "B3",
        "k of 5 Uniform-BR agents replaced by Informed-BR ones (Env1, D = 100)",
        ["k", "group", "informed_subgroup", "uniform_subgroup"],
    )
    seeds = seeds_of(cfg)
    base = load_scenario("env1-team").with_overrides(beta=0.1, num_samples=100, prior=UNIFORM)
    ks = (0, 2, 5) if cfg.quick else (0, 1, 2, 3, 4, 5)
    bl_all = baseline_utilities(base, seeds)
    for k in tqdm(ks, desc="B3", file=sys.stderr):
        s = with_priors(base, {i: INFORMED for i in range(k)})
        inf_idx, uni_idx = list(range(k)), list(range(k, 5))
        Js = [fly(s, sd) for sd in seeds]
        row: dict[str, Any] = {"k": k}
        for label, idx in (
            ("group", None),
            ("informed_subgroup", inf_idx),
            ("uniform_subgroup", uni_idx),
        ):
            if idx == []:
                row[label] = None
                continue
            J_pi = np.array([run_utility(s, pos, idx) for pos in Js])
            J_r, J_e = bl_all if idx is None else baseline_utilities(base, seeds, agents=idx)
            row[label] = normalized(J_pi, J_r, J_e, seeds=seeds).score
        res.rows.append(row)
    g = [r["group"] for r in res.rows]
    res.claims.append(
        Claim(
            "The group improves as informed agents replace uniform ones",
            "rising curve",
            " -> ".join(f"{v:.2f}" for v in g),
            g[-1] > g[0],
        )
    )
    u = [(r["k"], r["uniform_subgroup"]) for r in res.rows if r["uniform_subgroup"] is not None]
    res.claims.append(
        Claim(
            "The remaining uniform agents improve too",
            "the uniform group's curve rises",
            " -> ".join(f"k={k}: {v:.2f}" for k, v in u),
            u[-1][1] > u[0][1],
        )
    )
    plot_lines(
        res,
        "k",
        ["group", "informed_subgroup", "uniform_subgroup"],
        cfg,
        xlabel="informed agents k",
    )
    return res
