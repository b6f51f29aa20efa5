"""Benchmark the bus: plan latency between processes, and the planning rate agents sustain.

    python benchmarks/bus.py            # table
    python benchmarks/bus.py --json     # one JSON object
    python benchmarks/bus.py --quick    # shorter runs
    python benchmarks/bus.py --quick --sections receive --receive-pattern spread

1. **Plan latency, ours against raw Zenoh.** Two processes on loopback, both clients of a
   router, as in a launch. One publishes a plan every 2 ms; the other receives it. The
   publisher stamps the time, then builds a `Plan` (H = 20) and encodes it with msgspec. *Ours*
   receives it with the agent's own inbox in the free clock (the subscription notes the plan
   and its arrival, a planner thread files, decodes and checks them every 20 ms) and takes the
   latency the inbox records, the one every agent's status reports. *Decoded* times each plan
   once it is decoded and validated (shape, dtype, finiteness) and its arrays read on the
   subscription's thread, as lockstep files them. *Raw* sends the same number of bytes and the
   receiver only reads them. Both publish as agents do (`plan_qos`). Alternating blocks, one
   run; the table gives p50 and p99 of each.
2. **Receiving a plan: the CPU it costs.** One process publishes real plans from 20 senders in
   9 cells (400 plans/s in all); another receives them on 9 subscriptions, as an agent
   listening to its neighbourhood does, and reports the CPU time of the whole process (every
   thread, Zenoh's included) per plan. *Ours* is the agent's inbox in the free clock: the
   callback notes each plan and a planner thread files the batch (decode, check, time) every
   0.2 s, as an agent at one update per world step does (one at 50 updates/s files smaller
   batches). *Filed on arrival* is the same inbox decoding on each subscription's thread, as
   lockstep does (the free clock did so too, without the rounds' bookkeeping). *Raw* only
   reads the bytes. The plans are published as agents publish them (`plan_qos`: each at
   once), and again with Zenoh batching what is queued (*batched*) for ours and raw. *Drained*
   is the inbox fed from a ring channel the planner thread empties before it files, instead of
   a callback: no Python thread woken per plan, but no arrival time either (what the thread
   hop costs). ``--receive-pattern``: *burst* (default), the 20 senders publish together every
   50 ms; *spread*, one plan every 2.5 ms, as plans reach an agent whose peers spread their
   updates over a world step. Alternating blocks.
3. **The running system.** The world and N agent processes (free clock) on the same router for
   a while; every agent reports in its status the latency of the peer plans it received in
   the last 5 s, its rates and how many peer plans it heard, and /proc gives each agent's CPU
   share and memory. N = 5 in an open 20 x 20 x 4 m world (D = 200), N = 20 and 50 in the
   shipped crossing-20 and crossing-50 scenarios (D = 100, H = 10: neighbourhoods bound what
   each agent hears), each with the agents' default rate cap (50 plans/s) and with it off.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from team import Statuses, Team, crossing_file  # this folder

from agent.inbox import Inbox, plan_qos
from bus_schemas import keys
from bus_schemas.messages import AgentStatus, Array, Plan, SchemaError, decode, encode
from runtime.children import child_env, free_endpoint
from runtime.process import BadMessages, guarded
from runtime.session import BusConfig, open_session, router_config

H = 20


# --- 1. latency between two processes -----------------------------------------------------------


def publisher(endpoint: str, mode: str, count: int, period_s: float) -> None:
    """Child process: publish ``count`` messages on ``_pair_key(mode)``: plans, or raw bytes as
    many."""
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
        pub = s.declare_publisher(_pair_key(mode), **plan_qos(False))  # as agents publish
        time.sleep(1.0)  # let the subscriber's declaration arrive
        for i in range(count):
            t = time.time_ns()
            if mode != "raw":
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


PAIR_MODES = ("ours", "decoded", "raw")


def _pair_key(mode: str) -> str:
    return "ibr/bench/raw" if mode == "raw" else keys.plan("cf1", f"c{PAIR_MODES.index(mode)}_0")


def measure_latency(endpoint: str, mode: str, count: int) -> np.ndarray:
    """The latencies [ms] of ``count`` messages from a publisher process, in ``mode``: *ours*
    the agent's inbox (free clock), timed as it times them; *decoded* timed once decoded and
    checked on the subscription's thread; *raw* the bytes' stamp on arrival."""
    log = logging.getLogger("bench")
    lat: list[float] = []
    done, stop = threading.Event(), threading.Event()
    inbox = Inbox("bench", H, BadMessages(log))

    def on_sample(sample) -> None:
        data = sample.payload.to_bytes()
        if mode == "decoded":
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

    def planner() -> None:  # an agent at 50 updates/s files what came every 20 ms
        while not stop.wait(0.02):
            inbox.take_plans()
            if len(inbox.latency_ms) >= count:
                done.set()

    callback = guarded(inbox.on_plan, log, "plans") if mode == "ours" else on_sample
    with open_session(BusConfig(connect=(endpoint,))) as s:
        s.declare_subscriber(_pair_key(mode), callback)
        if mode == "ours":
            threading.Thread(target=planner, daemon=True).start()
        child = subprocess.Popen(
            [sys.executable, __file__, "--publisher", endpoint, mode, str(count)], env=child_env()
        )
        done.wait(timeout=60 + count * 0.01)
        stop.set()
        child.wait(timeout=30)
    if mode == "ours":
        if inbox.bad.total:
            raise SystemExit(f"pair: {inbox.bad.snapshot()} bad plans")
        return np.array([ms for _, ms in inbox.latency_ms])
    return np.array(lat)


# --- 2. receiving a plan: the CPU it costs ----------------------------------------------------

RECEIVE_RATE = 400.0  # plans/s, from 20 senders in 9 cells


def _bench_plan_key(i: int) -> str:
    return keys.plan(f"cf{i + 1}", f"c{i % 9}_0")


RECEIVE_MODES = {  # name: (what the receiver does, how the plans are published)
    "ours": ("ours", "agent"),
    "on-arrival": ("on-arrival", "agent"),
    "raw": ("raw", "agent"),
    "drained": ("drained", "agent"),
    "ours-batched": ("ours", "batched"),
    "raw-batched": ("raw", "batched"),
}
RECEIVE_PATTERNS = ("burst", "spread")


def receive_publisher(endpoint: str, qos: str, pattern: str) -> None:
    """Child process: publish plans from 20 senders in 9 cells at `RECEIVE_RATE` until killed,
    as agents publish them in the free clock (``qos`` "agent", `plan_qos`) or batched by Zenoh
    ("batched"); all 20 at once every 50 ms (``pattern`` "burst") or one at a time ("spread")."""
    opts = {**plan_qos(False), **({"express": False} if qos == "batched" else {})}
    spread = pattern == "spread"
    rng = np.random.default_rng(0)
    with open_session(BusConfig(connect=(endpoint,))) as s:
        pubs = [(f"cf{i + 1}", s.declare_publisher(_bench_plan_key(i), **opts)) for i in range(20)]
        t, seq = time.monotonic(), 0
        while True:
            for agent, pub in pubs:
                plan = Plan(
                    agent_id=agent,
                    seq=seq,
                    tick=seq,
                    dt_s=0.2,
                    actions=Array.of(rng.normal(size=(H, 3))),
                    positions=Array.of(rng.normal(size=(H, 3))),
                    beta=0.1,
                    prior_id="uniform",
                    ibr_round=1,
                    stamp_ns=time.time_ns(),
                )
                pub.put(encode(plan))
                if spread:
                    t += 1 / RECEIVE_RATE
                    time.sleep(max(0.0, t - time.monotonic()))
            seq += 1
            if not spread:
                t += len(pubs) / RECEIVE_RATE
                time.sleep(max(0.0, t - time.monotonic()))


def receiver(endpoint: str, mode: str, seconds: float) -> None:
    """Child process: receive the plans on 9 cell subscriptions for ``seconds`` (after 2 s to
    settle) and print ``<plans> <CPU seconds of this process>``."""
    log = logging.getLogger("bench")
    got = [0]
    inbox = Inbox("bench", H, BadMessages(log), rounds=mode == "on-arrival")
    stop = threading.Event()

    def on_plan(sample) -> None:
        got[0] += 1
        if mode == "raw":
            sample.payload.to_bytes()
        else:
            inbox.on_plan(sample)

    def planner() -> None:  # files the batch as the agent's planner does, between updates
        while not stop.wait(0.2):
            inbox.take_plans()

    def drainer(subs: list) -> None:  # empties the rings, then files, between updates
        while not stop.wait(0.2):
            for sub in subs:
                while (sample := sub.try_recv()) is not None:
                    got[0] += 1
                    inbox.on_plan(sample)
            inbox.take_plans()

    with open_session(BusConfig(connect=(endpoint,))) as s:
        if mode == "drained":
            subs = [
                s.declare_subscriber(keys.plans_in(f"c{c}_0"), zenoh.handlers.RingChannel(512))
                for c in range(9)
            ]
            threading.Thread(target=drainer, args=(subs,), daemon=True).start()
        else:
            for c in range(9):
                s.declare_subscriber(keys.plans_in(f"c{c}_0"), guarded(on_plan, log, "plans"))
            threading.Thread(target=planner, daemon=True).start()
        time.sleep(2.0)
        n0, c0 = got[0], time.process_time()
        time.sleep(seconds)
        n, cpu = got[0] - n0, time.process_time() - c0
        stop.set()
        if mode != "raw" and inbox.bad.total:
            raise SystemExit(f"receiver: {inbox.bad.snapshot()} bad plans")
    print(n, cpu, flush=True)


def measure_receive(endpoint: str, seconds: float, blocks: int, pattern: str = "burst") -> dict:
    """CPU per plan received [µs] for each of `RECEIVE_MODES`, plans published in ``pattern``;
    the ratios to raw Zenoh published alike, and batched to as agents publish."""
    totals = {m: [0, 0.0] for m in RECEIVE_MODES}
    for _ in range(blocks):
        for qos in ("agent", "batched"):
            pub = subprocess.Popen(
                [sys.executable, __file__, "--receive-publisher", endpoint, qos, pattern],
                env=child_env(),
            )
            try:
                time.sleep(3.0)  # its start (imports, session) is not the first receiver's
                for name, (mode, q) in RECEIVE_MODES.items():
                    if q != qos:
                        continue
                    out = subprocess.run(
                        [sys.executable, __file__, "--receiver", endpoint, mode, str(seconds)],
                        env=child_env(),
                        capture_output=True,
                        text=True,
                        timeout=60 + seconds,
                        check=True,
                    ).stdout.split()
                    totals[name][0] += int(out[0])
                    totals[name][1] += float(out[1])
            finally:
                pub.kill()
                pub.wait()
    res: dict = {
        m: {"plans": n, "cpu_us_per_plan": round(cpu / max(n, 1) * 1e6, 1)}
        for m, (n, cpu) in totals.items()
    }

    def ratio(a: str, b: str) -> float:
        return round(res[a]["cpu_us_per_plan"] / res[b]["cpu_us_per_plan"], 2)

    res["pattern"] = pattern
    res["ratio_ours_raw"] = ratio("ours", "raw")
    res["ratio_on_arrival_raw"] = ratio("on-arrival", "raw")
    res["ratio_drained_ours"] = ratio("drained", "ours")
    res["ratio_batched_ours"] = ratio("ours-batched", "ours")
    res["ratio_batched_raw"] = ratio("raw-batched", "raw")
    return res


# --- 3. the running system ----------------------------------------------------------------------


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
    """Section 3 for ``n`` agents with ``rate_cap_hz`` (0: off): their plans/s, updates/s,
    peer plans heard, CPU share and memory, and the peer-plan latencies they report."""
    scen = (
        scenario_file(tmp / f"bench{n}.toml", n)
        if n <= 5
        else crossing_file(tmp / f"crossing{n}.toml", n)
    )
    logs = tmp / f"logs-{n}-{rate_cap_hz:g}"
    logs.mkdir()
    ids = [f"cf{i + 1}" for i in range(n)]
    agent_args = ["--max-rate-hz", str(rate_cap_hz)]
    with Team(scen, ids, logs, agent_args=agent_args) as team:
        team.wait_planning(120 + 5 * n)  # the count of those that report is checked below
        start = team.statuses.snapshot()
        cpu0, _ = _proc_sample(team.agent_pids())
        t0 = time.monotonic()
        time.sleep(seconds)
        snap = team.statuses.snapshot()
        elapsed = time.monotonic() - t0
        cpu1, rss = _proc_sample(team.agent_pids())
    if len(snap) < n:
        said = "\n".join(
            f"--- {p.name}\n{p.read_text()[-800:]}" for p in map(team.log, ["world", *ids[:2]])
        )
        raise SystemExit(f"{n} agents: only {len(snap)} reported a status\n{said}")
    return _system_result(n, rate_cap_hz, elapsed, start, snap, (cpu1 - cpu0, rss))


def _system_result(
    n: int,
    rate_cap_hz: float,
    elapsed: float,
    start: dict[str, AgentStatus],
    snap: dict[str, AgentStatus],
    cpu_rss: tuple[float, float],
) -> dict:
    """One row of section 3 from the statuses at the start and end of the window, and the
    agents' CPU seconds in it and mean RSS [MB]."""
    rates = Statuses.per_second(start, snap, "plan_seq")
    heard = Statuses.per_second(start, snap, "peer_plans_received")
    updates = [s.plan_rate_hz for s in snap.values()]
    p50 = [s.peer_latency_p50_ms for s in snap.values() if s.peer_latency_p50_ms is not None]
    p99 = [s.peer_latency_p99_ms for s in snap.values() if s.peer_latency_p99_ms is not None]
    cpu_s, rss = cpu_rss
    return {
        "agents": n,
        "rate_cap_hz": rate_cap_hz,
        "seconds": round(elapsed, 1),
        "plans_per_s_min": round(min(rates), 1),
        "plans_per_s_median": round(float(np.median(rates)), 1),
        "updates_per_s_min": round(min(updates), 1),
        "updates_per_s_median": round(float(np.median(updates)), 1),
        "peer_plans_heard_per_s_median": round(float(np.median(heard)), 1),
        "cpu_per_agent_pct": round(100 * cpu_s / elapsed / max(n, 1), 1),
        "rss_mb_per_agent": round(rss, 1),
        "latency_p50_ms_median": round(float(np.median(p50)), 3),
        "latency_p99_ms_median": round(float(np.median(p99)), 3),
        "latency_p99_ms_max": round(float(np.max(p99)), 3),
    }


def main(argv: list[str] | None = None) -> int:
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--publisher":
        publisher(sys.argv[2], sys.argv[3], int(sys.argv[4]), 0.002)
        return 0
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--receive-publisher":
        receive_publisher(sys.argv[2], sys.argv[3], sys.argv[4])
        return 0
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--receiver":
        receiver(sys.argv[2], sys.argv[3], float(sys.argv[4]))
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
    ap.add_argument(
        "--sections",
        default=",".join(SECTIONS),
        help=f"which to run, comma-separated, of {', '.join(SECTIONS)} (default: all)",
    )
    ap.add_argument(
        "--receive-pattern",
        choices=RECEIVE_PATTERNS,
        default="burst",
        help="how the receive section's plans are published (see above)",
    )
    args = ap.parse_args(argv)
    sections = [x.strip() for x in args.sections.split(",") if x.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown or not sections:
        ap.error(f"--sections: {', '.join(unknown) or 'none given'}; choose from {SECTIONS}")
    try:
        sizes = [int(x) for x in args.agents.split(",")]
    except ValueError:
        ap.error(f"--agents: {args.agents!r} is not a comma-separated list of whole numbers")
    if any(n < 2 for n in sizes):
        ap.error("--agents: a team has at least 2 agents")
    count, blocks, seconds = (500, 2, 5.0) if args.quick else (2000, 3, 15.0)
    out: dict = {}
    if "pair" in sections:
        out["pair_latency"] = measure_pair(count, blocks)
    if "receive" in sections:
        ep = free_endpoint()
        with open_session(router_config(ep)):
            out["receive_cpu"] = measure_receive(ep, seconds, blocks, args.receive_pattern)
    if "systems" in sections:
        with tempfile.TemporaryDirectory() as tmp:
            out["systems"] = [
                run_system(n, seconds, Path(tmp), cap) for n in sizes for cap in (50.0, 0.0)
            ]
    if args.json:
        print(json.dumps(out))
        return 0
    if "pair_latency" in out:
        print_pair(out["pair_latency"])
    if "receive_cpu" in out:
        print_receive(out["receive_cpu"])
    if "systems" in out:
        print_systems(out["systems"])
    return 0


SECTIONS = ("pair", "receive", "systems")


def measure_pair(count: int, blocks: int) -> dict:
    """Section 1: p50 and p99 of each of `PAIR_MODES` [ms], and the ratios to raw."""
    ep = free_endpoint()
    lat: dict[str, list[np.ndarray]] = {m: [] for m in PAIR_MODES}
    with open_session(router_config(ep)):
        for _ in range(blocks):
            for mode in PAIR_MODES:
                lat[mode].append(measure_latency(ep, mode, count))
    pair: dict = {}
    for mode, parts in lat.items():
        a = np.concatenate(parts)
        pair[mode] = {
            "n": int(a.size),
            "p50_ms": round(float(np.percentile(a, 50)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3),
        }
    for name, mode in (("", "ours"), ("decoded_", "decoded")):
        for q in ("p50", "p99"):
            ratio = pair[mode][f"{q}_ms"] / pair["raw"][f"{q}_ms"]
            pair[f"ratio_{name}{q}"] = round(ratio, 2)
    return pair


def print_pair(pair: dict) -> None:
    print("plan latency between two processes through the router (built -> received)")
    for label, m in (
        ("ours (the agent's inbox)", "ours"),
        ("decoded and checked on arrival", "decoded"),
        ("raw bytes, same size", "raw"),
    ):
        print(f"  {label:<31} p50 {pair[m]['p50_ms']:.3f} ms  p99 {pair[m]['p99_ms']:.3f} ms")
    print(f"  {'ratio ours/raw':<31} p50 {pair['ratio_p50']:.2f}x     p99 {pair['ratio_p99']:.2f}x")
    print(
        f"  {'ratio decoded/raw':<31} p50 {pair['ratio_decoded_p50']:.2f}x     "
        f"p99 {pair['ratio_decoded_p99']:.2f}x"
    )


def print_receive(receive: dict) -> None:
    print(
        f"\nCPU per plan received ({RECEIVE_RATE:.0f} plans/s on 9 subscriptions, "
        f"{receive['pattern']}, whole process)"
    )
    for label, m in (
        ("ours (filed by the planner)", "ours"),
        ("filed on arrival", "on-arrival"),
        ("raw bytes", "raw"),
        ("drained from a ring", "drained"),
        ("ours, batched by Zenoh", "ours-batched"),
        ("raw bytes, batched by Zenoh", "raw-batched"),
    ):
        print(f"  {label:<31} {receive[m]['cpu_us_per_plan']:.1f} µs")
    print(
        f"  {'ratio to raw':<31} ours {receive['ratio_ours_raw']:.2f}x, "
        f"on arrival {receive['ratio_on_arrival_raw']:.2f}x"
    )
    print(
        f"  {'ratio to ours':<31} drained {receive['ratio_drained_ours']:.2f}x, "
        f"batched {receive['ratio_batched_ours']:.2f}x (raw batched to raw "
        f"{receive['ratio_batched_raw']:.2f}x)"
    )


def print_systems(systems: list[dict]) -> None:
    print("\nrunning system (world + N agents, free clock, D=200; cap: the agents' --max-rate-hz)")
    for s in systems:
        cap = "off" if not s["rate_cap_hz"] else f"{s['rate_cap_hz']:g} Hz"
        rate = (
            f"plans/s per agent median {s['plans_per_s_median']:.1f} "
            f"(min {s['plans_per_s_min']:.1f}), updates/s {s['updates_per_s_median']:.1f}, "
            f"plans heard/s {s['peer_plans_heard_per_s_median']:.0f}, "
            f"CPU {s['cpu_per_agent_pct']:.1f}%/agent, RSS {s['rss_mb_per_agent']:.0f} MB"
        )
        lat = (
            f"latency p50 {s['latency_p50_ms_median']:.3f} ms, p99 median "
            f"{s['latency_p99_ms_median']:.3f} ms (max {s['latency_p99_ms_max']:.3f})"
        )
        print(f"  {s['agents']:>2} agents, cap {cap:>5}: {rate}; {lat}")


if __name__ == "__main__":
    sys.exit(main())
