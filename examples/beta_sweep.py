"""A sweep of beta over runs, each run's summary a row of a CSV.

    python examples/beta_sweep.py [--scenario swap-gap] [--betas 0.03 0.3 3] [--seeds 0 1]
                                  [--out beta-sweep.csv]

Each (beta, seed) is one distributed run (`Team.launch`, one process per drone); the CSV has a
row per agent per run: beta, seed, the agent, whether it reached its goal, its collision steps,
its minimum clearance, its time to the goal and its utility.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from coordinator import Team
from scenario.overrides import Overrides

COLUMNS = ["beta", "seed", "agent", "prior", "reached_goal", "collisions", "min_clearance_m",
           "time_to_goal_s", "utility", "success"]  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="swap-gap")
    ap.add_argument("--betas", type=float, nargs="+", default=[0.03, 0.3, 3.0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--steps", type=int, default=None, help="at most this many steps a run")
    ap.add_argument("--out", type=Path, default=Path("beta-sweep.csv"))
    args = ap.parse_args()

    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for beta in args.betas:
            for seed in args.seeds:
                ov = Overrides(beta=beta, seed=seed, steps=args.steps)
                with Team.launch(args.scenario, overrides=ov) as team:
                    summary = team.summary(timeout_s=300)
                for a in summary.agents:
                    w.writerow([beta, seed, a.id, a.prior, a.reached_goal, a.collisions,
                                a.min_clearance_m, a.time_to_goal_s, a.utility,
                                summary.success])  # fmt: skip
                print(f"beta {beta:g} seed {seed}: success {summary.success}", flush=True)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
