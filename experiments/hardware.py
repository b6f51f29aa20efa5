"""The paper's hardware tasks (§VI), flown in simulation: the window swap and the passage."""

from __future__ import annotations

import sys

import numpy as np
from tqdm import tqdm

from experiments.common import Claim, Result, RunConfig, seeds_of
from experiments.plots import plot_run
from experiments.score import fly
from scenario.files import load_scenario
from scenario.groundtruth import World, evaluate_trajectory


def swap_gap(cfg: RunConfig) -> Result:
    """Two drones swap through a one-drone window: informed cf1 against uniform cf2 (paper §VI)."""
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
    seeds = seeds_of(cfg)
    for sd in tqdm(seeds, desc="swap-gap", file=sys.stderr):
        pos = fly(s, sd)
        if sd == seeds[0]:
            plot_run(s, pos, res, cfg, "cf1 informed, cf2 uniform")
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
    """Two groups through a narrow passage at a low budget (paper §VI)."""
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
    for sd in tqdm(seeds_of(cfg), desc="passage", file=sys.stderr):
        pos = fly(s, sd)
        if sd == 0:
            plot_run(s, pos, res, cfg, "cf1-cf3 uniform, cf4-cf5 informed")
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
