"""Measurements behind docs/informed-prior.md: Informed-BR against Uniform-BR over D in env1,
and the residual mean against Algorithm 1 taken literally.

    python -m experiments.prior_checks            # 10 seeds, about a minute
    python -m experiments.prior_checks --seeds 3  # quicker look

Paper settings for one agent (§V-B): beta = 0.03, sigma = 0.5, T = 80. Scores are the
normalized score of `experiments.score` with their 95% bootstrap intervals.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from experiments.score import baseline_utilities, fly, score_policy
from scenario.files import load_scenario
from scenario.groundtruth import World, evaluate_trajectory


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=10, help="seeded episodes per point")
    args = ap.parse_args(argv)
    if args.seeds < 2:
        ap.error("--seeds must be >= 2")
    seeds = list(range(args.seeds))
    envs = ("env1", "env2")
    bar = tqdm(total=4 * 2 + len(envs) * 2 * 2, desc="prior checks", file=sys.stderr)
    base = load_scenario("env1").with_overrides(beta=0.03)
    bl = baseline_utilities(base, seeds)
    print("Informed-BR vs Uniform-BR, env1, beta 0.03, sigma 0.5")
    print(f"{'D':>4} {'uniform':>22} {'informed':>22}")
    for D in (5, 10, 20, 30):
        out = []
        for prior in ("uniform", "informed:sigma=0.5"):
            r = score_policy(base.with_overrides(num_samples=D, prior=prior), seeds, baselines=bl)
            out.append(f"{r.score:.3f} [{r.ci_low:.2f}, {r.ci_high:.2f}]")
            bar.update(1)
        print(f"{D:>4} {out[0]:>22} {out[1]:>22}")
    print("\nMean update with the informed prior (sigma 0.5, beta 0.03)")
    print(f"{'world':<6} {'D':>4} {'mean update':<10} {'score':>22} {'collision steps/run':>20}")
    for env in envs:
        s0 = load_scenario(env).with_overrides(beta=0.03)
        bl_env = baseline_utilities(s0, seeds)
        world = World(s0.obstacles, s0.drone_radius_m)
        for D in (10, 30):
            s = s0.with_overrides(num_samples=D, prior="informed:sigma=0.5")
            for mode in ("residual", "literal"):
                r = score_policy(s, seeds, baselines=bl_env, mean_update=mode)
                coll = np.mean(
                    [
                        evaluate_trajectory(
                            world, fly(s, sd, mean_update=mode), s.goals()
                        ).collision_steps.sum()
                        for sd in seeds
                    ]
                )
                score = f"{r.score:.3f} [{r.ci_low:.2f}, {r.ci_high:.2f}]"
                print(f"{env:<6} {D:>4} {mode:<10} {score:>22} {coll:>20.1f}")
                bar.update(1)
    bar.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
