"""Benchmark the bus: plan latency between processes, and the planning rate agents sustain.

    python benchmarks/bus.py            # table
    python benchmarks/bus.py --json     # one JSON object
    python benchmarks/bus.py --quick    # shorter runs

1. **Plan latency, ours against raw Zenoh.** Two processes on loopback, both clients of a
   router, as in a launch. One publishes a plan every 2 ms; the other receives it. *Ours* builds a
   `Plan` (H = 20), encodes it with msgspec, and the receiver decodes and validates it (shape,
   dtype, finiteness) and reads its arrays. *Raw* sends the same number of bytes and the
   receiver only reads them. Alternating blocks, one run; the table gives p50 and p99 of each.
2. **The running system.** The world and N agent processes (free clock) on the same router for
   a while; every agent reports in its status the latency of the peer plans it received in
   the last 5 s and its rates, and /proc gives each agent's CPU share and memory. N = 5 in an open
   20 x 20 x 4 m world (D = 200), N = 20 and 50 in the shipped crossing-20 and crossing-50
   scenarios (D = 100, H = 10: neighbourhoods bound what each agent hears), each with the
   agents' default rate cap (50 plans/s) and with it off.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bus_schemas import keys
from bus_schemas.messages import AgentStatus, Array, Plan, SchemaError, decode, encode
from bus_schemas.session import BusConfig, open_session, router_config

H = 20


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1"}


# --- 1. latency between two processes -----------------------------------------------------------


def publisher(endpoint: str, mode: str, count: int, period_s: float) -> None:
    """Child process: publish ``count`` messages on ``ibr/bench/<mode>``."""
    rng = np.random.default_rng(0)
    acts, pos = rng.normal(size=(H, 3)), rng.normal(size=(H, 3))
    size = len(
        encode(
            Plan(
                agent_id="cf1",
                seq=0,
                tick=0,
                dt_s=0.2,
                actions=Array.of(acts),
                positions=Array.of(pos),
                beta=0.1,
                prior_id="uniform",
                ibr_round=1,
            )
        )
    )
    with open_session(BusConfig(connect=(endpoint,))) as s:
        pub = s.declare_publisher(f"ibr/bench/{mode}", express=True)
        time.sleep(1.0)  # let the subscriber's declaration arrive
        for i in range(count):
            t = time.time_ns()
            if mode == "ours":
                payload = encode(
                    Plan(
                        agent_id="cf1",
                        seq=i,
                        tick=0,
                        dt_s=0.2,
                        actions=Array.of(acts),
                        positions=Array.of(pos),
                        beta=0.1,
                        prior_id="uniform",
                        ibr_round=1,
                        stamp_ns=t,
                    )
                )
            else:
                payload = t.to_bytes(8, "little") + bytes(size - 8)
            pub.put(payload)
            time.sleep(period_s)


def measure_latency(endpoint: str, mode: str, count: int) -> np.ndarray:
    lat: list[float] = []
    done = threading.Event()

    def on_sample(sample) -> None:
        data = sample.payload.to_bytes()
        if mode == "ours":
            try:
                p = decode(data, Plan, key=str(sample.key_expr), horizon=H)
            except SchemaError:
                return
            p.actions.to_numpy("actions", (H, 3))
            p.positions.to_numpy("positions", (H, 3))
            t = p.stamp_ns
        else:
            t = int.from_bytes(data[:8], "little")
        lat.append((time.time_ns() - t) / 1e6)
        if len(lat) >= count:
            done.set()

    with open_session(BusConfig(connect=(endpoint,))) as s:
        s.declare_subscriber(f"ibr/bench/{mode}", on_sample)
        child = subprocess.Popen(
            [sys.executable, __file__, "--publisher", endpoint, mode, str(count)], env=_env()
        )
        done.wait(timeout=60 + count * 0.01)
        child.wait(timeout=30)
    return np.array(lat)


# --- 2. the running system ----------------------------------------------------------------------


def scenario_file(path: Path, n: int) -> Path:
    """An open world with ``n`` drones crossing it, start and goal on a circle."""
    lines = [
        'name = "bench"',
        "[world]",
        "bounds_min = [0.0, 0.0, 0.0]",
        "bounds_max = [20.0, 20.0, 4.0]",
        "[planner]",
        "num_samples = 200",
        "steps = 100000",
        "stop_at_goal = false",
        "ibr_rounds = 1",
        "updates_per_round = 1",
    ]
    for i in range(n):
        a = 2 * np.pi * i / n
        s = (10 + 8 * np.cos(a), 10 + 8 * np.sin(a), 2.0)
        g = (10 - 8 * np.cos(a), 10 - 8 * np.sin(a), 2.0)
        lines += [
            "[[agents]]",
            f'id = "cf{i + 1}"',
            f"start = [{s[0]:.3f}, {s[1]:.3f}, {s[2]}]",
            f"goal = [{g[0]:.3f}, {g[1]:.3f}, {g[2]}]",
        ]
    path.write_text("\n".join(lines) + "\n")
    return path


def crossing_file(path: Path, n: int) -> Path:
    """The shipped crossing-N scenario (crossing traffic in a cluttered square, H = 10, so that
    neighbourhoods bound what each agent hears), flown for as long as the benchmark runs."""
    from importlib import resources

    from scenario.files import _SCENARIO_DIR

    text = resources.files(_SCENARIO_DIR).joinpath(f"crossing-{n}.toml").read_text()
    forever = "stop_at_goal = false\nsteps = 100000"
    text, n_sub = re.subn(r"(?m)^steps = .*$", forever, text, count=1)
    if n_sub != 1:
        raise SystemExit(f"crossing-{n}.toml: no steps line to lengthen")
    path.write_text(text)
    return path


def _proc_sample(pids: list[int]) -> tuple[float, float]:
    """Total CPU seconds and mean RSS [MB] of ``pids`` from /proc."""
    cpu, rss = 0.0, []
    clk, page = os.sysconf("SC_CLK_TCK"), os.sysconf("SC_PAGE_SIZE")
    for pid in pids:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            statm = Path(f"/proc/{pid}/statm").read_text().split()
        except OSError:
            continue
        cpu += (int(stat[11]) + int(stat[12])) / clk
        rss.append(int(statm[1]) * page / 1e6)
    return cpu, float(np.mean(rss)) if rss else 0.0


def run_system(n: int, seconds: float, tmp: Path, rate_cap_hz: float) -> dict:
    ep = free_endpoint()
    scen = (
        scenario_file(tmp / f"bench{n}.toml", n)
        if n <= 5
        else crossing_file(tmp / f"crossing{n}.toml", n)
    )
    statuses: dict[str, AgentStatus] = {}
    lock = threading.Lock()

    def on_status(sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), AgentStatus, key=str(sample.key_expr))
        except SchemaError:
            return
        with lock:
            statuses[st.agent_id] = st

    bus = ["--connect", ep]
    procs = []
    with open_session(router_config(ep)) as router:
        router.declare_subscriber(keys.ALL_STATUS, on_status)
        try:
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "sim_world.process", "--scenario", str(scen), *bus],
                    env=_env(),
                    stderr=open(tmp / f"world{n}.log", "w"),
                )
            )
            for i in range(n):
                procs.append(
                    subprocess.Popen(
                        [
                            sys.executable,
                            "-m",
                            "agent.node",
                            "--id",
                            f"cf{i + 1}",
                            "--scenario",
                            str(scen),
                            "--max-rate-hz",
                            str(rate_cap_hz),
                            *bus,
                        ],
                        env=_env(),
                        stderr=open(tmp / f"cf{i + 1}-{n}.log", "w"),
                    )
                )
            t_end = time.monotonic() + 120 + 5 * n
            while time.monotonic() < t_end:  # wait until every agent plans
                with lock:
                    if len(statuses) == n and all(s.plan_seq > 5 for s in statuses.values()):
                        break
                time.sleep(0.1)
            with lock:  # each agent's plan count and the stamp of the status that said it
                start = {a: (s.plan_seq, s.stamp_ns) for a, s in statuses.items()}
            agent_pids = [p.pid for p in procs[1:]]
            cpu0, _ = _proc_sample(agent_pids)
            t0 = time.monotonic()
            time.sleep(seconds)
            with lock:
                snap = dict(statuses)
            elapsed = time.monotonic() - t0
            cpu1, rss = _proc_sample(agent_pids)
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    if len(snap) < n:
        logs = [tmp / f"world{n}.log", *sorted(tmp.glob(f"cf*-{n}.log"))[:2]]
        said = "\n".join(f"--- {p.name}\n{p.read_text()[-800:]}" for p in logs)
        raise SystemExit(f"{n} agents: only {len(snap)} reported a status\n{said}")
    # Rates between two statuses of each agent, timed by the statuses' own stamps (a status
    # comes every 0.5 s: timing the counts by the window would be off by up to that much).
    rates = [
        (snap[a].plan_seq - start[a][0]) / ((snap[a].stamp_ns - start[a][1]) / 1e9)
        for a in snap
        if a in start and snap[a].stamp_ns > start[a][1]
    ]
    updates = [s.plan_rate_hz for s in snap.values()]
    p50 = [s.peer_latency_p50_ms for s in snap.values() if s.peer_latency_p50_ms is not None]
    p99 = [s.peer_latency_p99_ms for s in snap.values() if s.peer_latency_p99_ms is not None]
    return {
        "agents": n,
        "rate_cap_hz": rate_cap_hz,
        "seconds": round(elapsed, 1),
        "plans_per_s_min": round(min(rates), 1),
        "plans_per_s_median": round(float(np.median(rates)), 1),
        "updates_per_s_min": round(min(updates), 1),
        "updates_per_s_median": round(float(np.median(updates)), 1),
        "cpu_per_agent_pct": round(100 * (cpu1 - cpu0) / elapsed / max(n, 1), 1),
        "rss_mb_per_agent": round(rss, 1),
        "latency_p50_ms_median": round(float(np.median(p50)), 3),
        "latency_p99_ms_median": round(float(np.median(p99)), 3),
        "latency_p99_ms_max": round(float(np.max(p99)), 3),
    }


def main(argv: list[str] | None = None) -> int:
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--publisher":
        publisher(sys.argv[2], sys.argv[3], int(sys.argv[4]), 0.002)
        return 0
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--agents",
        default="5,20,50",
        help="team sizes, comma-separated (5: an open world; 20, 50: the crossing-N scenarios)",
    )
    args = ap.parse_args(argv)
    count, blocks, seconds = (500, 2, 5.0) if args.quick else (2000, 3, 15.0)
    ep = free_endpoint()
    lat = {"ours": [], "raw": []}
    with open_session(router_config(ep)):
        for _ in range(blocks):
            for mode in ("ours", "raw"):
                lat[mode].append(measure_latency(ep, mode, count))
    pair = {}
    for mode, parts in lat.items():
        a = np.concatenate(parts)
        pair[mode] = {
            "n": int(a.size),
            "p50_ms": round(float(np.percentile(a, 50)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3),
        }
    pair["ratio_p50"] = round(pair["ours"]["p50_ms"] / pair["raw"]["p50_ms"], 2)
    pair["ratio_p99"] = round(pair["ours"]["p99_ms"] / pair["raw"]["p99_ms"], 2)
    sizes = [int(x) for x in args.agents.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        systems = [run_system(n, seconds, Path(tmp), cap) for n in sizes for cap in (50.0, 0.0)]
    out = {"pair_latency": pair, "systems": systems}
    if args.json:
        print(json.dumps(out))
        return 0
    print("plan latency between two processes through the router (publish -> decoded)")
    for label, m in (("ours (msgspec Plan, validated)", "ours"), ("raw bytes, same size", "raw")):
        print(f"  {label:<31} p50 {pair[m]['p50_ms']:.3f} ms  p99 {pair[m]['p99_ms']:.3f} ms")
    print(f"  {'ratio ours/raw':<31} p50 {pair['ratio_p50']:.2f}x     p99 {pair['ratio_p99']:.2f}x")
    print("\nrunning system (world + N agents, free clock, D=200; cap: the agents' --max-rate-hz)")
    for s in systems:
        cap = "off" if not s["rate_cap_hz"] else f"{s['rate_cap_hz']:g} Hz"
        rate = (
            f"plans/s per agent median {s['plans_per_s_median']:.1f} "
            f"(min {s['plans_per_s_min']:.1f}), updates/s {s['updates_per_s_median']:.1f}, "
            f"CPU {s['cpu_per_agent_pct']:.1f}%/agent, RSS {s['rss_mb_per_agent']:.0f} MB"
        )
        lat = (
            f"latency p50 {s['latency_p50_ms_median']:.3f} ms, p99 median "
            f"{s['latency_p99_ms_median']:.3f} ms (max {s['latency_p99_ms_max']:.3f})"
        )
        print(f"  {s['agents']:>2} agents, cap {cap:>5}: {rate}; {lat}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
