"""Benchmark the cost of securing the bus: plain TCP, mutual TLS, mutual TLS with the ACL.

    python benchmarks/tls.py            # table
    python benchmarks/tls.py --json     # one JSON object
    python benchmarks/tls.py --quick    # shorter run

A 2 KB ping-pong between two client processes through a router. The benchmark process hosts
three routers on loopback: ``tcp`` (what runs today), ``mtls`` (`runtime.security` TLS with
client certificates) and ``mtls+acl`` (the same plus `acl_rules`). Each setup has its own
pinger (identity cf1) and echo (cf2) process. The pinger puts 2048 bytes on
``ibr/agent/cf1/plan``; the echo re-puts them from its subscriber callback on
``ibr/agent/cf2/status`` (both allowed by the ACL); the pinger times put -> pong received. The
setups run in interleaved blocks (tcp, mtls, mtls+acl, tcp, ...) in one run, so that machine
noise falls on all three alike. Ratios are against tcp.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bus_schemas import keys
from coordinator.certificates import init_keys
from runtime.children import child_env, free_endpoint
from runtime.security import secure_bus
from runtime.session import BusConfig, open_session, router_config

PING, PONG = keys.plan("cf1"), keys.status("cf2")
AGENTS = ["cf1", "cf2"]
SETUPS = ("tcp", "mtls", "mtls+acl")


def client_bus(endpoint: str, secure: bool, keys_dir: str, identity: str) -> BusConfig:
    bus = BusConfig(connect=(endpoint,))
    return secure_bus(bus, keys_dir, identity) if secure else bus


# --- child processes ----------------------------------------------------------------------------


def echo(endpoint: str, secure: bool, keys_dir: str) -> None:
    """Child: re-publish every ping as a pong until stdin closes."""
    with open_session(client_bus(endpoint, secure, keys_dir, "cf2")) as s:
        pub = s.declare_publisher(PONG, express=True)
        sub = s.declare_subscriber(PING, lambda sample: pub.put(sample.payload))
        print("READY", flush=True)
        sys.stdin.read()
        sub.undeclare()


def pinger(endpoint: str, secure: bool, keys_dir: str, size: int) -> None:
    """Child: on ``run N`` from stdin, time N round trips and print them (µs) as a JSON line."""
    got = threading.Event()
    payload = bytes(size)
    with open_session(client_bus(endpoint, secure, keys_dir, "cf1")) as s:
        sub = s.declare_subscriber(PONG, lambda sample: got.set())
        pub = s.declare_publisher(PING, express=True)
        deadline = time.monotonic() + 20
        while not got.is_set():  # until the echo's and our declarations have propagated
            if time.monotonic() > deadline:
                print(json.dumps({"error": "no pong within 20 s"}), flush=True)
                return
            pub.put(payload)
            got.wait(0.1)
        print("READY", flush=True)
        for line in sys.stdin:
            n = int(line.split()[1])
            rtts, lost = [], 0
            for _ in range(n):
                got.clear()
                t0 = time.perf_counter()
                pub.put(payload)
                if got.wait(2.0):
                    rtts.append((time.perf_counter() - t0) * 1e6)
                else:
                    lost += 1
            print(json.dumps({"rtt_us": rtts, "lost": lost}), flush=True)
        sub.undeclare()


# --- the benchmark ------------------------------------------------------------------------------


class Setup:
    def __init__(self, name: str, keys_dir: str, size: int) -> None:
        self.name = name
        self.secure = name != "tcp"
        ep = free_endpoint()
        rb = router_config(ep)
        if self.secure:
            rb = secure_bus(rb, keys_dir, "router", AGENTS)
            if name == "mtls":  # the same TLS, without the access_control entry
                rb = BusConfig(
                    mode="router",
                    connect=(),
                    listen=rb.listen,
                    extra=tuple(kv for kv in rb.extra if kv[0] != "access_control"),
                )
        self.router = open_session(rb)
        common = [ep, "1" if self.secure else "0", keys_dir]
        self.echo = self._child("--echo", *common)
        self.ping = self._child("--ping", *common, str(size))
        self.rtt: list[float] = []
        self.lost = 0

    def _child(self, *args: str) -> subprocess.Popen:
        p = subprocess.Popen(
            [sys.executable, __file__, *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=child_env(),
        )
        line = p.stdout.readline()
        if not line.startswith("READY"):
            raise RuntimeError(f"{self.name} {args[0]}: {line.strip() or 'exited'}")
        return p

    def run(self, n: int, record: bool = True) -> None:
        self.ping.stdin.write(f"run {n}\n")
        self.ping.stdin.flush()
        out = json.loads(self.ping.stdout.readline())
        if record:
            self.rtt += out["rtt_us"]
            self.lost += out["lost"]

    def close(self) -> None:
        for p in (self.ping, self.echo):
            p.stdin.close()
        for p in (self.ping, self.echo):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()  # our own child, by its handle
        self.router.close()

    def stats(self) -> dict:
        a = np.array(self.rtt)
        return {
            "n": int(a.size),
            "lost": self.lost,
            "p50_us": round(float(np.percentile(a, 50)), 1),
            "p90_us": round(float(np.percentile(a, 90)), 1),
            "p99_us": round(float(np.percentile(a, 99)), 1),
            "max_us": round(float(a.max()), 1),
            "mean_us": round(float(a.mean()), 1),
        }


def bench(rounds: int, block: int, warmup: int, size: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        keys_dir = str(Path(tmp) / "keys")
        init_keys(keys_dir, AGENTS)
        setups = []
        try:
            for name in SETUPS:
                setups.append(Setup(name, keys_dir, size))
            for s in setups:
                s.run(warmup, record=False)
            for _ in range(max(1, rounds // block)):
                for s in setups:
                    s.run(block)
        finally:
            for s in setups:
                s.close()
        res = {s.name: s.stats() for s in setups}
    base = res["tcp"]
    for name in SETUPS[1:]:
        res[name]["ratio_p50"] = round(res[name]["p50_us"] / base["p50_us"], 2)
        res[name]["ratio_p99"] = round(res[name]["p99_us"] / base["p99_us"], 2)
    return {
        "payload_bytes": size,
        "round_trips": rounds,
        "block": block,
        "warmup": warmup,
        "cpus": os.cpu_count(),
        "setups": res,
    }


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--echo"]:
        echo(argv[1], argv[2] == "1", argv[3])
        return 0
    if argv[:1] == ["--ping"]:
        pinger(argv[1], argv[2] == "1", argv[3], int(argv[4]))
        return 0
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="500 round trips per setup")
    ap.add_argument("--rounds", type=int, default=3000, help="round trips per setup")
    ap.add_argument("--block", type=int, default=100, help="round trips per interleaved block")
    ap.add_argument("--size", type=int, default=2048, help="payload bytes")
    args = ap.parse_args(argv)
    rounds = 500 if args.quick else args.rounds
    out = bench(rounds, args.block, 200, args.size)
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"{out['payload_bytes']} B ping-pong, two client processes through a router, "
        f"{out['round_trips']} round trips per setup in interleaved blocks of {out['block']} "
        f"(+{out['warmup']} warm-up), {out['cpus']} CPUs"
    )
    print(
        f"  {'setup':<9} {'p50':>8} {'p90':>8} {'p99':>8} {'max':>9}  {'p50/tcp':>7} {'p99/tcp':>7}"
    )
    for name, s in out["setups"].items():
        r50 = f"{s['ratio_p50']:.2f}x" if "ratio_p50" in s else "-"
        r99 = f"{s['ratio_p99']:.2f}x" if "ratio_p99" in s else "-"
        lost = f"  lost {s['lost']}" if s["lost"] else ""
        print(
            f"  {name:<9} {s['p50_us']:>6.0f}us {s['p90_us']:>6.0f}us {s['p99_us']:>6.0f}us "
            f"{s['max_us']:>7.0f}us  {r50:>7} {r99:>7}{lost}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
