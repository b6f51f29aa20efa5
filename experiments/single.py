"""Part A of the paper (§V): one agent. The sample budget (A1), the worlds (A2), the noise
spread (A3), and the plans over the first updates (Fig. 4, `snapshots`)."""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from agent.planner.best_response import AgentProblem, best_response, plan_rollout
from agent.planner.seeds import agent_rng
from agent.planner.utility import trajectory_utility
from agent.priors.spec import parse_prior_spec
from experiments.common import (
    INFORMED,
    UNIFORM,
    Claim,
    Result,
    RunConfig,
    seeds_of,
    uniform_vs_informed,
)
from experiments.plots import plot_bars, plot_lines
from experiments.score import baseline_utilities, score_policy
from scenario.files import load_scenario


def a1(cfg: RunConfig) -> Result:
    """One agent in Env1: the score against the sample budget D (the paper's panel A1)."""
    res = Result(
        "A1",
        "One agent in Env1: score against D (beta 0.03, sigma 0.5)",
        ["D", "uniform", "informed"],
    )
    seeds = seeds_of(cfg)
    base = load_scenario("env1").with_overrides(beta=0.03)
    bl = baseline_utilities(base, seeds)
    Ds = (5, 10, 20) if cfg.quick else (5, 10, 15, 20, 25, 30)
    scores = {}
    for D in tqdm(Ds, desc="A1", file=sys.stderr):
        scores[D] = uniform_vs_informed(base.with_overrides(num_samples=D), seeds, bl, D=D)
        res.rows.append(scores[D])
    u10, i10 = scores[10]["uniform"], scores[10]["informed"]
    res.claims.append(
        Claim(
            "Informed-BR beats Uniform-BR at D = 10",
            "0.84 vs below 0.84",
            f"{i10:.2f} vs {u10:.2f}",
            i10 > u10,
        )
    )
    first_u = next((D for D in Ds if scores[D]["uniform"] >= i10), None)
    res.claims.append(
        Claim(
            "Uniform-BR needs more samples than Informed-BR's 10 to score as well",
            "more than 20",
            f"{'>' + str(Ds[-1]) if first_u is None else first_u}",
            first_u is None or first_u > 10,
        )
    )
    plot_lines(res, "D", ["uniform", "informed"], cfg, xlabel="samples D")
    return res


def a2(cfg: RunConfig) -> Result:
    """One agent in each of Env1-Env3 at D = 30 (panel A2)."""
    res = Result("A2", "One agent across Env1-Env3 at D = 30", ["world", "uniform", "informed"])
    seeds = seeds_of(cfg)
    held = []
    for env in tqdm(("env1", "env2", "env3"), desc="A2", file=sys.stderr):
        base = load_scenario(env).with_overrides(beta=0.03, num_samples=30)
        bl = baseline_utilities(base, seeds)
        res.rows.append(uniform_vs_informed(base, seeds, bl, world=env))
        held.append(res.rows[-1]["informed"] >= res.rows[-1]["uniform"])
    res.claims.append(
        Claim(
            "Informed-BR outperforms Uniform-BR in every world at D = 30",
            "yes, in all three",
            ", ".join(f"{r['world']} {r['informed']:.2f} vs {r['uniform']:.2f}" for r in res.rows),
            all(held),
        )
    )
    plot_bars(res, "world", ["uniform", "informed"], cfg)
    return res


def a3(cfg: RunConfig) -> Result:
    """Informed-BR against the exploration noise spread sigma (panel A3)."""
    res = Result(
        "A3",
        "Informed-BR against the exploration noise's spread sigma (Env3, D = 10)",
        ["sigma", "informed"],
    )
    seeds = seeds_of(cfg)
    base = load_scenario("env3").with_overrides(beta=0.03, num_samples=10)
    bl = baseline_utilities(base, seeds)
    sigmas = (0.05, 0.5, 1.5) if cfg.quick else (0.05, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5)
    for s in tqdm(sigmas, desc="A3", file=sys.stderr):
        r = score_policy(base.with_overrides(prior=f"informed:sigma={s}"), seeds, baselines=bl)
        res.rows.append({"sigma": s, "informed": r.score, "informed_ci": [r.ci_low, r.ci_high]})
    by = {r["sigma"]: r["informed"] for r in res.rows}
    best = max(by, key=by.get)
    res.claims.append(
        Claim(
            "The noise spread matters: a middle sigma beats the extremes",
            "sigma = 0.5 chosen",
            f"best sigma {best:g} ({by[best]:.2f}); 0.05: {by[0.05]:.2f}, 0.5: {by[0.5]:.2f}, "
            f"1.5: {by[1.5]:.2f}",
            by[0.5] > by[0.05] and by[0.5] > by[1.5],
        )
    )
    plot_lines(res, "sigma", ["informed"], cfg, xlabel="sigma [m/s]")
    return res


def snapshots(cfg: RunConfig) -> Result:
    """The plan after each of the first five updates at the start of Env1, D = 5 (paper Fig. 4)."""
    res = Result(
        "snapshots",
        "Plans over the first 5 updates, D = 5, Env1",
        ["prior", "update", "utility", "end_distance_m"],
    )
    s = load_scenario("env1").with_overrides(beta=0.03)
    a = s.agents[0]
    fig, axes = plt.subplots(2, 5, figsize=(16, 6.5), sharex=True, sharey=True)
    utilities = {}
    for row, spec in enumerate((INFORMED, UNIFORM)):
        prior = parse_prior_spec(spec).load()
        problem = AgentProblem(
            x0=a.start, goal=a.goal, obstacles=s.obstacles, limits=s.limits, weights=s.weights
        )
        rng = agent_rng(0, a.id, 0)
        A = np.zeros((s.episode.horizon_steps, 3))
        for n in range(5):
            A = best_response(A, problem, prior, a.beta, 5, rng).A_bar
            _, pos = plan_rollout(a.start, A, prior, a.goal, s.limits)
            U = float(trajectory_utility(pos, a.goal, s.obstacles, s.weights))
            utilities[(spec, n)] = U
            res.rows.append(
                {
                    "prior": spec.split(":")[0],
                    "update": n + 1,
                    "utility": U,
                    "end_distance_m": float(np.linalg.norm(pos[-1] - a.goal)),
                }
            )
            ax = axes[row, n]
            for cx, cy, _, r in s.obstacles.spheres:
                ax.add_patch(plt.Circle((cx, cy), r, color="0.7"))
            p = np.vstack([a.start, pos])
            ax.plot(p[:, 0], p[:, 1], "-o", ms=2, color="C1" if row else "C0")
            ax.plot(*a.goal[:2], "*", ms=12, color="k")
            ax.set_title(f"{spec.split(':')[0]}, update {n + 1}", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlim(0, 10)
            ax.set_ylim(0, 10)
    fig.suptitle(
        "Plans after each of the first five updates (D = 5; top: Informed-BR, bottom: Uniform-BR)"
    )
    fig.tight_layout()
    cfg.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(cfg.out / "snapshots.png", dpi=100)
    plt.close(fig)
    inf5, uni5 = utilities[(INFORMED, 4)], utilities[(UNIFORM, 4)]
    res.claims.append(
        Claim(
            "With 5 samples the informed plan is satisfactory after 5 updates, "
            "the uniform one is not",
            "Fig. 4",
            f"utility after 5 updates {inf5:.0f} vs {uni5:.0f}",
            inf5 > uni5,
        )
    )
    return res
