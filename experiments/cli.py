"""The paper's experiments (§V, §VI), each one command away.

    python -m experiments run A1            # one experiment, full size
    python -m experiments run all           # every experiment (about ten minutes on 2 cores)
    python -m experiments run all --quick   # reduced sizes, under three minutes; checks the claims
    python -m experiments list

Each experiment writes ``<out>/<name>.csv`` and ``<out>/<name>.png`` (default ``<out>`` is
``experiments/out``), prints its table, and checks the direction of the paper's claims. A full run
also rewrites its section of docs/results.md, with our numbers beside the paper's. The exit code
is 1 when one of the paper's claims does not hold in direction (the experiments beyond the
paper, ``A1-budget``, ``B1-budget``, ``A3-auto``, report their own claims either way).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from experiments.beyond import a1_budget, a3_auto, b1_budget
from experiments.common import Result, RunConfig
from experiments.hardware import passage, swap_gap
from experiments.report import format_result, update_results_md, write_csv
from experiments.score import EXPERT_SAMPLES
from experiments.single import a1, a2, a3, snapshots
from experiments.team import b1, b2, b3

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
    "A1-budget": a1_budget,
    "B1-budget": b1_budget,
    "A3-auto": a3_auto,
}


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
    failed = [(r.name, c) for r in results for c in r.claims if not c.holds]
    n_claims = sum(len(r.claims) for r in results)
    print(
        f"{len(results)} experiments in {time.monotonic() - t0:.0f} s (expert: uniform prior, "
        f"D = {EXPERT_SAMPLES}); {n_claims - len(failed)} of {n_claims} claims hold"
    )
    for name, c in failed:
        print(f"  does not hold ({'the paper' if c.kind == 'paper' else 'ours'}): {name}: {c.text}")
    # A claim of ours that does not hold is a finding; one of the paper's is a failed check.
    return 1 if any(c.kind == "paper" for _, c in failed) else 0


if __name__ == "__main__":
    sys.exit(main())
