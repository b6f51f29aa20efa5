"""A process that waits on its stop event stops on SIGTERM, however many come and whenever
they land: the handler must not take the event's lock, which the waiting main thread may hold
(a world hung that way for good after its launcher's kill -9)."""

import os
import signal
import subprocess
import sys
import time

from runtime.process import fetch_world_map
from runtime.session import BusConfig, open_session, router_config
from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console, stop_all

CHILD = """
from runtime.process import stop_on_signals
with stop_on_signals() as stop:
    print("ready", flush=True)
    while not stop.wait(0.0005):
        pass
print("stopped", flush=True)
"""


def test_a_storm_of_sigterms_stops_a_process_waiting_on_its_stop_event():
    for _ in range(8):
        p = subprocess.Popen(
            [sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True, env=child_env()
        )
        assert p.stdout.readline().strip() == "ready"
        for _ in range(400):
            time.sleep(0.00005)
            try:
                os.kill(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                break
        try:
            out, _ = p.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            raise AssertionError("the process hung in its signal handler") from None
        # Stopped, or past the block (Python's own handler back) ended by a later SIGTERM.
        assert (p.returncode == 0 and out.strip() == "stopped") or p.returncode == -signal.SIGTERM


def test_a_process_started_before_the_router_waits_for_it_and_says_so(tmp_path):
    """Hand-started processes need no order: the world, started first, waits for the bus."""
    ep = free_endpoint()
    err = tmp_path / "world.log"
    with open(err, "w") as f:
        world = subprocess.Popen(
            [*console("sim-world", "sim_world.process"), "--scenario", "swap-gap", "--connect", ep],
            stdout=subprocess.DEVNULL, stderr=f, env=child_env(), stdin=subprocess.DEVNULL,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while "waiting up to 30 s for the bus" not in err.read_text():
            assert world.poll() is None, err.read_text()
            assert time.monotonic() < deadline, err.read_text()
            time.sleep(0.2)
        with open_session(router_config(ep)), open_session(BusConfig(connect=(ep,))) as me:
            world_map = fetch_world_map(me, timeout_s=30)
            assert world_map.scenario == "swap-gap"
            assert world.poll() is None, "the world found the bus and serves its map"
    finally:
        stop_all([world])
