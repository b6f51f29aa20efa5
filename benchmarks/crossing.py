"""The crossing, window by window: how fresh peer plans stay while N drones fly crossing-N.

    python benchmarks/crossing.py                             # 50 agents, 90 s, this checkout
    python benchmarks/crossing.py --agents 20 --json
    python benchmarks/crossing.py --against HEAD~3 --runs 2   # alternated with another revision
    python benchmarks/crossing.py --against HEAD~ --max-rate-hz 5   # both at one update a step

`benchmarks/bus.py` measures a running team for one window of a few seconds; the crossing's
load changes as it goes (the drones meet in the middle, and every agent hears more peers), so
this one follows it. The world and N agent processes (free clock, the agents' default rate
cap) fly the shipped crossing-N scenario, lengthened so that it does not end, all clients of one
router on loopback. Once every agent plans, every agent's status is sampled every 5 s for
``--seconds``. Per window: the median agent's peer-plan p99 and the worst agent's, the plans/s
of the slowest and of the median agent, their updates/s, and the host's idle and stolen CPU
(/proc/stat: a window with stolen time is one in which the VM stalled). Per run: the median
window, the worst window, the worst agent, and the windows over ``--goal-ms``.

With ``--against REV`` the same runs of another git revision (exported with ``git archive``,
run with its own code, on this checkout's scenario file) alternate with this checkout's, and
the ratios of the median of their runs' median and worst windows are reported (ours / theirs),
and of the machine's busy share (100% less idle, the median window). Every agent adapts its
planning rate to the room the machine has, so a version that costs less may spend what it saves
on more updates; ``--max-rate-hz 5`` (one update per world step, the agents' floor) holds every
agent of both versions at the same load, and the busy share then compares their cost. Per
window also: the peer plans the median agent hears a second (its status's count), and the
machine's busy CPU (all of it, planning included) per plan the team heard, which follows the
crossing's density less than the busy share does (revisions before the count: none).
Linux only (/proc).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from team import Statuses, Team, crossing_file  # noqa: E402 (this folder)

from scenario.files import load_scenario  # noqa: E402

WINDOW_S = 5.0


def _host_cpu() -> tuple[int, int, int]:
    """(total, idle + iowait, steal) clock ticks of the host so far."""
    f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return sum(f[:8]), f[3] + f[4], f[7]


def _window(statuses: Statuses) -> dict:
    """One window of `WINDOW_S`: the agents' peer-plan p99, plans/s, updates/s and plans heard,
    and the host's idle and stolen CPU."""
    before = statuses.snapshot()
    h0 = _host_cpu()
    time.sleep(WINDOW_S)
    h1 = _host_cpu()
    snap = statuses.snapshot()
    p99 = [s.peer_latency_p99_ms for s in snap.values() if s.peer_latency_p99_ms]
    plans = Statuses.per_second(before, snap, "plan_seq")
    heard = Statuses.per_second(before, snap, "peer_plans_received")
    updates = [s.plan_rate_hz for s in snap.values()]
    ticks = max(1, h1[0] - h0[0])
    busy_cores = (1 - (h1[1] - h0[1]) / ticks) * (os.cpu_count() or 1)
    return {
        "p99_ms_median": float(np.median(p99)) if p99 else None,
        "p99_ms_max": float(np.max(p99)) if p99 else None,
        "plans_per_s_min": min(plans, default=0.0),
        "plans_per_s_median": float(np.median(plans)) if plans else 0.0,
        "updates_per_s_min": min(updates, default=0.0),
        "updates_per_s_median": float(np.median(updates)) if updates else 0.0,
        "idle_pct": 100 * (h1[1] - h0[1]) / ticks,
        "steal_pct": 100 * (h1[2] - h0[2]) / ticks,
        # None: a revision whose statuses do not count what they hear
        "heard_per_s_median": float(np.median(heard)) if any(heard) else None,
        # the machine's busy CPU (everything: planning too) per plan heard
        "busy_us_per_plan_heard": busy_cores / sum(heard) * 1e6 if sum(heard) > 0 else None,
    }


def run(
    ids: list[str], seconds: float, code: Path, scenario: Path, logs: Path, agent_args: list[str]
) -> list[dict]:
    """One run of the world and the agents ``ids`` (with ``agent_args``) from the code in
    ``code``; its windows."""
    with Team(scenario, ids, logs, agent_args=agent_args, code=code) as team:
        why = team.wait_planning(120 + 5 * len(ids))
        if why:
            raise SystemExit(f"{why}; logs in {logs}")
        windows: list[dict] = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            windows.append(_window(team.statuses))
    return windows


def warm_up(code: Path, scenario: Path, logs: Path) -> None:
    """The world and one agent of each prior in the scenario alone, until they plan: numba
    compiles the kernels of ``code`` into its cache once, not in fifty processes at once (a
    fresh export has no cache)."""
    first: dict[object, str] = {}
    for a in load_scenario(scenario).agents:
        first.setdefault(a.prior, a.id)
    text = scenario.read_text()
    head = text[: text.index("[[agents]]")]
    blocks = re.findall(r"(?ms)^\[\[agents\]\]\n.*?(?=^\[\[agents\]\]|\Z)", text)
    keep = [b for b in blocks if re.search(r'(?m)^id = "(\w+)"', b)[1] in first.values()]
    warm = logs / "warm.toml"
    warm.write_text(head + "".join(keep))
    run(list(first.values()), 0.0, code, warm, logs, [])


def summary(code: str, windows: list[dict], goal_ms: float) -> dict:
    """A run's median and worst window, its worst agent, and the windows over the goal."""
    med = [w["p99_ms_median"] for w in windows if w["p99_ms_median"] is not None]
    worst = [w["p99_ms_max"] for w in windows if w["p99_ms_max"] is not None]
    cost = [w["busy_us_per_plan_heard"] for w in windows if w["busy_us_per_plan_heard"]]
    heard = [w["heard_per_s_median"] for w in windows if w["heard_per_s_median"] is not None]
    return {
        "code": code,
        "windows": len(windows),
        "median_window_p99_ms": round(float(np.median(med)), 1) if med else None,
        "worst_window_p99_ms": round(max(med), 1) if med else None,
        "worst_agent_p99_ms": round(max(worst), 1) if worst else None,
        "windows_over_goal": sum(m > goal_ms for m in med),
        "plans_per_s_min": round(min(w["plans_per_s_min"] for w in windows), 1),
        "updates_per_s_median": round(
            float(np.median([w["updates_per_s_median"] for w in windows])), 1
        ),
        "idle_pct_median": round(float(np.median([w["idle_pct"] for w in windows])), 1),
        "heard_per_s_median": round(float(np.median(heard)), 1) if heard else None,
        "busy_us_per_plan_heard_median": round(float(np.median(cost)), 1) if cost else None,
        "steal_pct_max": round(max(w["steal_pct"] for w in windows), 1),
        "per_window": [
            {k: None if v is None else round(v, 1) for k, v in w.items()} for w in windows
        ],
    }


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--agents", type=int, default=50, choices=(20, 50))
    ap.add_argument("--seconds", type=float, default=90.0, help="sampled, after every agent plans")
    ap.add_argument("--runs", type=int, default=1, help="of each version")
    ap.add_argument("--against", metavar="REV", help="a git revision to alternate with")
    ap.add_argument(
        "--goal-ms", type=float, help="p99 goal (default: 20 ms at 20 agents, 50 at 50)"
    )
    ap.add_argument(
        "--max-rate-hz",
        type=float,
        help="every agent's rate cap (default: the agents' own); 5 holds them at one a step",
    )
    ap.add_argument("--json", action="store_true")
    return ap


def _export(rev: str, into: Path) -> Path:
    """Revision ``rev`` of this repository, exported into ``into`` (`git archive`)."""
    into.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True)
    if archive.returncode:
        raise SystemExit(f"git archive {rev}: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


def _print_run(name: str, res: dict, goal: float) -> None:
    print(
        f"{name}: median window {res['median_window_p99_ms']} ms, worst window "
        f"{res['worst_window_p99_ms']} ms, worst agent {res['worst_agent_p99_ms']} "
        f"ms, {res['windows_over_goal']}/{res['windows']} windows over {goal:g} "
        f"ms; plans/s min {res['plans_per_s_min']}, updates/s median "
        f"{res['updates_per_s_median']}, idle {res['idle_pct_median']}%, steal "
        f"max {res['steal_pct_max']}%; plans heard/s per agent "
        f"{res['heard_per_s_median']}, busy µs per plan heard "
        f"{res['busy_us_per_plan_heard_median']}",
        flush=True,
    )


RATIO_KEYS = (
    "median_window_p99_ms",
    "worst_window_p99_ms",
    "busy_pct_median",
    "busy_us_per_plan_heard_median",
)


def _ratios(runs: list[dict], against: str) -> dict[str, float]:
    """Ours / theirs of the median over each version's runs, for each of `RATIO_KEYS`."""
    out = {}
    for key in RATIO_KEYS:
        ours = [r[key] for r in runs if r["code"] == "this checkout" and r[key]]
        theirs = [r[key] for r in runs if r["code"] == against and r[key]]
        if ours and theirs:
            out[f"ratio_{key}"] = round(float(np.median(ours) / np.median(theirs)), 2)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.max_rate_hz is not None and args.max_rate_hz <= 0:
        ap.error("--max-rate-hz must be positive")
    agent_args = [] if args.max_rate_hz is None else ["--max-rate-hz", str(args.max_rate_hz)]
    goal = args.goal_ms or (20.0 if args.agents == 20 else 50.0)
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        versions = [("this checkout", ROOT)]
        if args.against:
            versions.append((args.against, _export(args.against, tmp_path / "against")))
        scenario = crossing_file(tmp_path / f"crossing-{args.agents}.toml", args.agents)
        ids = [f"cf{i + 1}" for i in range(args.agents)]
        for i, (_, code) in enumerate(versions):
            (tmp_path / f"warm-{i}").mkdir()
            warm_up(code, scenario, tmp_path / f"warm-{i}")
        for k in range(args.runs):
            for name, code in versions if k % 2 == 0 else versions[::-1]:
                logs = tmp_path / f"logs-{len(runs)}"
                logs.mkdir()
                res = summary(name, run(ids, args.seconds, code, scenario, logs, agent_args), goal)
                runs.append(res)
                if not args.json:
                    _print_run(name, res, goal)
    for r in runs:
        r["busy_pct_median"] = round(100.0 - r["idle_pct_median"], 1)
    out: dict = {
        "agents": args.agents,
        "seconds": args.seconds,
        "goal_ms": goal,
        "max_rate_hz": args.max_rate_hz,
        "runs": runs,
        **(_ratios(runs, args.against) if args.against else {}),
    }
    if args.json:
        print(json.dumps(out))
    elif args.against:
        print({k: v for k, v in out.items() if k.startswith("ratio_")})
    return 0


if __name__ == "__main__":
    sys.exit(main())
