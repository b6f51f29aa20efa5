"""Benchmark what choosing beta from an information budget adds to one best-response update.

The same problem as `benchmarks/planner.py`'s main case (one agent, D = 400, H = 20, 5 agents'
worth of peers, 20 spheres, the uniform prior): `best_response` with a fixed beta against
`agent.planner.budget.best_response_with_budget`, which computes the same D utilities and then
root-finds the beta whose weights spend K bits. The fixed beta is the one the budget settles on
for this problem, so both sides weigh alike (numpy's exp is slower where weights underflow, which
would otherwise favour the side with the smaller beta). Every call updates the same mean from the
same problem (only the generator advances), so the two sides differ only in how beta is chosen.
They are timed in alternating blocks in one run (by default blocks of one call, so every
budgeted call sits next to a fixed one) and the table reports the ratio of the medians and the
median added time of adjacent pairs; the goal is at most 10% added (ratio <= 1.10).

Two budget variants: ``cold`` (the root find starts from its second-order guess every update)
and ``warm`` (it starts from the previous update's beta, as an agent that keeps its beta does).
The root find alone, on one update's utilities, is timed too.

    python benchmarks/budget.py            # table
    python benchmarks/budget.py --json     # one JSON object
    python benchmarks/budget.py --quick    # fewer repetitions
    python benchmarks/budget.py --block 50 # blocks of 50 calls, as benchmarks/planner.py
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.planner import best_response
from agent.planner.budget import best_response_with_budget, beta_for_budget
from agent.priors import UniformPrior
from benchmarks.planner import MAIN, Case, make_problem

BUDGETS_BITS = (0.5, 1.0, 2.0, 4.0)


def fixed(case: Case, beta: float) -> Callable[[], None]:
    problem, A_bar = make_problem(case)
    prior = UniformPrior()
    rng = np.random.default_rng(1)
    state = {}

    def step() -> None:
        state["res"] = best_response(A_bar, problem, prior, beta, case.D, rng)

    return step


def budgeted(case: Case, budget_bits: float, warm: bool) -> Callable[[], None]:
    problem, A_bar = make_problem(case)
    prior = UniformPrior()
    rng = np.random.default_rng(1)
    state = {"beta": None}

    def step() -> None:
        res = best_response_with_budget(
            A_bar, problem, prior, budget_bits, case.D, rng, beta_init=state["beta"]
        )
        state["res"] = res
        if warm:
            state["beta"] = res.beta

    return step


def budget_stats(case: Case, budget_bits: float, warm: bool, n: int) -> dict[str, float]:
    """Untimed: mean passes, mean KL spent [bits] and median beta over n updates."""
    problem, A_bar = make_problem(case)
    prior, rng, beta = UniformPrior(), np.random.default_rng(1), None
    passes, kl, betas = [], [], []
    for _ in range(n):
        res = best_response_with_budget(
            A_bar, problem, prior, budget_bits, case.D, rng, beta_init=beta
        )
        beta = res.beta if warm else None
        passes.append(res.passes)
        kl.append(res.kl_bits)
        betas.append(res.beta)
    return {
        "passes": float(np.mean(passes)),
        "kl_bits": float(np.mean(kl)),
        "beta": float(np.median(betas)),
    }


def root_find_us(case: Case, budget_bits: float, reps: int) -> float:
    """Median microseconds of `beta_for_budget` alone (cold) on one update's utilities."""
    problem, A_bar = make_problem(case)
    res = best_response(A_bar, problem, UniformPrior(), 0.0, case.D, np.random.default_rng(1))
    U = res.utilities
    for _ in range(20):
        beta_for_budget(U, budget_bits)
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        beta_for_budget(U, budget_bits)
        t.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(t)


def time_interleaved(
    fns: dict[str, Callable[[], None]], block: int, rounds: int
) -> dict[str, list[float]]:
    """Seconds per call of each function, run in turn in blocks of ``block`` calls, ``rounds``
    times. Blocks of one call put every budgeted call next to a fixed one, so a paired
    difference sees the same machine state (these 2-core machines drift by tens of percent)."""
    for f in fns.values():  # warm-up: JIT compilation, allocator, caches
        for _ in range(20):
            f()
    samples: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for name, f in fns.items():
            for _ in range(block):
                t0 = time.perf_counter()
                f()
                samples[name].append(time.perf_counter() - t0)
    return samples


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    ap.add_argument("--block", type=int, default=1, help="calls per block (default 1)")
    args = ap.parse_args(argv)
    if args.block < 1:
        ap.error(f"--block must be >= 1, got {args.block}")
    rounds = max(1, (300 if args.quick else 2000) // args.block)
    case = MAIN
    rows = []
    for K in BUDGETS_BITS:
        # The fixed side uses the beta the budget settles on for this problem, so that both
        # sides exponentiate the same range of log-weights (numpy's exp is slower where weights
        # underflow, which would otherwise favour whichever side has the smaller beta).
        cold = budget_stats(case, K, warm=False, n=200)
        warm = budget_stats(case, K, warm=True, n=200)
        beta_K = warm["beta"]
        t = time_interleaved(
            {
                "fixed": fixed(case, beta_K),
                "cold": budgeted(case, K, warm=False),
                "warm": budgeted(case, K, warm=True),
            },
            args.block,
            rounds,
        )
        ms = {k: 1e3 * statistics.median(v) for k, v in t.items()}

        def added_us(name: str, t=t) -> float:
            """Median over pairs of (budgeted call - the fixed call beside it) [us]."""
            return 1e6 * statistics.median(b - a for a, b in zip(t["fixed"], t[name], strict=True))

        rows.append(
            {
                "budget_bits": K,
                "fixed_beta": round(beta_K, 6),
                "fixed_ms": round(ms["fixed"], 4),
                "cold_ms": round(ms["cold"], 4),
                "warm_ms": round(ms["warm"], 4),
                "cold_ratio": round(ms["cold"] / ms["fixed"], 3),
                "warm_ratio": round(ms["warm"] / ms["fixed"], 3),
                "cold_added_us": round(added_us("cold"), 2),
                "warm_added_us": round(added_us("warm"), 2),
                "cold_passes": round(cold["passes"], 2),
                "warm_passes": round(warm["passes"], 2),
                "mean_kl_bits": round(warm["kl_bits"], 4),
                "root_find_us": round(root_find_us(case, K, 2000), 2),
            }
        )
    out = {"case": case.name, "D": case.D, "H": case.H, "rows": rows}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{case.name}; uniform prior; the same mean every call; blocks of {args.block}")
    print(
        f"{'K bits':>6} {'beta':>9} {'fixed ms':>9} {'cold ms':>8} {'warm ms':>8} {'cold x':>7} "
        f"{'warm x':>7} {'added us c/w':>13} {'passes c/w':>11} {'root us':>8} {'KL bits':>8}"
    )
    for r in rows:
        added = f"{r['cold_added_us']:.1f}/{r['warm_added_us']:.1f}"
        passes = f"{r['cold_passes']:.1f}/{r['warm_passes']:.1f}"
        print(
            f"{r['budget_bits']:>6g} {r['fixed_beta']:>9.3g} {r['fixed_ms']:>9.4f} "
            f"{r['cold_ms']:>8.4f} {r['warm_ms']:>8.4f} {r['cold_ratio']:>7.3f} "
            f"{r['warm_ratio']:>7.3f} {added:>13} {passes:>11} {r['root_find_us']:>8.2f} "
            f"{r['mean_kl_bits']:>8.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
