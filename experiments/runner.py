"""The paper's experiments (§V, §VI), each one command away.

    python -m experiments run A1            # one experiment, full size
    python -m experiments run all           # every experiment (about 15 minutes on 2 cores)
    python -m experiments run all --quick   # reduced sizes, under a minute; checks the claims
    python -m experiments list

Each experiment writes ``<out>/<name>.csv`` and ``<out>/<name>.png`` (default ``<out>`` is
``experiments/out``), prints its table, and checks the direction of the paper's claims. A full run
also rewrites its section of docs/results.md, with our numbers beside the paper's. The exit code
is 1 when a claim's direction does not hold.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from agent.planner.best_response import AgentProblem, best_response, plan_rollout
from agent.planner.seeds import agent_rng
from agent.priors.spec import parse_prior_spec
from experiments.score import EXPERT_SAMPLES, baseline_utilities, fly, run_utility, score_policy
from scenario.files import Scenario, load_scenario
from scenario.groundtruth import World, evaluate_trajectory

INFORMED = "informed:sigma=0.5"
UNIFORM = "uniform"
RESULTS_MD = Path(__file__).resolve().parents[1] / "docs" / "results.md"


@dataclass(frozen=True)
class RunConfig:
    """How big to run: ``quick`` shrinks every sweep; ``seeds`` seeded episodes per point."""

    quick: bool = False
    seeds: int = 10
    out: Path = Path("experiments/out")


@dataclass
class Claim:
    """One of the paper's claims: what the paper says, what we measured, whether it holds."""

    text: str
    paper: str
    ours: str
    holds: bool


@dataclass
class Result:
    name: str
    title: str
    columns: list[str]
    rows: list[dict[str, Any]] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    seconds: float = 0.0


def with_priors(s: Scenario, priors: dict[int, str]) -> Scenario:
    """``s`` with the priors of the given agent indices replaced."""
    agents = list(s.agents)
    for i, spec in priors.items():
        agents[i] = dataclasses.replace(agents[i], prior=parse_prior_spec(spec))
    return dataclasses.replace(s, agents=tuple(agents))


def _uniform_vs_informed(base: Scenario, seeds: list[int], baselines, **row: Any) -> dict[str, Any]:
    """``row`` plus the scores (and 95% intervals) of ``base`` flown with each prior."""
    for label, spec in (("uniform", UNIFORM), ("informed", INFORMED)):
        r = score_policy(base.with_overrides(prior=spec), seeds, baselines=baselines)
        row[label], row[f"{label}_ci"] = r.score, [r.ci_low, r.ci_high]
    return row


def _seeds(cfg: RunConfig) -> list[int]:
    return list(range(cfg.seeds))


# --- A: one agent --------------------------------------------------------------------------------


def a1(cfg: RunConfig) -> Result:
    res = Result(
        "A1",
        "One agent in Env1: score against D (beta 0.03, sigma 0.5)",
        ["D", "uniform", "informed"],
    )
    seeds = _seeds(cfg)
    base = load_scenario("env1").with_overrides(beta=0.03)
    bl = baseline_utilities(base, seeds)
    Ds = (5, 10, 20) if cfg.quick else (5, 10, 15, 20, 25, 30)
    scores = {}
    for D in tqdm(Ds, desc="A1", file=sys.stderr):
        scores[D] = _uniform_vs_informed(base.with_overrides(num_samples=D), seeds, bl, D=D)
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
    _plot_lines(res, "D", ["uniform", "informed"], cfg, xlabel="samples D")
    return res


def a2(cfg: RunConfig) -> Result:
    res = Result("A2", "One agent across Env1-Env3 at D = 30", ["world", "uniform", "informed"])
    seeds = _seeds(cfg)
    held = []
    for env in tqdm(("env1", "env2", "env3"), desc="A2", file=sys.stderr):
        base = load_scenario(env).with_overrides(beta=0.03, num_samples=30)
        bl = baseline_utilities(base, seeds)
        res.rows.append(_uniform_vs_informed(base, seeds, bl, world=env))
        held.append(res.rows[-1]["informed"] >= res.rows[-1]["uniform"])
    res.claims.append(
        Claim(
            "Informed-BR outperforms Uniform-BR in every world at D = 30",
            "yes, in all three",
            ", ".join(f"{r['world']} {r['informed']:.2f} vs {r['uniform']:.2f}" for r in res.rows),
            all(held),
        )
    )
    _plot_bars(res, "world", ["uniform", "informed"], cfg)
    return res


def a3(cfg: RunConfig) -> Result:
    res = Result(
        "A3",
        "Informed-BR against the exploration noise's spread sigma (Env3, D = 10)",
        ["sigma", "informed"],
    )
    seeds = _seeds(cfg)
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
    _plot_lines(res, "sigma", ["informed"], cfg, xlabel="sigma [m/s]")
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
            from agent.planner.utility import trajectory_utility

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


# --- B: five agents ------------------------------------------------------------------------------


def b1(cfg: RunConfig) -> Result:
    res = Result(
        "B1", "Five agents in Env1: score against D (beta 0.1)", ["D", "uniform", "informed"]
    )
    seeds = _seeds(cfg)
    base = load_scenario("env1-team").with_overrides(beta=0.1)
    bl = baseline_utilities(base, seeds)
    Ds = (25, 400) if cfg.quick else (25, 50, 100, 200, 400)
    for D in tqdm(Ds, desc="B1", file=sys.stderr):
        res.rows.append(_uniform_vs_informed(base.with_overrides(num_samples=D), seeds, bl, D=D))
    last = res.rows[-1]
    res.claims.append(
        Claim(
            "At D = 400 five informed agents outscore five uniform ones",
            "about 0.80 vs about 0.40",
            f"{last['informed']:.2f} vs {last['uniform']:.2f}",
            last["informed"] > last["uniform"],
        )
    )
    _plot_lines(res, "D", ["uniform", "informed"], cfg, xlabel="samples D", logx=True)
    return res


def b2(cfg: RunConfig) -> Result:
    res = Result("B2", "Five agents across Env1-Env3 at D = 400", ["world", "uniform", "informed"])
    seeds = _seeds(cfg)[: max(2, cfg.seeds // (2 if cfg.quick else 1))]
    held = []
    for env in tqdm(("env1", "env2", "env3"), desc="B2", file=sys.stderr):
        base = load_scenario(f"{env}-team").with_overrides(beta=0.1, num_samples=400)
        bl = baseline_utilities(base, seeds)
        res.rows.append(_uniform_vs_informed(base, seeds, bl, world=env))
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
    _plot_bars(res, "world", ["uniform", "informed"], cfg)
    return res


def b3(cfg: RunConfig) -> Result:
    res = Result(
        "B3",
        "k of 5 Uniform-BR agents replaced by Informed-BR ones (Env1, D = 100)",
        ["k", "group", "informed_subgroup", "uniform_subgroup"],
    )
    seeds = _seeds(cfg)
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
            from experiments.score import normalized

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
    _plot_lines(
        res,
        "k",
        ["group", "informed_subgroup", "uniform_subgroup"],
        cfg,
        xlabel="informed agents k",
    )
    return res


# --- the hardware tasks, in simulation -----------------------------------------------------------


def swap_gap(cfg: RunConfig) -> Result:
    res = Result(
        "swap-gap",
        "Swap through a one-drone window: informed cf1 against uniform cf2 (D = 200)",
        [
            "seed",
            "cf1_informed_through_window",
            "cf2_uniform_through_window",
            "cf1_time_s",
            "cf2_time_s",
            "collisions",
        ],
    )
    s = load_scenario("swap-gap")
    world = World(s.obstacles, s.drone_radius_m)
    seeds = _seeds(cfg)
    for sd in tqdm(seeds, desc="swap-gap", file=sys.stderr):
        pos = fly(s, sd)
        if sd == seeds[0]:
            _plot_run(s, pos, res, cfg, "cf1 informed, cf2 uniform")
        through = []
        for i in range(2):  # crossed x = 4 inside the window's y span?
            p = pos[:, i]
            k = int(np.argmax(np.diff(np.sign(p[:, 0] - 4.0)) != 0))
            through.append(bool(2.55 <= p[k, 1] <= 3.45 and 1.05 <= p[k, 2] <= 1.95))
        d = np.linalg.norm(pos - s.goals()[None], axis=-1) <= s.episode.goal_tolerance_m
        times = [
            float(np.argmax(d[:, i])) * s.limits.dt_s if d[:, i].any() else None for i in range(2)
        ]
        m = evaluate_trajectory(world, pos, s.goals())
        res.rows.append(
            {
                "seed": sd,
                "cf1_informed_through_window": through[0],
                "cf2_uniform_through_window": through[1],
                "cf1_time_s": times[0],
                "cf2_time_s": times[1],
                "collisions": int(m.collision_steps.sum()),
            }
        )
    faster = sum(
        1
        for r in res.rows
        if r["cf1_time_s"] is not None
        and (r["cf2_time_s"] is None or r["cf1_time_s"] < r["cf2_time_s"])
    )
    through = sum(r["cf1_informed_through_window"] for r in res.rows)
    res.claims.append(
        Claim(
            "The informed drone takes the gap",
            "it takes the shortest path through the gap",
            f"through the window in {through}/{len(seeds)} runs",
            through > len(seeds) / 2,
        )
    )
    res.claims.append(
        Claim(
            "The uniform drone yields or detours and arrives later",
            "it takes a longer route",
            f"informed first in {faster}/{len(seeds)} runs",
            faster > len(seeds) / 2,
        )
    )
    res.claims.append(
        Claim(
            "No collisions",
            "-",
            f"{sum(r['collisions'] for r in res.rows)} collision steps",
            all(r["collisions"] == 0 for r in res.rows),
        )
    )
    return res


def passage(cfg: RunConfig) -> Result:
    res = Result(
        "passage",
        "Two groups through a narrow passage at a low budget (D = 30)",
        ["seed", "uniform_group_at_goal", "informed_group_at_goal", "collisions"],
    )
    s = load_scenario("passage").with_overrides(num_samples=30)
    world = World(s.obstacles, s.drone_radius_m)
    groups = {
        g: [i for i, a in enumerate(s.agents) if a.group == g] for g in ("group-1", "group-2")
    }
    for sd in tqdm(_seeds(cfg), desc="passage", file=sys.stderr):
        pos = fly(s, sd)
        if sd == 0:
            _plot_run(s, pos, res, cfg, "cf1-cf3 uniform, cf4-cf5 informed")
        at = (
            np.linalg.norm(pos - s.goals()[None], axis=-1).min(axis=0) <= s.episode.goal_tolerance_m
        )
        m = evaluate_trajectory(world, pos, s.goals())
        res.rows.append(
            {
                "seed": sd,
                "uniform_group_at_goal": float(at[groups["group-1"]].mean()),
                "informed_group_at_goal": float(at[groups["group-2"]].mean()),
                "collisions": int(m.collision_steps.sum()),
            }
        )
    u = np.mean([r["uniform_group_at_goal"] for r in res.rows])
    i = np.mean([r["informed_group_at_goal"] for r in res.rows])
    res.claims.append(
        Claim(
            "At a low budget the informed group gets through, the uniform group does not",
            "uniform fails, informed succeeds",
            f"share at the goal: informed {i:.2f}, uniform {u:.2f}",
            i > u,
        )
    )
    return res


EXPERIMENTS: dict[str, Callable[[RunConfig], Result]] = {
    "A1": a1,
    "A2": a2,
    "A3": a3,
    "snapshots": snapshots,
    "B1": b1,
    "B2": b2,
    "B3": b3,
    "swap-gap": swap_gap,
    "passage": passage,
}


# --- output --------------------------------------------------------------------------------------


def _plot_lines(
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


def _plot_run(s: Scenario, pos: np.ndarray, res: Result, cfg: RunConfig, what: str) -> None:
    from coordinator.plot import plot_trajectories

    cfg.out.mkdir(parents=True, exist_ok=True)
    labels = [f"{a.id} ({str(a.prior).split(':')[0]})" for a in s.agents]
    plot_trajectories(
        s, pos, cfg.out / f"{res.name}.png", title=f"{res.name}, seed 0: {what}", labels=labels
    )


def _plot_bars(res: Result, x: str, ys: Sequence[str], cfg: RunConfig) -> None:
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


def write_csv(res: Result, cfg: RunConfig) -> Path:
    cfg.out.mkdir(parents=True, exist_ok=True)
    path = cfg.out / f"{res.name}.csv"
    keys = list(dict.fromkeys(k for r in res.rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in res.rows:
            w.writerow({k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()})
    return path


def format_result(res: Result) -> str:
    def cell(v):
        if isinstance(v, float):
            return f"{v:.3f}"
        return "-" if v is None else str(v)

    lines = [
        f"## {res.name}: {res.title}",
        "",
        "| " + " | ".join(res.columns) + " |",
        "|" + "---|" * len(res.columns),
    ]
    for r in res.rows:
        lines.append("| " + " | ".join(cell(r.get(c)) for c in res.columns) + " |")
    lines += ["", "| claim | paper | ours | holds |", "|---|---|---|---|"]
    for c in res.claims:
        lines.append(f"| {c.text} | {c.paper} | {c.ours} | {'yes' if c.holds else '**no**'} |")
    return "\n".join(lines)


def update_results_md(res: Result, cfg: RunConfig) -> None:
    """Rewrite this experiment's section of docs/results.md (between its markers)."""
    text = RESULTS_MD.read_text() if RESULTS_MD.exists() else "# Results\n"
    body = (
        f"<!-- {res.name} -->\n{format_result(res)}\n\n"
        f"Seeds 0-{cfg.seeds - 1}; {res.seconds:.0f} s; `python -m experiments run {res.name}`; "
        f"CSV and plot: `experiments/out/{res.name}.csv`, `.png`.\n<!-- /{res.name} -->"
    )
    pattern = re.compile(rf"<!-- {re.escape(res.name)} -->.*?<!-- /{re.escape(res.name)} -->", re.S)
    text = (
        pattern.sub(lambda _: body, text)
        if pattern.search(text)
        else text.rstrip() + "\n\n" + body + "\n"
    )
    RESULTS_MD.write_text(text)


def run(names: Sequence[str], cfg: RunConfig, *, update_docs: bool) -> list[Result]:
    results = []
    for name in names:
        t0 = time.monotonic()
        res = EXPERIMENTS[name](cfg)
        res.seconds = time.monotonic() - t0
        write_csv(res, cfg)
        if update_docs:
            update_results_md(res, cfg)
        print(format_result(res), end="\n\n", flush=True)
        results.append(res)
    return results


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m experiments",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run experiments")
    r.add_argument(
        "names", nargs="+", metavar="NAME", help=f"any of {', '.join(EXPERIMENTS)}, or all"
    )
    r.add_argument(
        "--quick", action="store_true", help="reduced sizes (CI); does not touch docs/results.md"
    )
    r.add_argument("--seeds", type=int, help="seeded episodes per point (default 10, quick 3)")
    r.add_argument(
        "--out", type=Path, default=Path("experiments/out"), help="where CSV and PNG files go"
    )
    sub.add_parser("list", help="list the experiments")
    args = ap.parse_args(argv)
    if args.command == "list":
        for name, fn in EXPERIMENTS.items():
            print(f"{name:<10} {fn.__doc__.strip().splitlines()[0] if fn.__doc__ else ''}")
        return 0
    names = list(EXPERIMENTS) if args.names == ["all"] else args.names
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        ap.error(f"unknown experiment {unknown[0]!r}; choose from {', '.join(EXPERIMENTS)} or all")
    seeds = args.seeds if args.seeds is not None else (3 if args.quick else 10)
    if seeds < 2:
        ap.error("--seeds must be >= 2")
    cfg = RunConfig(quick=args.quick, seeds=seeds, out=args.out)
    t0 = time.monotonic()
    results = run(names, cfg, update_docs=not args.quick)
    failed = [(r.name, c.text) for r in results for c in r.claims if not c.holds]
    n_claims = sum(len(r.claims) for r in results)
    print(
        f"{len(results)} experiments in {time.monotonic() - t0:.0f} s (expert: uniform prior, "
        f"D = {EXPERT_SAMPLES}); {n_claims - len(failed)} of {n_claims} claims hold"
    )
    for name, text in failed:
        print(f"  does not hold: {name}: {text}")
    return 1 if failed else 0
