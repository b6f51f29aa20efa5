"""The team as the benchmarks run it: a router in the benchmark's process, and the world and one
agent process per drone as its clients on loopback, started and stopped together.

`coordinator.launch` starts a team too, but owns it to the end of the episode and reports on it
afterwards; a benchmark needs the processes' ids while they run (to sample /proc), their
statuses as they come (`Statuses`), another revision's code (``code``: `crossing.py
--against`), and a team that flies until it is stopped. `bus.py`, `crossing.py` and `soak.py`
start theirs here.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from bus_schemas import keys
from bus_schemas.messages import AgentStatus, SchemaError, decode
from runtime.children import child_env, free_endpoint
from runtime.session import open_session, router_config
from scenario.files import shipped_scenario_text


class Statuses:
    """The latest status of each agent, filled from a subscription on `keys.ALL_STATUS`
    (`on_sample`); a status that does not decode is skipped."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: dict[str, AgentStatus] = {}

    def on_sample(self, sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), AgentStatus, key=str(sample.key_expr))
        except SchemaError:
            return
        with self._lock:
            self._latest[st.agent_id] = st

    def snapshot(self) -> dict[str, AgentStatus]:
        with self._lock:
            return dict(self._latest)

    @staticmethod
    def per_second(
        before: dict[str, AgentStatus], after: dict[str, AgentStatus], count: str
    ) -> list[float]:
        """Each agent's ``count`` (a status field that counts up) a second between two
        snapshots, timed by the statuses' own stamps (a status comes every 0.5 s: timing the
        counts by the window would be off by up to that much)."""
        return [
            (getattr(s, count) - getattr(before[a], count))
            / ((s.stamp_ns - before[a].stamp_ns) / 1e9)
            for a, s in after.items()
            if a in before and s.stamp_ns > before[a].stamp_ns
        ]

    def all_plan(self, n: int) -> bool:
        """Whether ``n`` agents report and every one has published a few plans."""
        snap = self.snapshot()
        return len(snap) == n and all(s.plan_seq > 5 for s in snap.values())


def crossing_file(path: Path, n: int) -> Path:
    """The shipped crossing-N scenario (crossing traffic in a cluttered square, H = 10, so that
    neighbourhoods bound what each agent hears), flown for as long as the benchmark runs."""
    text = shipped_scenario_text(f"crossing-{n}")
    forever = "stop_at_goal = false\nsteps = 100000"
    text, n_sub = re.subn(r"(?m)^steps = .*$", forever, text, count=1)
    if n_sub != 1:
        raise SystemExit(f"crossing-{n}.toml: no steps line to lengthen")
    path.write_text(text)
    return path


class Team:
    """The world (``python -m sim_world.process --scenario SCENARIO *world_args``) and the agents
    ``ids`` (``python -m agent.cli --id ID *agent_args``), clients of a router this process
    opens on a free loopback endpoint; a context manager that stops them all (SIGTERM, then
    SIGKILL after 10 s) and closes the router.

    Each process's stderr goes to ``logs/<name>.log`` (``world`` or the agent's id). With
    ``code``, the processes run that checkout's code (``PYTHONPATH`` and working directory).
    """

    def __init__(
        self,
        scenario: str | Path,
        ids: Sequence[str],
        logs: Path,
        *,
        world_args: Sequence[str] = (),
        agent_args: Sequence[str] = (),
        code: Path | None = None,
    ) -> None:
        self.scenario, self.ids, self.logs, self.code = str(scenario), list(ids), logs, code
        self.world_args, self.agent_args = list(world_args), list(agent_args)
        self.endpoint = free_endpoint()
        self.statuses = Statuses()
        self.procs: dict[str, subprocess.Popen] = {}

    def __enter__(self) -> Team:
        self._router = open_session(router_config(self.endpoint))
        try:
            self._router.declare_subscriber(keys.ALL_STATUS, self.statuses.on_sample)
            self._start(
                "world", ["sim_world.process", "--scenario", self.scenario, *self.world_args]
            )
            # An older checkout (--against REV) may predate agent/cli.py, the agent's entry.
            root = self.code or Path(__file__).resolve().parents[1]
            agent = "agent.cli" if (root / "agent" / "cli.py").exists() else "agent.node"
            for a in self.ids:
                self._start(a, [agent, "--id", a, *self.agent_args])
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            for p in self.procs.values():
                p.terminate()
            for p in self.procs.values():
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
        finally:
            self._router.close()

    def _start(self, name: str, args: list[str]) -> None:
        env = child_env()
        if self.code is not None:
            env["PYTHONPATH"] = str(self.code)
        with open(self.log(name), "w") as err:  # the child keeps its own descriptor
            self.procs[name] = subprocess.Popen(
                [sys.executable, "-m", *args, "--connect", self.endpoint],
                env=env,
                cwd=self.code,  # `-m` looks here first: the code under test, not this checkout
                stdout=subprocess.DEVNULL,
                stderr=err,
            )

    def log(self, name: str) -> Path:
        """The stderr log of process ``name`` (``world`` or an agent's id)."""
        return self.logs / f"{name}.log"

    def agent_pids(self) -> list[int]:
        return [p.pid for name, p in self.procs.items() if name != "world"]

    def exited(self) -> dict[str, int]:
        """The processes that have exited, with their exit codes."""
        return {k: p.returncode for k, p in self.procs.items() if p.poll() is not None}

    def wait_planning(self, timeout_s: float) -> str:
        """Wait until every agent plans (`Statuses.all_plan`); "" then, else why not (the
        timeout, or a process that exited)."""
        deadline = time.monotonic() + timeout_s
        while not self.statuses.all_plan(len(self.ids)):
            if time.monotonic() > deadline:
                got = len(self.statuses.snapshot())
                return f"only {got} of {len(self.ids)} agents planned"
            if self.exited():
                return "a process exited before the team planned"
            time.sleep(0.1)
        return ""
