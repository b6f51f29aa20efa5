"""Benchmark the simulated Crazyradios: what a radio carries, what each drone gets, how long an
e-stop of every drone takes, and how fast the simulated fleet runs.

    python benchmarks/radio.py                 # 2, 6, 10, 20 drones on 1 and 2 radios; RTF 10/20/50
    python benchmarks/radio.py --quick         # 2 and 6 drones on 1 and 2 radios; RTF 10
    python benchmarks/radio.py --json
    python benchmarks/radio.py --case 10x2 --estop-runs 30   # ten drones, two radios, 30 e-stops

Links: the simulated Crazyflies in one process (``sim_crazyflie``, their events to a file), one
``sim-radio`` process per radio (drone i on radio i mod N, as ``coordinator launch --radios``),
and this process opening every drone's link through cflib's radio driver (`deploy.simradio`)
in parallel, as ``deploy fly`` does, with a table cache filled once. Then the bridge's own
senders (`deploy.radio_sender.RadioSenders`, a thread per drone within each radio's sender,
the extpos rate from the radio's budget, `deploy.budget`) carry what a flying bridge streams:
every drone's pose offered at motion capture's 100 Hz, a position setpoint at 30 Hz and a
keep-alive at 10 Hz, for ``--stream-s`` seconds; the radios' counters give the packets per
second they carried and the extpos and setpoints each drone received per second.

E-stop: while they stream, every drone's e-stop is handed to its radio's sender from one thread,
as the bridge's ``on_estop`` does (the path that ``coordinator estop --all`` ends in); the
latency is from the first hand-over to the LAST drone's ``estop`` event in the simulated
vehicles (its arrival, stamped by the vehicle). It is the radio hop only: the bus adds to it.

Real-time factor: a `SimFleet` of N vehicles hovering at 1 m (200 Hz steps, mocap published to
one subscriber) for ``--rtf-s`` seconds: simulated seconds per wall second.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.sitl import plan_radios, radio_commands, radio_uris
from deploy.radio_sender import Kind, RadioSenders, safety_budget, sender_extpos_hz
from deploy.safety import SafetyConfig
from deploy.startup import MOCAP_HZ  # poses offered per drone a second, the world's state rate
from runtime.children import free_ports
from runtime.radio import RADIO_PACKETS_PER_S
from sim_crazyflie import SimFleet, VehicleSpec
from sim_crazyflie.mocap import SUBSCRIBE

SAFETY = SafetyConfig()  # the bridge's setpoint (30 Hz) and keep-alive (10 Hz) rates


def _start(cmd: list[str], log: Path, ready: str) -> subprocess.Popen:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(log, "w"), text=True)
    line = proc.stdout.readline()
    if not line.startswith(ready):
        proc.kill()
        raise RuntimeError(f"{cmd[2]} did not start: {line!r}; see {log}")
    return proc


def _open_links(uris: dict[str, str], cache: str) -> tuple[dict, float]:
    """Every link opened in parallel; returns them and the seconds it took."""
    from cflib.crazyflie import Crazyflie  # the deploy extra
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    scfs = {d: SyncCrazyflie(u, cf=Crazyflie(rw_cache=cache)) for d, u in uris.items()}
    t0 = time.monotonic()
    threads = [threading.Thread(target=s.open_link) for s in scfs.values()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120.0)
    missing = [d for d, s in scfs.items() if not s.is_link_open()]
    if missing:
        raise RuntimeError(f"links not open after 120 s: {missing}")
    for s in scfs.values():
        s.cf.link_statistics.stop()  # cflib 0.1.34's pinger deadlocks a link error (docs)
    return scfs, time.monotonic() - t0


def _senders(uris: dict[str, str]) -> RadioSenders:
    """The bridge's senders for these links, each radio's extpos rate from its budget."""

    def rate(ids: list[str]) -> float:
        return sender_extpos_hz(safety_budget(len(ids), MOCAP_HZ, SAFETY), MOCAP_HZ)

    return RadioSenders(uris, rate)


def _streaming(
    uris: dict[str, str], scfs: dict
) -> tuple[RadioSenders, threading.Event, threading.Thread]:
    """New senders for these links, started, and a thread streaming through them (`_stream`)
    until the event is set."""
    senders = _senders(uris)
    senders.start()
    stop = threading.Event()
    stream = threading.Thread(target=_stream, args=(senders, scfs, stop))
    stream.start()
    return senders, stop, stream


def _stream(senders: RadioSenders, scfs: dict, stop: threading.Event) -> None:
    """Offer every drone's pose at `MOCAP_HZ`, its setpoint and keep-alive at the bridge's rates
    (`SAFETY`), from one thread, as the bridge's motion-capture, flight and keep-alive loops."""
    t0 = nxt = time.monotonic()
    due = {Kind.SETPOINT: t0, Kind.KEEPALIVE: t0}
    period = {
        Kind.SETPOINT: 1.0 / SAFETY.setpoint_rate_hz,
        Kind.KEEPALIVE: SAFETY.keepalive_period_s,
    }
    calls = {
        Kind.EXTPOS: lambda cf: lambda: cf.extpos.send_extpos(1.0, 1.0, 0.0),
        Kind.SETPOINT: lambda cf: lambda: cf.commander.send_position_setpoint(1.0, 1.0, 0.0, 0.0),
        Kind.KEEPALIVE: lambda cf: lambda: cf.supervisor.send_emergency_stop_watchdog(),
    }
    while not stop.is_set():
        now = time.monotonic()
        kinds = [Kind.EXTPOS] + [k for k, t in due.items() if now >= t]
        for k in kinds[1:]:
            due[k] += period[k]
        for d, s in scfs.items():
            for k in kinds:
                senders.of(d).put(k, d, calls[k](s.cf))
        nxt += 1.0 / MOCAP_HZ
        time.sleep(max(0.0, nxt - time.monotonic()))


def _stats(folder: Path, radio: str) -> dict:
    """A radio's counters as its process last wrote them (every 0.5 s)."""
    return json.loads((folder / f"{radio}.json").read_text())


def _estop_ms(senders: RadioSenders, scfs: dict, events: Path) -> float:
    """Hand every drone's e-stop to its radio's sender; ms to the last one's ``estop`` event."""
    t0_ns = time.time_ns()
    for d, s in scfs.items():
        senders.of(d).estop(d, s.cf.supervisor.send_emergency_stop)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        seen = {}
        for line in events.read_text().splitlines():
            e = json.loads(line)
            if e["event"] == "estop" and e["t_ns"] >= t0_ns:
                seen.setdefault(e["id"], e["t_ns"])
        if len(seen) == len(scfs):
            return (max(seen.values()) - t0_ns) / 1e6
        time.sleep(0.05)
    return float("nan")


def radio_case(n: int, radios: int, stream_s: float, cache: str, estop_runs: int = 1) -> dict:
    """``n`` drones on ``radios`` simulated radios (see the module docstring); the e-stop of all
    ``estop_runs`` times, each while they stream (the vehicles stay stopped: an e-stop's
    arrival is what is timed, and the radio carries the same streams)."""
    ids = [f"cf{i + 1}" for i in range(n)]
    tmp = Path(tempfile.mkdtemp(prefix="radio-bench-"))
    ports = dict(zip(ids, free_ports(n, socket.SOCK_DGRAM), strict=True))
    events = tmp / "events.jsonl"
    procs = [_start(
        [sys.executable, "-m", "sim_crazyflie", "--mocap-port", "-1", "--events", str(events),
         *(f"--vehicle={d}={ports[d]}@{i % 10},{i // 10},0" for i, d in enumerate(ids))],
        tmp / "crazyflies.log", "sim_crazyflie ready:",
    )]  # fmt: skip
    plans = plan_radios(ids, radios)
    try:
        for name, cmd in radio_commands(plans, ports, (), tmp).items():
            procs.append(_start(cmd, tmp / f"{name}.log", "sim_radio ready:"))
        uris = radio_uris(plans)
        scfs, connect_s = _open_links(uris, cache)
        senders, stop, stream = _streaming(uris, scfs)
        time.sleep(1.0)  # the streams settled
        before = [_stats(tmp, p.name) for p in plans]
        time.sleep(stream_s)
        after = [_stats(tmp, p.name) for p in plans]
        estops = []
        for k in range(estop_runs):
            if k:  # an e-stop holds a drone's packets in its sender: fresh senders, streaming
                senders, stop, stream = _streaming(uris, scfs)
                time.sleep(0.5)
            estops.append(_estop_ms(senders, scfs, events))
            stop.set()
            stream.join()
            senders.stop()
        for s in scfs.values():
            s.close_link()
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=10)
    stats = [json.loads((tmp / f"{p.name}.json").read_text()) for p in plans]
    rates = [a["rate_hz"] for st in stats for a in st["by_address"].values()]
    extpos = [r.get("extpos", 0.0) for r in rates]
    setpoints = [r.get("setpoint", 0.0) for r in rates]
    busiest = -(-n // radios)  # drone i on radio i mod N
    asked_hz = safety_budget(busiest, MOCAP_HZ, SAFETY).extpos_hz  # at most MOCAP_HZ
    return {
        "drones": n,
        "radios": radios,
        "connect_s": round(connect_s, 2),
        "packets_per_s_per_radio": [
            round((b["packets"] - a["packets"]) / (b["uptime_s"] - a["uptime_s"]))
            for a, b in zip(before, after, strict=True)
        ],
        "extpos_hz_mean": round(statistics.fmean(extpos), 1),
        "extpos_hz_min": round(min(extpos), 1),
        "extpos_hz_asked": round(asked_hz, 1),
        "setpoint_hz_min": round(min(setpoints), 1),
        "estop_last_ms": round(estops[0], 1),
        "estop_runs": estop_runs,
        "estop_last_ms_p50": round(statistics.median(estops), 1),
        "estop_last_ms_max": round(max(estops), 1),
    }


def rtf_case(n: int, seconds: float) -> dict:
    """The real-time factor of ``n`` hovering simulated vehicles (see the module docstring)."""
    specs = [VehicleSpec(f"cf{i + 1}", 0, (float(i % 10), float(i // 10), 0.0)) for i in range(n)]
    with SimFleet(specs, mocap_port=0) as fleet:
        sub = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sub.sendto(SUBSCRIBE, ("127.0.0.1", fleet.mocap_port))
        time.sleep(0.5)  # the supervisor ready to fly (it arms a few updates after boot)
        with fleet.lock:
            for vid in fleet.ids:
                fleet.vehicle(vid).hlc_command(
                    "takeoff", height=1.0, yaw=0.0, use_current_yaw=False, duration=1.0
                )
        time.sleep(2.0)  # airborne
        steps0, t0 = fleet.steps, time.monotonic()
        time.sleep(seconds)
        steps, wall = fleet.steps - steps0, time.monotonic() - t0
        airborne = sum(fleet.snapshot(v)["pos"][2] > 0.5 for v in fleet.ids)
        sub.close()
    return {
        "vehicles": n,
        "airborne": airborne,
        "rtf": round(steps * fleet.dt / wall, 3),
        "overruns": fleet.overruns,
    }


def fill_cache(cache: str) -> None:
    """cflib's table cache, filled once over udp:// (what a lab's first connection leaves)."""
    import cflib.crtp  # the deploy extra
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    from deploy import simradio

    cflib.crtp.init_drivers()
    simradio.register()
    with SimFleet([VehicleSpec("cf1", 0)]) as fleet:
        scf = SyncCrazyflie(fleet.uris["cf1"], cf=Crazyflie(rw_cache=cache))
        scf.open_link()
        scf.close_link()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 and 6 drones; RTF at 10 only")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--stream-s", type=float, default=5.0, help="seconds of extpos per case")
    ap.add_argument("--rtf-s", type=float, default=5.0, help="seconds per real-time case")
    ap.add_argument("--estop-runs", type=int, default=1, help="e-stops of all per case")
    ap.add_argument("--case", metavar="NxR", help="only N drones on R radios (e.g. 10x2)")
    args = ap.parse_args(argv)
    if args.estop_runs < 1:
        ap.error(f"--estop-runs must be >= 1, got {args.estop_runs}")
    cases = [(n, r) for n in ((2, 6) if args.quick else (2, 6, 10, 20)) for r in (1, 2)]
    rtf_sizes = (10,) if args.quick else (10, 20, 50)
    if args.case:
        try:
            n, r = (int(x) for x in args.case.lower().split("x"))
        except ValueError:
            ap.error(f"--case: expected NxR (drones x radios), got {args.case!r}")
        if not (1 <= r <= 16 and r <= n <= 100):
            ap.error(f"--case: 1..16 radios and 1..100 drones, at least one a radio: {args.case!r}")
        cases, rtf_sizes = [(n, r)], ()
    cache = tempfile.mkdtemp(prefix="radio-bench-toc-")
    fill_cache(cache)
    out = {"budget_packets_per_s": RADIO_PACKETS_PER_S, "mocap_hz": MOCAP_HZ,
           "radio": [], "rtf": []}  # fmt: skip
    for n, radios in cases:
        out["radio"].append(radio_case(n, radios, args.stream_s, cache, args.estop_runs))
        if not args.json:
            print(out["radio"][-1], flush=True)
    for n in rtf_sizes:
        out["rtf"].append(rtf_case(n, args.rtf_s))
        if not args.json:
            print(out["rtf"][-1], flush=True)
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
