"""Two simulated Crazyradios, one drone each, through cflib's own radio driver (deploy.simradio):
one radio stalled for 3 s mid-flight (its process SIGSTOPped, then SIGCONT). The other radio's
drone never misses a keep-alive and finishes; the stalled one is reported lost (cflib's 2 s
blocking send, then its link error) and is never flown blind: its motors stop by the
firmware's watchdog, and nothing is sent to it once the radio answers again."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from tests.support.bus import child_env
from tests.support.sitl import Flight


class Radios:
    """One `sim-radio` process per drone of a generated fleet file, its URIs rewritten to them
    (radio://N-like grouping: each drone on a radio of its own)."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen] = {}

    def edit(self, text: str) -> str:
        """The fleet text with each ``udp://127.0.0.1:PORT`` on a simulated radio of its own."""
        for k, port in enumerate(re.findall(r'uri = "udp://127\.0\.0\.1:(\d+)"', text)):
            address = f"E7E7E7E7{k + 1:02X}"
            proc = subprocess.Popen(
                [sys.executable, "-m", "sim_crazyflie.radio_cli", "--vehicle", f"{address}={port}"],
                stdout=subprocess.PIPE,
                stdin=subprocess.DEVNULL,
                text=True,
                env=child_env(),
            )
            line = proc.stdout.readline()  # "sim_radio ready: simradio://127.0.0.1:RPORT ..."
            uri = line.split()[-1].split("=", 1)[1]
            self.procs[f"cf{k + 1}"] = proc
            text = text.replace(f'"udp://127.0.0.1:{port}"', f'"{uri}"')
        return text

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                p.terminate()
                p.wait(timeout=10)


@pytest.fixture
def radio_flight(bus):
    radios = Radios()
    f = Flight(bus, "swap-gap", edit_fleet=radios.edit)
    try:
        yield f, radios
    finally:
        f.close()
        radios.close()


def watch_keepalives(flight: Flight, vid: str, stop: threading.Event, out: dict) -> None:
    """The longest time the vehicle's e-stop watchdog went unfed [s] (its own clock)."""
    v = flight.sim.vehicle(vid)
    while not stop.wait(0.02):
        age = flight.sim.call(lambda: v.t - (v.supervisor.wdog_t or v.t))
        out["max_gap_s"] = max(out.get("max_gap_s", 0.0), age)


def test_a_radio_stalled_3_s_holds_only_its_own_drone(radio_flight):
    flight, radios = radio_flight
    deploy = flight.start_deploy()
    flight.wait_airborne(timeout=90)
    stop, gaps = threading.Event(), {}
    watcher = threading.Thread(target=watch_keepalives, args=(flight, "cf2", stop, gaps))
    watcher.start()
    before = flight.streamed("cf2")
    t_stop_ns = time.time_ns()
    os.kill(radios.procs["cf1"].pid, signal.SIGSTOP)
    time.sleep(3.0)
    os.kill(radios.procs["cf1"].pid, signal.SIGCONT)
    t_cont_ns = time.time_ns()
    time.sleep(1.0)
    stop.set()
    watcher.join()
    assert gaps["max_gap_s"] < 0.5, gaps  # fed every 0.1 s; the firmware cuts at 1 s
    assert flight.streamed("cf2") - before >= 3.5 * 20, "cf2's setpoints streamed throughout"
    assert not flight.events("cf2", "estop-watchdog")
    off = flight.sim.wait_event("motors-off", "cf1", timeout=1.0, since_ns=t_stop_ns)
    assert off is not None and (off["t_ns"] - t_stop_ns) / 1e9 < 2.0, off
    late = [e for e in flight.events("cf1") if e["t_ns"] > t_cont_ns]
    assert not any(e["event"] in ("motors-on", "takeoff") for e in late), late
    assert flight.sim.counters("cf1")["setpoints"].get("position", 0) == flight.streamed("cf1")
    try:  # the world ends at cf2's goal: cf1 is not waited for
        code = deploy.wait(timeout=120)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"deploy fly did not end:\n{flight.logs()}") from None
    assert code == 0, flight.logs()
    summary = json.loads((flight.tmp / "flight.json").read_text())["drones"]
    assert summary["cf1"]["final_phase"] == "lost", summary["cf1"]
    assert summary["cf2"]["final_phase"] == "landed" and summary["cf2"]["error"] == ""
    assert summary["cf2"]["extpos_rate_hz"] >= 50, summary["cf2"]
    # cf2 reached its goal: cf1's agent plans on, but its drone is down, a fixed obstacle
    record = json.loads((flight.tmp / "run.json").read_text())
    assert record["reason"] == "all drones at their goals", record["reason"]
