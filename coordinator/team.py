"""The Python API for a lab's own scripts: a team on the bus, its status as typed records, its
commands, waiting on what happens, and a run's summary.

    from coordinator import Team

    with Team.launch("swap-gap", no_stop_at_goal=True) as team:     # a run, ended on exit
        team.wait_until(lambda s: all(a.state == "planning" for a in s.agents), timeout_s=60)
        team["cf2"].set_prior("informed:sigma=0.3")
        team.wait_until(lambda s: all(a.at_goal for a in s.agents), timeout_s=60)
    print(team.summary().success)

    with Team.connect() as team:                                    # a run going elsewhere
        print(team.status())

One Zenoh session serves every call of a `Team` (on a secured bus, one TLS handshake). The
records are the same as ``coordinator status --json`` and ``coordinator launch --json`` print:
`TeamStatus` and `RunSummary` hold the same fields under the same names (msgspec converts one
into the other and back), and the command line is built on these same calls.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from bus_schemas import keys
from bus_schemas.commands import BY_KIND, ESTOP, LAND, PAUSE, RESUME, SET_BETA, SET_BUDGET, SET_GOAL
from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
from bus_schemas.messages import (
    Command,
    CommandAck,
    SchemaError,
    WorldMap,
    WorldState,
    decode,
    encode,
)
from coordinator.launch import DistributedRun, LaunchError, launch_keys, run_distributed
from coordinator.ops import OpError, build_command, collect_status, send_command, set_prior_command
from coordinator.records import (
    AgentRecord,
    RunSummary,
    TeamStatus,
    run_summary,
    team_status,
)
from ibr_limits import check_beta, check_point
from runtime.children import free_endpoint
from runtime.session import (
    DEFAULT_ENDPOINT,
    BusConfig,
    BusConfigError,
    BusFlags,
    open_session,
)
from scenario.files import Scenario, load_scenario
from scenario.overrides import Overrides


class TeamError(RuntimeError):
    """Raised when the team cannot be reached, a command is refused, or a wait runs out; the
    message says which drone and why."""


class CommandRefusedError(TeamError):
    """Raised when a command is answered with a refusal (or not at all); ``acks`` holds what
    came back."""

    def __init__(self, message: str, acks: list[CommandAck]) -> None:
        super().__init__(message)
        self.acks = acks


class WaitTimeoutError(TeamError, TimeoutError):
    """Raised when `Team.wait_until` runs out of time; ``last`` is the last status seen."""

    def __init__(self, message: str, last: TeamStatus | None) -> None:
        super().__init__(message)
        self.last = last


class Drone:
    """One agent of the team (and its Crazyflie, where one flies): ``team["cf2"]``. Each call
    sends one command and returns its acks once every answerer said ok.

    Raises (every method):
        CommandRefusedError: an answerer refused, or none answered.
    """

    def __init__(self, team: Team, agent_id: str) -> None:
        self._team, self.id = team, agent_id

    def __repr__(self) -> str:
        return f"Drone({self.id!r})"

    def status(self) -> AgentRecord:
        """This agent's record of a fresh `Team.status`."""
        return self._team.status()[self.id]

    def set_prior(self, spec: str) -> list[CommandAck]:
        """Swap the prior at runtime (``informed:sigma=0.3``; ``informed:model=FILE.onnx``
        sends the file over the bus)."""
        return self._team.send(set_prior_command(self.id, spec))

    def set_beta(self, beta: float) -> list[CommandAck]:
        """A fixed rationality level (drops a budget)."""
        return self._team.send(build_command(SET_BETA, self.id, beta=check_beta(beta)))

    def set_budget(self, bits: float) -> list[CommandAck]:
        """An information budget [bits] instead of a fixed beta."""
        return self._team.send(build_command(SET_BUDGET, self.id, budget_bits=float(bits)))

    def set_goal(self, x_m: float, y_m: float, z_m: float) -> list[CommandAck]:
        """A new goal [m, world frame]."""
        goal = check_point((x_m, y_m, z_m), "the goal")
        return self._team.send(build_command(SET_GOAL, self.id, goal=goal))

    def pause(self) -> list[CommandAck]:
        """Hold position (the agent keeps publishing a plan that holds)."""
        return self._team.send(build_command(PAUSE, self.id))

    def resume(self) -> list[CommandAck]:
        """Plan again after `pause`."""
        return self._team.send(build_command(RESUME, self.id))

    def land(self) -> list[CommandAck]:
        """Land this drone (its Crazyflie first, where one flies)."""
        return self._team.send(build_command(LAND, self.id))

    def estop(self) -> list[CommandAck]:
        """Emergency stop: motors off at once, highest priority, no confirmation."""
        return self._team.send(build_command(ESTOP, self.id))


class Team:
    """A team on the bus, through one session; a context manager that closes it (and ends the
    run it launched). Make one with `Team.connect` or `Team.launch`."""

    def __init__(self, session: zenoh.Session, bus: BusConfig) -> None:
        self._session, self.bus = session, bus
        self._run: _LaunchedRun | None = None
        # The newest map and world state seen, so that a status taken after the world ended
        # still says who reached the goal (`collect_status`'s known_map and known_state).
        self._map: WorldMap | None = None
        self._state: WorldState | None = None
        self._follow = session.declare_subscriber(keys.WORLD_STATE, self._on_state)

    @property
    def session(self) -> zenoh.Session:
        """The team's Zenoh session (for a recorder or a subscriber of one's own)."""
        return self._session

    # -- opening and closing --

    @classmethod
    def connect(
        cls,
        *,
        connect: Sequence[str] = (DEFAULT_ENDPOINT,),
        mode: str = "client",
        listen: Sequence[str] = (),
        config: str | Path | None = None,
        keys: str | Path | None = None,
        identity: str | None = "coordinator",
        wait_s: float = 10.0,
    ) -> Team:
        """A session on the bus, with the same settings as the command line's flags
        (``--connect``, ``--mode``, ``--listen``, ``--config``, ``--keys``, ``--identity``).
        Waits up to ``wait_s`` for the router to listen.

        Raises:
            TeamError: bad settings, or no bus within ``wait_s``.
        """
        flags = BusFlags(
            mode=mode,  # type: ignore[arg-type]
            connect=tuple(connect),
            listen=tuple(listen),
            config=None if config is None else Path(config),
            keys=None if keys is None else Path(keys),
            identity=identity,
        )
        try:
            bus = flags.to_bus(identity="coordinator")
        except BusConfigError as e:
            raise TeamError(str(e)) from None
        return cls(_open_waiting(bus, wait_s), bus)

    @classmethod
    def launch(
        cls,
        scenario: str | Path | Scenario,
        *,
        overrides: Overrides | None = None,
        lockstep: bool = False,
        sitl: bool = False,
        record: str | Path | None = None,
        no_stop_at_goal: bool = False,
        endpoint: str | None = None,
        secure: bool = False,
        keys: str | Path | None = None,
        ready_timeout_s: float = 120.0,
    ) -> Team:
        """Start a run as `coordinator launch` does (the world, one process per agent, the
        embedded router; with ``sitl`` simulated Crazyflies and ``deploy fly``), connect to
        it, and wait until every agent has a plan. Leaving the ``with`` block ends the run
        (the drones land first); `summary` waits for its end and returns the summary.

        ``scenario`` is a shipped name, a file, or a `Scenario`; ``overrides`` apply to it
        (``Overrides(seed=3, beta=0.5)``); ``no_stop_at_goal`` keeps the team flying once at
        its goals (for scripts that operate a live team). ``endpoint`` defaults to a free
        loopback port, so scripts can run side by side. ``secure`` secures the run as
        ``--secure`` does (mutual TLS and the router's ACL; a fresh key set, or ``keys``, which
        must hold every agent), and this team speaks to it as ``coordinator``.

        Raises:
            TeamError: a bad scenario, a run that does not start, or no plan within
                ``ready_timeout_s``.
        """
        try:
            s = scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))
            ov = overrides or Overrides()
            if no_stop_at_goal:
                ov = dataclasses.replace(ov, stop_at_goal=False)
            s = s.with_overrides(ov).with_overrides(order="simultaneous")
        except ValueError as e:
            raise TeamError(str(e)) from None
        cleanup = contextlib.ExitStack()
        try:
            keys_dir = cleanup.enter_context(
                launch_keys(secure, None if keys is None else Path(keys), s.ids)
            )
        except LaunchError as e:
            raise TeamError(str(e)) from None
        run = DistributedRun(
            scenario=s,
            lockstep=lockstep,
            endpoint=endpoint or free_endpoint(),
            record=None if record is None else Path(record),
            sitl=sitl,
            keys_dir=keys_dir,
        )
        launched = _LaunchedRun(run, cleanup)
        try:
            team = cls(_open_waiting(launched.bus, 60.0, launched), launched.bus)
            team._run = launched
            team.wait_until(
                lambda st: bool(st.agents) and all(a.plan_age_s is not None for a in st.agents),
                timeout_s=ready_timeout_s,
            )
        except BaseException:
            launched.stop()
            raise
        return team

    def close(self) -> None:
        """End the run this team launched (if any), then close the session."""
        try:
            if self._run is not None:
                self._run.stop()
        finally:
            with contextlib.suppress(zenoh.ZError):
                self._follow.undeclare()
            self._session.close()

    def __enter__(self) -> Team:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _remember_map(self, world_map: WorldMap) -> None:
        self._map = world_map

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            self._state = decode(sample.payload.to_bytes(), WorldState, key=keys.WORLD_STATE)
        except SchemaError:
            pass  # a bad state is the world's to count; the status reads the next one

    # -- looking --

    def status(self, *, wait_s: float = 1.2) -> TeamStatus:
        """One snapshot of the team (`coordinator status`), waiting up to ``wait_s`` for every
        live agent's status."""
        snap = collect_status(
            self._session,
            wait_s=wait_s,
            known_map=self._map,
            known_state=self._state,
            on_map=self._remember_map,
        )
        snap["bus"] = {
            "secured": self.bus.secured,
            "identity": self.bus.identity,
            "endpoints": list(self.bus.connect or self.bus.listen),
        }
        return team_status(snap)

    def statuses(self, period_s: float = 0.5) -> Iterator[TeamStatus]:
        """A snapshot every ``period_s`` (at most), for as long as the caller iterates."""
        while True:
            t0 = time.monotonic()
            yield self.status(wait_s=min(1.2, period_s))
            time.sleep(max(0.0, period_s - (time.monotonic() - t0)))

    def world_states(self, *, timeout_s: float | None = None) -> Iterator[WorldState]:
        """The world's states as they arrive (the newest first when the caller falls behind:
        a ring of 16), until ``timeout_s`` passes without one (None: forever) or the world
        ends (its last state, ``done``, is yielded)."""
        sub = self._session.declare_subscriber(keys.WORLD_STATE, zenoh.handlers.RingChannel(16))
        try:
            last = time.monotonic()
            while True:
                sample = sub.try_recv()
                if sample is None:
                    if timeout_s is not None and time.monotonic() - last > timeout_s:
                        return
                    time.sleep(0.005)
                    continue
                last = time.monotonic()
                try:
                    st = decode(sample.payload.to_bytes(), WorldState, key=keys.WORLD_STATE)
                except SchemaError:
                    continue
                yield st
                if st.done:
                    return
        finally:
            sub.undeclare()

    def wait_until(
        self,
        predicate: Callable[[TeamStatus], bool],
        *,
        timeout_s: float,
        period_s: float = 0.5,
    ) -> TeamStatus:
        """Poll the status until ``predicate`` holds; return that status. A snapshot with
        neither a world nor an agent is not shown to ``predicate``.

        Raises:
            WaitTimeoutError: ``timeout_s`` passed first (``last`` holds the last status), or
                the run this team launched ended first.
        """
        deadline = time.monotonic() + timeout_s
        last = None
        while True:
            seen = self.status(wait_s=min(1.2, period_s))
            # A snapshot of nobody (the bus is going, or gone) is no evidence either way:
            # ``all(...)`` over no agents would hold.
            if seen.world is not None or seen.agents:
                last = seen
                if predicate(last):
                    return last
            if self._run is not None and self._run.ended:
                raise WaitTimeoutError(f"the run ended first ({self._run.why()})", last)
            if time.monotonic() > deadline:
                raise WaitTimeoutError(f"not so within {timeout_s:g} s", last)
            time.sleep(period_s)

    # -- commanding --

    def __getitem__(self, agent_id: str) -> Drone:
        try:
            validate_agent_id(agent_id)
        except InvalidAgentIdError as e:
            raise TeamError(str(e)) from None
        return Drone(self, agent_id)

    def send(self, cmd: Command, *, timeout_s: float | None = None) -> list[CommandAck]:
        """Send one command and wait for its acks (`coordinator.ops.send_command`), ``timeout_s``
        at most (default: the kind's, `bus_schemas.commands`).

        Raises:
            CommandRefusedError: an answerer refused, or none answered.
            TeamError: the command could not be sent.
        """
        # A copy for recordings (`coordinator export`'s commands table): a command travels as a
        # query, which no subscriber sees. Without a model's bytes (its hash names it).
        self._session.put(keys.COMMAND_LOG, encode(msgspec.structs.replace(cmd, model=None)))
        try:
            wait_s = BY_KIND[cmd.kind].ack_timeout_s if timeout_s is None else timeout_s
            acks = send_command(self._session, cmd, timeout_s=wait_s)
        except OpError as e:
            raise CommandRefusedError(str(e), []) from None
        refused = [a for a in acks if not a.ok]
        if refused or not acks:
            why = "; ".join(f"{a.agent_id}: {a.message}" for a in refused) or "no answer"
            raise CommandRefusedError(f"{cmd.kind} {cmd.target}: {why}", acks)
        return acks

    def estop_all(self) -> list[CommandAck]:
        """Emergency-stop every drone: Crazyflies first, then the agents and the world."""
        return self.send(build_command(ESTOP, "*"))

    def land_all(self) -> list[CommandAck]:
        """Land every drone."""
        return self.send(build_command(LAND, "*"))

    # -- the run's end --

    def summary(self, *, timeout_s: float | None = None) -> RunSummary:
        """The summary of the run this team launched, once it has ended (waits up to
        ``timeout_s``; None: until it ends).

        Raises:
            TeamError: this team launched no run, the run failed to start, or it has not
                ended within ``timeout_s``.
        """
        if self._run is None:
            raise TeamError("summary: this team connected to a run; it did not launch one")
        return self._run.summary(timeout_s)


def _open_waiting(bus: BusConfig, wait_s: float, run: _LaunchedRun | None = None) -> zenoh.Session:
    """A session on ``bus``, retried until the router listens (``wait_s``; `open_session`'s own
    wait), or until the launched ``run`` has ended."""
    try:
        return open_session(bus, wait_s=wait_s, stop=None if run is None else run.done)
    except BusConfigError as e:
        if run is not None and run.ended:
            raise TeamError(f"the run ended before its bus opened ({run.why()})") from None
        raise TeamError(
            f"cannot reach the bus at {', '.join(bus.connect)} within {wait_s:g} s: is a run "
            f"going? ({e})"
        ) from None


class _LaunchedRun:
    """`run_distributed` on a thread of this process, as `coordinator launch` runs it."""

    def __init__(self, run: DistributedRun, cleanup: contextlib.ExitStack) -> None:
        self.run, self._cleanup = run, cleanup  # the run's key set, removed after it
        flags = BusFlags(connect=(run.endpoint,), keys=run.keys_dir, identity="coordinator")
        self.bus = flags.to_bus(identity="coordinator")
        self._stop = threading.Event()
        self._done = threading.Event()
        self._summary: dict[str, Any] | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="team-launch", daemon=True)
        self._thread.start()

    def _main(self) -> None:
        try:
            _, self._summary = run_distributed(self.run, self._stop)
        except BaseException as e:  # kept for summary(): a launch error, an interrupt
            self._error = e
        finally:
            self._done.set()

    @property
    def done(self) -> threading.Event:
        """Set when the run has ended (for whatever reason)."""
        return self._done

    @property
    def ended(self) -> bool:
        return self._done.is_set()

    def why(self) -> str:
        if self._error is not None:
            return f"{type(self._error).__name__}: {self._error}"
        return "ended" if self._summary is not None else "running"

    def stop(self) -> None:
        """Ask the run to end (the drones land, the processes stop) and wait for it."""
        if not self._done.is_set():
            self._stop.set()
        self._thread.join()
        self._cleanup.close()

    def summary(self, timeout_s: float | None) -> RunSummary:
        if not self._done.wait(timeout_s):
            raise TeamError(f"the run has not ended within {timeout_s:g} s")
        if self._summary is None:
            if isinstance(self._error, LaunchError):
                raise TeamError(f"the run did not start: {self._error}") from None
            raise TeamError(f"the run was stopped before its summary ({self.why()})")
        return run_summary(self._summary)
