"""Real Zenoh sessions on loopback and real subprocesses for the tests of the processes: a
router in the test process, and the world and the agents started as real processes."""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

from bus_schemas import keys
from bus_schemas.messages import AgentStatus, SchemaError, decode
from runtime.children import child_env, free_endpoint
from runtime.session import BusConfig, open_session, router_config
from tests.support.clis import stop_all

__all__ = ["Bus", "child_env", "free_endpoint"]  # the tests take the helpers from here too


class Bus:
    """A router in the test process plus helpers to start the world and agents as processes."""

    def __init__(self, tmp: Path):
        self.endpoint = free_endpoint()
        self.tmp = tmp
        self.router = open_session(router_config(self.endpoint))
        self.procs: dict[str, subprocess.Popen] = {}
        self.status: dict[str, AgentStatus] = {}
        self.lock = threading.Lock()
        self.router.declare_subscriber(keys.ALL_STATUS, self._on_status)

    def _on_status(self, sample):
        try:
            st = decode(sample.payload.to_bytes(), AgentStatus, key=str(sample.key_expr))
        except SchemaError:
            return
        with self.lock:
            self.status[st.agent_id] = st

    def client(self):
        return open_session(BusConfig(connect=(self.endpoint,)))

    def bus_args(self):
        return ["--mode", "client", "--connect", self.endpoint]

    def start(self, name, module, *args):
        log = open(self.tmp / f"{name}.log", "w")
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", module, *args, *self.bus_args()],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=child_env(),
        )
        return self.procs[name]

    def world(self, scenario, *args):
        self.record = self.tmp / "run.json"
        return self.start(
            "world",
            "sim_world.process",
            "--scenario",
            scenario,
            "--record",
            str(self.record),
            *args,
        )

    def agent(self, agent_id, scenario, *args):
        return self.start(agent_id, "agent.cli", "--id", agent_id, "--scenario", scenario, *args)

    def wait_status(self, pred, timeout=60.0):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            with self.lock:
                snap = dict(self.status)
            if pred(snap):
                return snap
            time.sleep(0.05)
        raise AssertionError(f"condition not met in {timeout} s; statuses: {snap}\n{self.logs()}")

    def logs(self):
        return "\n".join(
            f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(self.tmp.glob("*.log"))
        )

    def read_record(self):
        return json.loads(self.record.read_text())

    def close(self):
        stop_all(self.procs.values(), timeout=5)
        self.router.close()
