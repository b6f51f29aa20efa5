"""Swap a drone's prior mid-flight, then read the outcome: the README's example as a script.

    python examples/prior_swap.py [--scenario swap-gap] [--at-s 10]

Launches the scenario (one process per drone, on a free loopback port), waits until every agent
plans, swaps cf2's prior to the shipped informed policy ``--at-s`` seconds after that, waits
until every drone is at its goal, and prints each drone's result. Exit 0 when the run succeeded.
"""

from __future__ import annotations

import argparse
import sys
import time

from coordinator import Team


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="swap-gap")
    ap.add_argument("--at-s", type=float, default=10.0, help="when to swap, after planning starts")
    ap.add_argument("--timeout-s", type=float, default=120.0)
    args = ap.parse_args()

    with Team.launch(args.scenario) as team:
        team.wait_until(lambda s: all(a.state == "planning" for a in s.agents), timeout_s=60)
        time.sleep(args.at_s)
        team["cf2"].set_prior("informed:sigma=0.3")
        team.wait_until(lambda s: all(a.at_goal for a in s.agents), timeout_s=args.timeout_s)
        summary = team.summary(timeout_s=60)
    for a in summary.agents:
        print(f"{a.id}: {a.prior}, at goal {a.reached_goal}, {a.collisions} collision steps")
    return 0 if summary.success else 1


if __name__ == "__main__":
    sys.exit(main())
