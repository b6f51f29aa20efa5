"""Beyond the paper: rationality as an information budget, and exploration that tunes itself.

- ``A1-budget`` and ``B1-budget``: A1 and B1 flown with an information budget K of 0.5, 1, 2
  and 4 bits per update (each update picks the beta whose weights spend K, Eq. 3) beside the
  paper's hand-set beta.
- ``A3-auto``: the informed prior with ``sigma=auto`` (the spread follows the weights' ESS)
  beside the hand-tuned spreads of A3, in every world.

Their claims are ours (``kind = "ours"``): each says whether the automatic choice scores higher
than the hand-set one, by the interval rule (`experiments.stats`): holds (it beats it), not
separated (it matches it within the intervals), contradicted (it is worse); reported either way.
"""

from __future__ import annotations

import sys
from typing import Any

from tqdm import tqdm

from experiments.common import INFORMED, UNIFORM, Claim, Result, RunConfig, seeds_of
from experiments.plots import plot_bars, plot_lines
from experiments.score import Score, baseline_utilities, score_policy
from experiments.stats import compare
from scenario.files import Scenario, load_scenario

BUDGETS = (0.5, 1.0, 2.0, 4.0)


def _score(s: Scenario, seeds: list[int], bl, row: dict[str, Any], label: str) -> Score:
    r = score_policy(s, seeds, baselines=bl)
    row[label], row[f"{label}_ci"] = r.score, [r.ci_low, r.ci_high]
    return r


def _budget_sweep(name: str, title: str, scenario: str, beta: float, Ds, cfg: RunConfig) -> Result:
    budgets = (1.0, 2.0) if cfg.quick else BUDGETS
    labels = ["beta"] + [f"K{k:g}" for k in budgets]
    res = Result(name, title, ["D", "prior", *labels])
    seeds = seeds_of(cfg)
    base = load_scenario(scenario).with_overrides(beta=beta)
    bl = baseline_utilities(base, seeds)
    best: dict[tuple[int, str], tuple[str, Score]] = {}
    for D in tqdm(Ds, desc=name, file=sys.stderr):
        for prior in (UNIFORM, INFORMED):
            row: dict[str, Any] = {"D": D, "prior": prior.split(":")[0]}
            s = base.with_overrides(num_samples=D, prior=prior)
            fixed = _score(s, seeds, bl, row, "beta")
            top = None
            for k, label in zip(budgets, labels[1:], strict=True):
                r = _score(s.with_overrides(kl_budget_bits=k), seeds, bl, row, label)
                if top is None or r.score > top[1].score:
                    top = (label, r)
            best[(D, row["prior"])] = (top[0], top[1])
            row["best_budget"] = top[0]
            res.rows.append(row)
            label, r = top
            res.claims.append(
                Claim(
                    f"D = {D}, {row['prior']}: the best budget ({label} bits) scores higher than "
                    f"the paper's beta {beta:g}",
                    "- (the paper sets beta by hand)",
                    f"{r.estimate:.2f} vs {fixed.estimate:.2f}",
                    compare(r.estimate, fixed.estimate),
                    kind="ours",
                )
            )
    for prior, out in (("informed", name), ("uniform", f"{name}-uniform")):
        sub = [r for r in res.rows if r["prior"] == prior]
        plot_lines(
            Result(out, f"{title}, {prior}", res.columns, sub),
            "D",
            labels,
            cfg,
            xlabel="samples D",
            logx=max(Ds) / min(Ds) > 10,
        )
    return res


def a1_budget(cfg: RunConfig) -> Result:
    """A1 (one agent, Env1) with an information budget of 0.5-4 bits beside beta = 0.03."""
    Ds = (10,) if cfg.quick else (5, 10, 20, 30)
    return _budget_sweep(
        "A1-budget", "One agent in Env1: information budgets against beta 0.03", "env1", 0.03,
        Ds, cfg,
    )  # fmt: skip


def b1_budget(cfg: RunConfig) -> Result:
    """B1 (five agents, Env1) with an information budget of 0.5-4 bits beside beta = 0.1."""
    Ds = (25,) if cfg.quick else (25, 100, 400)
    return _budget_sweep(
        "B1-budget", "Five agents in Env1: information budgets against beta 0.1", "env1-team",
        0.1, Ds, cfg,
    )  # fmt: skip


def a3_auto(cfg: RunConfig) -> Result:
    """A3 in every world: the informed prior with sigma=auto beside the hand-tuned spreads."""
    sigmas = (0.1, 0.5, 1.0) if cfg.quick else (0.05, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5)
    worlds = ("env1",) if cfg.quick else ("env1", "env2", "env3")
    res = Result(
        "A3-auto",
        "The informed prior's spread: sigma=auto against hand-tuned sigmas (D = 10, beta 0.03)",
        ["world", *(f"s{s:g}" for s in sigmas), "auto", "best_sigma"],
    )
    seeds = seeds_of(cfg)
    for env in tqdm(worlds, desc="A3-auto", file=sys.stderr):
        base = load_scenario(env).with_overrides(beta=0.03, num_samples=10)
        bl = baseline_utilities(base, seeds)
        row: dict[str, Any] = {"world": env}
        scores = {
            s: _score(base.with_overrides(prior=f"informed:sigma={s}"), seeds, bl, row, f"s{s:g}")
            for s in sigmas
        }
        auto = _score(base.with_overrides(prior="informed:sigma=auto"), seeds, bl, row, "auto")
        top = max(scores, key=lambda s: scores[s].score)
        row["best_sigma"] = top
        res.rows.append(row)
        b = scores[top]
        res.claims.append(
            Claim(
                f"{env}: sigma=auto scores higher than the best hand-tuned spread (sigma {top:g})",
                "- (the paper tunes sigma by hand)",
                f"auto {auto.estimate:.2f} vs sigma {top:g} {b.estimate:.2f}",
                compare(auto.estimate, b.estimate),
                kind="ours",
            )
        )
    plot_bars(res, "world", [*(f"s{s:g}" for s in sigmas), "auto"], cfg)
    return res
