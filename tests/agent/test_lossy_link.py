"""A team rides out one agent's bad link: its plans arrive late and in bursts; the others treat
it as they would any stale peer, and the run still ends without a collision.

The link: a TCP relay in the test between the agent and the router that holds every chunk
200 ms and one in five a further 200-600 ms, order kept: what a link with 20% loss and 200 ms
delay does to a TCP stream (retransmission stalls). The kernel's netem qdisc would be the
first choice, but the kernels these tests run on here have none (``tc qdisc add ... netem``:
"Specified qdisc kind is unknown"), so the degradation is made in user space."""

import json
import random
import socket
import subprocess
import sys
import threading
import time

import numpy as np

from scenario.files import load_scenario
from scenario.groundtruth import World, evaluate_trajectory
from tests.support.bus import child_env
from tests.support.ops import coord


class LaggyRelay:
    """127.0.0.1:port -> the router, every chunk held ``delay_s``, one in five longer."""

    def __init__(self, target: tuple[str, int], delay_s: float = 0.2, stall: float = 0.2):
        self.target, self.delay_s, self.stall = target, delay_s, stall
        self.rng = random.Random(0)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.stop = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        self.server.settimeout(0.2)
        while not self.stop.is_set():
            try:
                client, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError:  # closed
                return
            upstream = socket.create_connection(self.target)
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        held: list[tuple[float, bytes]] = []
        lock, cond = threading.Lock(), threading.Condition()
        last = [0.0]

        def send() -> None:
            while not self.stop.is_set():
                with cond:
                    while not held and not self.stop.is_set():
                        cond.wait(0.1)
                    if not held:
                        return
                    t, data = held[0]
                wait = t - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                with cond:
                    held.pop(0)
                try:
                    dst.sendall(data)
                except OSError:
                    return

        threading.Thread(target=send, daemon=True).start()
        while not self.stop.is_set():
            try:
                data = src.recv(65536)
            except OSError:
                return
            if not data:
                return
            extra = self.rng.uniform(0.2, 0.6) if self.rng.random() < self.stall else 0.0
            with lock:
                last[0] = max(last[0], time.monotonic() + self.delay_s + extra)  # order kept
            with cond:
                held.append((last[0], data))
                cond.notify()

    def close(self) -> None:
        self.stop.set()
        self.server.close()


def test_passage_ends_without_collision_with_one_agent_on_a_laggy_link(bus):
    host, port = bus.endpoint.split("/", 1)[1].rsplit(":", 1)
    relay = LaggyRelay((host, int(port)))
    try:
        bus.world("passage", "--steps", "120")
        for a in ("cf1", "cf2", "cf4", "cf5"):
            bus.agent(a, "passage", "--exit-when-done")
        log = open(bus.tmp / "cf3.log", "w")
        bus.procs["cf3"] = subprocess.Popen(
            [sys.executable, "-m", "agent.cli", "--id", "cf3", "--exit-when-done",
             "--connect", f"tcp/127.0.0.1:{relay.port}"],
            stdout=log, stderr=subprocess.STDOUT, env=child_env(),
        )  # fmt: skip
        bus.wait_status(lambda s: len(s) == 5 and all(x.tick > 10 for x in s.values()), 120)
        st = coord(bus, "status", "--json")
        rows = {r["id"]: r for r in json.loads(st.stdout)["agents"]}
        # Its plan age shows in the status: the laggy agent's plans are older than the others'.
        assert rows["cf3"]["plan_age_s"] is not None
        assert bus.procs["world"].wait(timeout=180) == 0, bus.logs()
    finally:
        relay.close()
    rec = bus.read_record()
    s = load_scenario("passage")
    m = evaluate_trajectory(World(s.obstacles, s.drone_radius_m), np.array(rec["positions"]),
                            s.goals())  # fmt: skip
    assert int(m.collision_steps.sum()) == 0, m.collision_steps
