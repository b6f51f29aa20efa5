"""Soak: a team flown for a set time, with the memory and CPU of every process over time.

    python benchmarks/soak.py                     # 30 minutes, env3-team (5 agents)
    python benchmarks/soak.py --minutes 2 --json  # the short version CI runs

The world runs with its largest T (100000 steps), and every agent is given a new goal every 20 s
(between two opposite corners), so the team keeps planning, publishing and answering commands
the whole time. Every 10 s each process's resident memory (RSS) and CPU share are
sampled from /proc. The report: per process kind, RSS at the 5th minute (or, in a shorter run,
at 40 % of it) and at the end, the growth between them, and mean CPU. A leak shows as growth;
the goal is under 10 %.

Where an agent's memory goes (measured here by importing step by step): Python and NumPy about
25 MB, numba and its LLVM about 65 MB, the compiled kernels loaded from numba's cache about
70 MB more, onnx and onnxruntime about 50 MB when the prior is informed.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coordinator.ops import build_command, send_command  # noqa: E402
from runtime.session import BusConfig, open_session, router_config  # noqa: E402
from scenario.files import load_scenario  # noqa: E402

CLK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _sample(pid: int) -> tuple[float, float] | None:
    """(RSS [MB], CPU seconds so far) of a process, or None if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        statm = Path(f"/proc/{pid}/statm").read_text().split()
    except OSError:
        return None
    cpu_s = (int(stat[11]) + int(stat[12])) / CLK  # utime + stime
    return int(statm[1]) * PAGE / 1e6, cpu_s


def soak(scenario: str, minutes: float, period_s: float = 10.0) -> dict:
    s = load_scenario(scenario)
    ep = _free_endpoint()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    bus = ["--connect", ep]
    with tempfile.TemporaryDirectory(prefix="ibr-soak-") as tmp, open_session(router_config(ep)):
        procs = {
            "world": subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "sim_world.process",
                    "--scenario",
                    scenario,
                    "--steps",
                    "100000",
                    *bus,
                ],
                stdout=subprocess.DEVNULL,
                stderr=open(Path(tmp) / "world.log", "w"),
                env=env,
            )
        }
        for a in s.ids:
            procs[a] = subprocess.Popen(
                [sys.executable, "-m", "agent.cli", "--id", a, *bus],
                stdout=subprocess.DEVNULL,
                stderr=open(Path(tmp) / f"{a}.log", "w"),
                env=env,
            )
        samples: dict[str, list[tuple[float, float, float]]] = {k: [] for k in procs}
        lo, hi = s.obstacles.bounds[:3] + 0.5, s.obstacles.bounds[3:] - 0.5
        t0 = time.monotonic()
        t_end = t0 + 60 * minutes
        next_sample, next_goal, flip = t0, t0 + 20, False
        with open_session(BusConfig(connect=(ep,))) as session:
            while time.monotonic() < t_end:
                now = time.monotonic()
                dead = {k: p.returncode for k, p in procs.items() if p.poll() is not None}
                if dead:
                    logs = "".join(
                        f"--- {k}\n{(Path(tmp) / f'{k}.log').read_text()[-800:]}" for k in dead
                    )
                    raise RuntimeError(f"soak: processes died: {dead}\n{logs}")
                if now >= next_sample:
                    for k, p in procs.items():
                        got = _sample(p.pid)
                        if got is not None:
                            samples[k].append((now - t0, *got))
                    next_sample += period_s
                if now >= next_goal:
                    flip = not flip
                    goal = tuple(float(v) for v in (hi if flip else lo))
                    try:
                        send_command(session, build_command("set-goal", "*", goal=goal))
                    except Exception as e:  # a missed command is reported, not fatal here
                        print(f"soak: set-goal failed: {e}", file=sys.stderr)
                    next_goal += 20
                time.sleep(0.2)
        for p in procs.values():
            p.terminate()
        for p in procs.values():
            p.wait(timeout=10)
    return report(samples, minutes)


def report(samples: dict[str, list[tuple[float, float, float]]], minutes: float) -> dict:
    mark = min(300.0, 0.4 * 60 * minutes)  # the 5th minute, or 40 % into a short run
    out = {}
    for k, rows in samples.items():
        if len(rows) < 2:
            continue
        at = min(rows, key=lambda r: abs(r[0] - mark))
        end = rows[-1]
        cpu = (end[2] - rows[0][2]) / max(end[0] - rows[0][0], 1e-9) * 100
        out[k] = {
            "rss_mb_mark": round(at[1], 1),
            "rss_mb_end": round(end[1], 1),
            "growth_pct": round(100 * (end[1] - at[1]) / at[1], 2),
            "cpu_pct": round(cpu, 1),
            "samples": [[round(t, 1), round(r, 1), round(c, 2)] for t, r, c in rows],
        }
    return {"minutes": minutes, "mark_s": mark, "processes": out}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--scenario", default="env3-team")
    ap.add_argument("--period-s", type=float, default=10.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    res = soak(args.scenario, args.minutes, args.period_s)
    if args.json:
        print(json.dumps(res))
        return 0
    print(
        f"soak: {args.scenario}, {args.minutes:g} min; RSS at {res['mark_s']:.0f} s and at the end"
    )
    print(f"{'process':<10} {'RSS mark':>9} {'RSS end':>9} {'growth':>8} {'CPU':>6}")
    for k, r in res["processes"].items():
        print(
            f"{k:<10} {r['rss_mb_mark']:>7.1f}MB {r['rss_mb_end']:>7.1f}MB "
            f"{r['growth_pct']:>7.2f}% {r['cpu_pct']:>5.1f}%"
        )
    worst = max(r["growth_pct"] for r in res["processes"].values())
    print(f"largest growth {worst:.2f}% (goal < 10%)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
