"""`coordinator launch SCENARIO`: the distributed run, one OS process per agent plus the world.

The launcher hosts the embedded bus: a Zenoh router on ``tcp/127.0.0.1:7447`` (``--listen``
changes it), which the world and the agents join as clients, and which `coordinator status` in
another terminal finds without flags. It shows progress from the world's state, stops every
process cleanly on Ctrl-C, and prints the same summary as the in-process mode.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bus_schemas import keys
from bus_schemas.messages import SchemaError, WorldState, decode
from coordinator.certificates import KeysError, init_keys, load_keys
from coordinator.record import Recorder
from coordinator.sitl import radio_commands, radio_rates, takeoff_ticks, write_fleet
from coordinator.summary import airborne_mask, record_airborne, record_to_result, summarize
from coordinator.view import ViewError, ViewThread
from runtime.children import child_env
from runtime.session import (
    DEFAULT_ENDPOINT,
    BusConfig,
    BusConfigError,
    bus_to_args,
    open_session,
    router_config,
)
from runtime.supervision import child_preexec, launched_env
from scenario.files import Scenario
from scenario.resolved import write_scenario


class LaunchError(RuntimeError):
    """Raised when the distributed run cannot start or a process fails; the message says which."""


@contextlib.contextmanager
def launch_keys(
    secure: bool, keys_dir: Path | None, agents: list[str]
) -> Iterator[Path | None]:
    """The key set of a secured launch: ``keys_dir`` (which must hold every agent), or a fresh one
    in a private temp folder, removed when the run ends; None when not ``secure``.

    Raises:
        LaunchError: ``keys_dir`` without ``secure``, a key set missing an agent, or a bad one.
    """
    if not secure:
        if keys_dir is not None:
            raise LaunchError("--keys selects the key set of --secure: add --secure")
        yield None
        return
    try:
        if keys_dir is not None:
            keyset = load_keys(keys_dir)
            missing = sorted(set(agents) - set(keyset.agents))
            if missing:
                # A folder without a CA is not a key set yet: `keys add` needs the CA's key.
                make = "init" if not keyset.ca.exists() else "add"
                raise LaunchError(
                    f"--keys {keys_dir}: no identity for {', '.join(missing)} "
                    f"(coordinator keys {make} {keys_dir} --agents {','.join(missing)})"
                )
            yield keys_dir
            return
        with tempfile.TemporaryDirectory(prefix="ibr-keys-") as tmp:
            folder = Path(tmp) / "keys"
            init_keys(folder, agents)
            yield folder
    except KeysError as e:
        raise LaunchError(str(e)) from None


@dataclasses.dataclass(frozen=True)
class DistributedRun:
    """What to launch: the scenario as resolved by the launcher (overrides applied; the world
    reads it whole from a file of the run's folder, the agents build themselves from the
    world's map), and how to run it."""

    scenario: Scenario
    lockstep: bool = False
    endpoint: str = DEFAULT_ENDPOINT
    progress: bool = False
    record: Path | None = None
    sitl: bool = False
    sitl_mocap: tuple[str, ...] = ()  # sim_crazyflie's --mocap-* flags (`sitl_mocap_args`)
    radios: int = 0  # with sitl: the drones on this many simulated radios (0: udp:// links)
    radio_loss: tuple[float, ...] = ()  # the loss of radio 0, 1, ... (0 beyond them)
    keys_dir: Path | None = None  # a secured run: mutual TLS and the router's ACL
    view: bool = False  # show the run live in the rerun viewer
    view_save: Path | None = None  # and/or save that view to an .rrd file
    run_dir: Path | None = None  # keep the run's files here (default: a temporary folder)
    agent_nice: int = 0  # the agents' CPU niceness (`AGENT_NICE_SITL`: the flight path first)

    @property
    def clock(self) -> str:
        return "lockstep" if self.lockstep else "free"

    @property
    def mode(self) -> str:
        return "distributed-sitl" if self.sitl else f"distributed-{self.clock}"


def _terminate(procs: list[subprocess.Popen], grace_s: float = 2.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    t_end = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(timeout=max(0.05, t_end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def start_timeout_s(scenario: Scenario) -> int:
    """How long the world waits for the agents, and `deploy fly` for their first plans [s]: a
    big team on a small machine takes a while to start (every process imports numba)."""
    return max(60, 5 * len(scenario.ids))


def sitl_mocap_args(text: str) -> tuple[str, ...]:
    """The simulated motion capture's imperfections for ``--sitl``: ``text`` holds
    ``sim_crazyflie``'s ``--mocap-*`` flags (noise, latency, dropout, occlusions, swaps, seed),
    passed on to it; the simulator checks their values when it starts.

    Raises:
        LaunchError: a flag that is not a ``--mocap-*`` one (``--mocap-port`` is the launch's).
    """
    try:
        argv = tuple(shlex.split(text))
    except ValueError as e:
        raise LaunchError(f"--sitl-mocap {text!r}: {e}") from None
    for a in argv:
        flag = a.partition("=")[0]
        if a.startswith("-") and (not flag.startswith("--mocap-") or flag == "--mocap-port"):
            raise LaunchError(
                f"--sitl-mocap takes sim_crazyflie's --mocap-* flags (not --mocap-port), "
                f"got {a!r}"
            )
    return argv


def child_commands(run: DistributedRun, tmpdir: Path) -> dict[str, list[str]]:
    """The command line of every process of the run, in the order they start: (with ``sitl``
    the simulated Crazyflies,) the world, one agent per drone (, and ``deploy fly``).

    The resolved scenario is written to ``tmpdir/scenario.toml`` for the world, which serves
    it in its map; each agent builds itself from that map and is given the scenario's name
    only. With ``sitl`` the world's T grows by the take-off's ticks.
    """
    client = BusConfig(mode="client", connect=(run.endpoint,), keys_dir=run.keys_dir)

    def bus(identity: str) -> list[str]:
        return bus_to_args(client, identity)

    s = run.scenario
    py = [sys.executable, "-m"]
    cmds: dict[str, list[str]] = {}
    flown = s
    world_mode: list[str] = []
    if run.sitl:
        fleet, ports, mocap_port, radios = write_fleet(s, tmpdir, run.radios)
        cmds["crazyflies"] = [
            *py,
            "sim_crazyflie",
            "--mocap-port",
            str(mocap_port),
            "--events",
            str(tmpdir / "crazyflies.jsonl"),
            *run.sitl_mocap,
            *(f"--vehicle={a.id}={ports[a.id]}@{a.start[0]},{a.start[1]},0" for a in s.agents),
        ]
        cmds.update(radio_commands(radios, ports, run.radio_loss, tmpdir))
        world_mode = ["--world-mode", "mocap", "--mocap-type", "sitl"]
        world_mode += ["--mocap-host", f"127.0.0.1:{mocap_port}"]
        flown = s.with_overrides(steps=s.episode.steps + takeoff_ticks(s, run.radios))
    scenario_file = write_scenario(flown, tmpdir / "scenario.toml")
    cmds["world"] = [
        *py,
        "sim_world.process",
        "--scenario",
        str(scenario_file),
        "--clock",
        run.clock,
        "--record",
        str(tmpdir / "run.json"),
        *world_mode,
        # A big team takes a while to start on a small machine (every process imports numba).
        "--start-timeout-s",
        str(start_timeout_s(s)),
        *bus("world"),
    ]
    for a in s.ids:
        cmds[a] = [*py, "agent.cli", "--id", a, "--scenario", s.name, "--exit-when-done", *bus(a)]
    if run.sitl:
        flight = str(tmpdir / "flight.json")
        cmds["deploy"] = [
            *py, "deploy.cli", "fly", str(fleet), "--summary", flight,
            "--start-timeout-s", str(start_timeout_s(s)), *bus("deploy"),
        ]  # fmt: skip
    return cmds


EXIT_BAD_INPUT = 2  # a process's exit code for input it refused (sim-world's EXIT_USAGE)
EXIT_INTERRUPTED = 130  # a process's exit code after SIGINT

VEHICLES_OUTLIVE_S = 2.0  # the e-stop watchdog's 1 s (supervisor.c) and a fall from 2 m

# A child that must be up before the next starts, and the line its log shows when it is.
READY = {
    "crazyflies": "sim_crazyflie ready:",
    **{f"radio-{k}": "sim_radio ready:" for k in range(16)},
}


class _Team:
    """The child processes of a run, each logging to its own file in ``logdir``."""

    def __init__(self, cmds: dict[str, list[str]], logdir: Path, nice: dict[str, int]) -> None:
        """``nice``: the CPU niceness some children start with (`child_preexec`)."""
        self.logdir = logdir
        self.logs = {}
        self.procs: dict[str, subprocess.Popen] = {}
        try:
            for name, cmd in cmds.items():
                self.logs[name] = open(logdir / f"{name}.log", "w")
                self.procs[name] = subprocess.Popen(
                    cmd,
                    stdout=self.logs[name] if name in READY else subprocess.DEVNULL,
                    stderr=self.logs[name],
                    stdin=subprocess.DEVNULL,
                    env=launched_env(child_env()),
                    preexec_fn=child_preexec(nice.get(name, 0)),  # dies with its launcher
                    # Its own process group: a terminal's Ctrl-C reaches the launcher alone,
                    # which ends the run in order (`_Team.close`), the drones landed first.
                    process_group=0,
                )
                if name in READY:
                    self._wait_ready(name, READY[name], 20.0)
        except BaseException:
            self.close()
            raise

    def _wait_ready(self, name: str, marker: str, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        while marker not in (self.logdir / f"{name}.log").read_text():
            if self.procs[name].poll() is not None or time.monotonic() > t_end:
                raise LaunchError(
                    f"{name} did not start (exit code {self.procs[name].poll()}):\n"
                    + self.log_tail(name, 2000)
                )
            time.sleep(0.05)

    def log_tail(self, name: str, n: int) -> str:
        return (self.logdir / f"{name}.log").read_text()[-n:]

    def wait_others(self, timeout_s: float) -> None:
        """Give the agents (and the bridge, landing) ``timeout_s`` to exit by themselves after
        the world ended."""
        t_end = time.monotonic() + timeout_s
        for name, p in self.procs.items():
            if name in ("world", *READY):
                continue
            try:
                p.wait(timeout=max(0.05, t_end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass

    def lost_part(self, warming_up: bool) -> tuple[str, int] | None:
        """``(name, exit code)`` of a part the run cannot go on without, if one has died while
        the world runs: the simulated Crazyflies at any time, `deploy fly` unless it finished
        its flight (exit 0: every drone down), an agent during the warm-up (once the clock
        runs, the world flies on without a lost agent and says so)."""
        for name, p in self.procs.items():
            code = p.poll()
            if name == "world" or code is None:
                continue
            if name in READY or (name == "deploy" and code != 0) or warming_up:
                return name, code
        return None

    def close(self) -> None:
        """Stop every process still running, the simulated Crazyflies last: they are the
        drones, and must outlive the bridge that lands them by the firmware's e-stop watchdog
        (`VEHICLES_OUTLIVE_S`): a drone a dead bridge left in the air then stops its motors
        and falls, as it would on hardware, rather than vanishing in flight."""
        _terminate([p for k, p in self.procs.items() if k not in READY])
        if any(k in READY and p.poll() is None for k, p in self.procs.items()):
            time.sleep(VEHICLES_OUTLIVE_S)
        _terminate([p for k, p in self.procs.items() if k in READY])
        for f in self.logs.values():
            f.close()


class _Watch:
    """What the launcher sees of the world's states: the progress bar's tick, and each tick's
    first state, from which a run whose world died is summarised as far as it went."""

    def __init__(self) -> None:
        self.tick = 0
        self.first: dict[int, WorldState] = {}
        self.lock = threading.Lock()

    def on_state(self, sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), WorldState, key=keys.WORLD_STATE)
        except SchemaError:
            return
        with self.lock:
            self.tick = st.tick
            self.first.setdefault(st.tick, st)

    def record(self, scenario: Scenario, reason: str) -> dict[str, Any]:
        """A run record (as the world writes it) from the states seen; before the first state
        (a part lost during the warm-up) the drones are where they start, and nothing was
        flown."""
        ids = scenario.ids
        with self.lock:
            states = [self.first[t] for t in sorted(self.first)]
        if states:
            pos = np.array(
                [[next(d.position for d in st.drones if d.id == a) for a in ids] for st in states]
            ).reshape(-1, len(ids), 3)
        else:
            pos = np.array([[a.start for a in scenario.agents]], dtype=np.float64)
        reached = [
            next((st.tick for st in states for d in st.drones if d.id == a and d.reached), -1)
            for a in ids
        ]
        steps = max(len(pos) - 1, 0)
        return {
            "steps": steps,
            "reason": reason,
            "positions": pos.tolist(),
            "actions": (np.diff(pos, axis=0) / scenario.limits.dt_s).tolist(),
            "ess": np.zeros((steps, len(ids))).tolist(),
            "reached_step": reached,
            "lost_at_step": {},
            "presence": [],
            "bad_messages": {},
        }


def _follow(
    router, team: _Team, run: DistributedRun, stop: threading.Event
) -> tuple[_Watch, tuple[str, int] | None]:
    """Show the world's ticks as a progress bar until the world exits, ``stop`` is set, or a
    part the run needs dies (`_Team.lost_part`): then the world is interrupted (it writes its
    record, and a bridge lands its drones on the world's end) and that part is returned."""
    watch = _Watch()
    sub = router.declare_subscriber(keys.WORLD_STATE, watch.on_state)
    s = run.scenario
    world = team.procs["world"]
    bar = tqdm(
        total=s.episode.steps,
        desc=f"{s.name} ({run.clock})",
        unit="tick",
        disable=not run.progress,
        leave=False,
        file=sys.stderr,
    )
    shown, lost = 0, None
    while world.poll() is None and not stop.is_set():
        lost = team.lost_part(warming_up=watch.tick == 0)
        if lost is not None:
            break
        if watch.tick > shown:
            bar.update(watch.tick - shown)
            shown = watch.tick
        stop.wait(0.05)
    if world.poll() is None:  # a lost part, or Ctrl-C: the world ends its episode, its record
        world.send_signal(signal.SIGINT)  # written, and a bridge lands on the world's end
        try:
            world.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            pass  # team.close() ends it
    bar.close()
    sub.undeclare()
    return watch, lost


@contextlib.contextmanager
def _run_folder(keep: Path | None) -> Iterator[Path]:
    """The run's folder (every process's log, the resolved scenario, the fleet file, the
    simulated Crazyflies' events, the world's record): ``keep``, made if missing and left
    in place, or a temporary one removed at the end."""
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        yield keep
        return
    with tempfile.TemporaryDirectory(prefix="ibr-run-") as tmp:
        yield Path(tmp)


def run_distributed(
    run: DistributedRun, stop: threading.Event
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Launch the world and one agent process per drone; return (run record, summary).

    A part that dies at any moment, the warm-up included, ends it (`_Team.lost_part`: the
    world, the simulated Crazyflies, `deploy fly`, or an agent before the clock starts): the
    summary covers what was flown so far (the ticks the launcher saw, or the world's record),
    its ``end_reason`` says which part was lost when, and ``part_lost`` names it.

    ``stop`` (Ctrl-C) ends the run in order: the world ends its episode (``end_reason``
    ``interrupted``), `deploy fly` lands the drones, the agents stop, the simulated Crazyflies
    last; the summary covers what was flown.

    Raises:
        LaunchError: the bus cannot be opened, a part fails to start (the simulated Crazyflies
            never ready), or the world refuses its input.
    """
    s = run.scenario
    with _run_folder(run.run_dir) as tmpdir:
        try:
            router = open_session(
                router_config(run.endpoint, keys_dir=run.keys_dir, agent_ids=tuple(s.ids))
            )
        except BusConfigError as e:
            raise LaunchError(
                f"{e}\n(is another run using {run.endpoint}? pass --listen tcp/127.0.0.1:PORT)"
            ) from None
        with router:
            recorder, viewer = _observers(router, run)
            t0 = time.monotonic()
            team = _Team(child_commands(run, tmpdir), tmpdir, dict.fromkeys(s.ids, run.agent_nice))
            try:
                watch, lost = _follow(router, team, run, stop)
                if stop.is_set() and run.sitl:
                    print("coordinator: interrupted: landing the drones", file=sys.stderr)
                # Landing and the links' settling take up to about 8 s after the world ends.
                team.wait_others(30.0 if run.sitl else 5.0)
            finally:
                team.close()
                if recorder is not None:
                    recorder.close()
                if viewer is not None:
                    viewer.close()
            wall = time.monotonic() - t0
            record, part_lost = _run_record(
                run, team, watch, tmpdir / "run.json", lost, interrupted=stop.is_set()
            )
            flight = _flight(team, tmpdir / "flight.json") if run.sitl else None
            if run.sitl and flight is None and not part_lost:
                # The world ended its episode, but `deploy fly` died or hung past its landing
                # (`team.close` stopped it) before writing its flight summary.
                part_lost = "deploy"
                code = team.procs["deploy"].returncode
                record["reason"] = (
                    f"{record['reason']}; then deploy lost before its flight summary "
                    f"(exit code {code})"
                )
                print(f"coordinator: deploy fly:\n{team.log_tail('deploy', 2000)}", file=sys.stderr)
            errors = {  # read before the run's folder goes
                a: team.log_tail(a, 1000)
                for a in s.ids
                if team.procs[a].returncode not in (0, -15, 130)
            }
    summary = _summary(run, record, flight, wall, part_lost=part_lost, agent_errors=errors)
    if recorder is not None:
        summary["recording"] = {
            "file": str(run.record),
            "messages": recorder.written,
            "dropped": recorder.dropped,
        }
    return record, summary


def _observers(router, run: DistributedRun) -> tuple[Recorder | None, ViewThread | None]:
    """The recorder (``--record``) and the viewer (``--view``, ``--view-save``) of the run."""
    recorder = viewer = None
    if run.record is not None:
        recorder = Recorder(router, run.record)
    if run.view or run.view_save is not None:
        try:
            viewer = ViewThread(router, save=run.view_save, spawn=run.view)
        except ViewError as e:
            raise LaunchError(f"--view: {e}") from None
    return recorder, viewer


def _run_record(
    run: DistributedRun,
    team: _Team,
    watch: _Watch,
    path: Path,
    lost: tuple[str, int] | None,
    *,
    interrupted: bool,
) -> tuple[dict[str, Any], str]:
    """The world's run record and the part lost (``""``, ``"world"``, or the part `_follow`
    saw die): a world that died is summarised from the states the launcher saw, the warm-up
    included (nothing flown). A world that refused its input (exit 2 before its first state)
    is an error of the launch, with the world's reason."""
    world = team.procs["world"]
    tick = watch.tick or None  # tick 0: the clock has not started
    when = "during the warm-up" if tick is None else f"at tick {tick}"
    if lost is not None:
        name, code = lost
        record = json.loads(path.read_text()) if path.exists() else watch.record(run.scenario, "")
        record["reason"] = f"{name} lost {when} (exit code {code})"
        return record, name
    if world.returncode in (0, EXIT_INTERRUPTED) and path.exists():  # interrupted: Ctrl-C
        return json.loads(path.read_text()), ""
    if interrupted:  # before the world could write its record
        return watch.record(run.scenario, "interrupted"), ""
    if tick is None and world.returncode == EXIT_BAD_INPUT:
        tail = team.log_tail("world", 2000)
        raise LaunchError(f"sim-world exited with code {world.returncode}:\n{tail}")
    reason = f"world lost {when} (exit code {world.returncode})"
    return watch.record(run.scenario, reason), "world"


def _flight(team: _Team, path: Path) -> dict[str, dict] | None:
    """The bridge's flight summary per drone (``deploy fly --summary``); None when the bridge
    did not write it (a lost part ended the run first, or `deploy fly` itself was lost)."""
    if not path.exists():
        return None
    drones = json.loads(path.read_text())["drones"]
    for drone, rates in radio_rates(team.logdir, (team.logdir / "fleet.toml").read_text()).items():
        drones.get(drone, {}).update(rates)
    return drones


FLIGHT_FIELDS = (
    "took_off",
    "landed",
    "final_phase",
    "setpoint_rate_hz",
    "extpos_rate_hz",
    "radio",
    "max_tracking_error_m",
    "airborne_ticks",
    "reason",
    "error",
)


def _summary(
    run: DistributedRun,
    record: dict[str, Any],
    flight: dict[str, dict] | None,
    wall_s: float,
    *,
    part_lost: str,
    agent_errors: dict[str, str],
) -> dict[str, Any]:
    """The summary of a distributed run from the world's record (and the bridge's flight)."""
    s = run.scenario
    result = record_to_result(record, len(s.ids), s.episode.horizon_steps)
    airborne = (
        record_airborne(record, result.steps)
        if flight is None
        else airborne_mask(flight, s.ids, result.steps)
    )
    summary = summarize(
        s, result, mode=run.mode, wall_time_s=wall_s, airborne=airborne, goals=record.get("goals")
    )
    in_force, changes = record.get("in_force", {}), record.get("changes", {})
    for a in summary["agents"]:  # what was flown: the settings in force at the end
        now = in_force.get(a["id"])
        if now is not None:
            a["prior"] = now["prior"]
            a["kl_budget_bits"] = now["kl_budget_bits"]
            if now["beta"] is not None:
                a["beta"] = now["beta"]
            if now["goal"] is not None:
                a["goal"] = now["goal"]
        a["changes"] = changes.get(a["id"], [])
        a["lost_at_step"] = record["lost_at_step"].get(a["id"])
        if flight is not None:
            f = flight.get(a["id"], {})
            a["flight"] = {k: f.get(k) for k in FLIGHT_FIELDS}
    summary["end_reason"] = record["reason"]
    summary["part_lost"] = part_lost
    summary["secured"] = run.keys_dir is not None
    summary["lost_agents"] = record["lost_at_step"]
    summary["presence"] = record.get("presence", [])
    summary["world_bad_messages"] = record["bad_messages"]
    summary["agent_errors"] = agent_errors
    return summary
