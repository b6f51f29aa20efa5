"""`agent`: one bounded-rational planning process per drone.

    agent --id cf1 [--scenario swap-gap] [--beta B] [--prior SPEC] [--goal X Y Z] [--seed N]
          [--samples D] [bus flags]

The agent fetches the world map by query and builds itself from it: its start, goal, beta,
prior and D, the world's obstacles, the dynamics and the run's seed all come from the map
(the command-line values override the map's for this agent). Of a scenario file it reads only
the name: ``--scenario`` checks that the world on the bus flies the scenario of that name. It
subscribes to the world state and to its peers' plans, holds a liveliness token, and iterates
best response against the latest peer plans (Algorithm 1 across processes). It publishes its
plan after each update and its status periodically.

- With the world's ``lockstep`` clock it runs the simultaneous order exactly: a warm-start plan
  (round 0), then N_IBR rounds, each answering the peers' plans of the previous round, so that a
  lockstep run reproduces `coordinator launch --in-process --order simultaneous`.
- With the ``free`` clock it plans continuously against the peers' latest plans, each shifted by
  its age.

A peer that is not alive, has no plan, or whose plan is older than the horizon is an obstacle
at its last known position. Bad messages are counted by reason and logged with their sender; they
never stop the agent. SIGINT or SIGTERM stops it within a second.
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import threading
import time
import tomllib
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.commands import CommandHandler
from agent.planner.best_response import AgentProblem, plan_rollout
from agent.planner.budget import check_budget
from agent.planner.episode import plan_at_age
from agent.planner.ibr import AgentParams, agent_update
from agent.planner.mapview import map_limits, map_obstacles, map_weights, reach_m
from agent.planner.seeds import agent_rng
from agent.priors.base import Prior
from agent.priors.spec import PriorSpecError, load_prior, parse_prior_spec
from bus_schemas import keys
from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
from bus_schemas.messages import (
    AgentEntry,
    AgentStatus,
    Array,
    Plan,
    SchemaError,
    WorldMap,
    WorldState,
    decode,
    encode,
)
from ibr_limits import LimitError, check_beta, check_point, check_samples, check_seed
from runtime.process import (
    BadMessages,
    WorldMapUnavailableError,
    fetch_world_map,
    guarded,
    liveliness_change,
    plan_from_bytes,
    stop_on_signals,
)
from runtime.session import (
    BusConfig,
    BusConfigError,
    add_bus_arguments,
    bus_from_args,
    open_session,
)
from runtime.supervision import Supervisor

log = logging.getLogger("agent")
LAND_SPEED_MPS = 0.5  # descent speed of `land` in simulation
LATENCY_WINDOW_S = 5.0  # the status's peer-plan latency covers the plans of the last 5 s
RATE_WINDOW_S = 2.0  # the status's planning rate counts the updates of the last 2 s


class AgentStartError(RuntimeError):
    """Raised when the agent cannot start: unknown id, no world map, bad overrides."""


# Operator modes and the modes each may be entered from (`AgentNode.set_mode`).
MODES_FROM: dict[str, tuple[str, ...]] = {
    "paused": ("planning", "paused"),
    "planning": ("paused", "planning"),
    "landing": ("planning", "paused", "landing"),
    "stopped": ("planning", "paused", "landing", "stopped", "waiting"),
}


@dataclass(frozen=True)
class NodeConfig:
    """Options of `agent`; the defaults here are the command line's.

    Attributes:
        id: this agent's id (as in the world's map).
        scenario: if given, the name (or a file path whose stem is the name) of the scenario the
            world must be flying; a world flying another one is refused.
        beta, prior, goal, seed, samples, kl_budget_bits: overrides of the map's values for
            this agent (``--beta`` alone drops the map's budget).
        bus: how to reach the bus. exit_when_done: exit when the world says the episode ended.
        max_rate_hz: free clock: plan at most this often (less when the CPU is short,
            `PlanningRate`). publish_rate_hz: publish plans at most this often (0: two per
            world step). status_period_s: status interval.
        map_timeout_s: wait this long for the world map. round_deadline_s: lockstep: wait this
            long for the peers' plans of a round before answering what has arrived.
    """

    id: str
    scenario: str | None = None
    beta: float | None = None
    kl_budget_bits: float | None = None
    prior: str | None = None
    goal: tuple[float, float, float] | None = None
    seed: int | None = None
    samples: int | None = None
    bus: BusConfig = field(default_factory=BusConfig)
    exit_when_done: bool = False
    max_rate_hz: float = 50.0
    publish_rate_hz: float = 0.0
    status_period_s: float = 0.5
    map_timeout_s: float = 60.0
    round_deadline_s: float = 10.0


class _Inbox:
    """What the callbacks receive: the latest world state, the peers' plans, who is alive.

    In the free clock a plan is decoded on the planner's thread, not the subscription's
    (`take_plans`): the callback only notes its key, bytes and arrival time. The same decode
    on a thread woken for each plan cost the receiving process 138 µs of CPU a plan against 96
    µs filed in a batch (68 µs for Zenoh alone; `benchmarks/bus.py`, docs/benchmarks.md), and
    at 50 drones on 2 cores the machine had none to spare. Every plan is still checked, counted
    if bad and timed at its arrival; the planner files them each time round its loop, so none
    waits longer than one planning period. Lockstep, which waits for each round's plans, files
    them as they arrive.
    """

    KEEP_TICKS = 3  # the rounds of this many ticks, the newest included, are kept (lockstep)
    PENDING = 4096  # plans received and not yet filed, at most (the planner files them often)

    def __init__(self, me: str, horizon: int, bad: BadMessages, rounds: bool = False) -> None:
        """``rounds``: keep each tick's plans by IBR round (lockstep waits for them); in the
        free clock only the latest plan of each peer counts."""
        self.me = me
        self.horizon = horizon
        self.bad = bad
        self.rounds = rounds
        self.cond = threading.Condition()
        self.state: WorldState | None = None
        self.latest: dict[str, Plan] = {}
        self.by_round: dict[tuple[int, int], dict[str, Plan]] = {}
        self.alive: set[str] = set()
        # (key, bytes, arrival [ns, wall clock], arrival [s, monotonic]) of the plans not yet
        # filed (`take_plans`): appended by the subscriptions' threads, taken by the planner's.
        self.pending: deque[tuple[str, bytes, int, float]] = deque(maxlen=self.PENDING)
        # (arrival [s, monotonic], latency [ms]) of the peer plans received; the status reports
        # the last LATENCY_WINDOW_S of them, so that it says how fresh plans arrive now.
        self.latency_ms: deque[tuple[float, float]] = deque(maxlen=4000)
        # The queueing delays of the plans since `take_delays_ms` [ms] (bounded: nobody takes
        # them in lockstep or while paused).
        self.delays_ms: deque[float] = deque(maxlen=2000)
        self._base_ms: dict[str, float] = {}
        self.received = 0  # peer plans received (`on_plan`), bad and unread ones included

    def take_delays_ms(self) -> list[float]:
        """The queueing delays of the peer plans received since the last call [ms]."""
        d = list(self.delays_ms)
        self.delays_ms.clear()
        return d

    def on_state(self, sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), WorldState, key=str(sample.key_expr))
        except SchemaError as e:
            self.bad.add(e.kind, "world", str(e))
            return
        with self.cond:
            # Arrival order, not tick order: a restarted world starts again at tick 0.
            self.state = st
            self.cond.notify_all()

    def on_plan(self, sample) -> None:
        arrived_ns, arrived_s = time.time_ns(), time.monotonic()  # first: the arrival's time
        item = (str(sample.key_expr), sample.payload.to_bytes(), arrived_ns, arrived_s)
        with self.cond:  # every plan heard, on whichever subscription's thread
            self.received += 1
        if self.rounds:  # lockstep waits for each round's plans
            self._file(*item)
            return
        if len(self.pending) == self.PENDING:  # the oldest goes unread: say so
            self.bad.add("overflow", item[0], f"over {self.PENDING} plans not yet filed")
        self.pending.append(item)

    def take_plans(self) -> dict[str, Plan]:
        """Files the plans received since the last call (decoded, checked, timed); returns the
        latest plan of each peer."""
        pending = self.pending
        for _ in range(len(pending)):  # those here now: a flood cannot keep the planner here
            item = pending.popleft()
            try:
                self._file(*item)
            except Exception:  # as `guarded` on a callback: drop this one, file the next
                log.exception("plans: filing a plan on %s failed; it is dropped", item[0])
        with self.cond:
            return dict(self.latest)

    def _file(self, key: str, data: bytes, arrived_ns: int, arrived_s: float) -> None:
        plan = plan_from_bytes(key, data, self.horizon, self.bad)
        if plan is None:
            return
        sender = plan.agent_id
        if sender == self.me:  # our own plans stay local: this one came from someone else
            self.bad.add("wrong-sender", sender, "a remote plan under this agent's own id")
            return
        if plan.stamp_ns:
            ms = (arrived_ns - plan.stamp_ns) / 1e6
            self.latency_ms.append((arrived_s, ms))
            # Queueing delay, as LEDBAT measures it: the latency above the least seen from this
            # sender (which creeps up by a microsecond a plan, to follow clock drift), so a
            # constant clock offset between two hosts does not read as congestion.
            base = min(ms, self._base_ms.get(sender, ms) + 0.001)
            self._base_ms[sender] = base
            self.delays_ms.append(ms - base)
        with self.cond:
            self.latest[sender] = plan  # the newest to arrive: a restarted peer counts from 0
            if self.rounds:
                if (plan.tick, plan.ibr_round) not in self.by_round:  # a new round: drop old ticks
                    oldest = plan.tick - self.KEEP_TICKS + 1
                    for k in [k for k in self.by_round if k[0] < oldest]:
                        del self.by_round[k]
                self.by_round.setdefault((plan.tick, plan.ibr_round), {})[sender] = plan
            self.cond.notify_all()

    def on_alive(self, sample) -> None:
        change = liveliness_change(sample)
        if change is None:
            return
        agent, alive = change
        with self.cond:
            (self.alive.add if alive else self.alive.discard)(agent)
            self.cond.notify_all()


def fetch_map(session, timeout_s: float, stop: threading.Event, bad: BadMessages) -> WorldMap:
    """Query the world map until a world answers (or ``timeout_s`` passes)."""
    t0 = time.monotonic()
    while not stop.is_set():
        for reply in session.get(keys.WORLD_MAP, timeout=2.0):
            if reply.ok is None:
                continue
            try:
                return decode(reply.ok.payload.to_bytes(), WorldMap, key=keys.WORLD_MAP)
            except SchemaError as e:
                bad.add(e.kind, "world", str(e))
        if time.monotonic() - t0 > timeout_s:
            break
        stop.wait(0.1)
    raise AgentStartError(
        f"no world map on {keys.WORLD_MAP} within {timeout_s:.0f} s: is sim-world running?"
    )


@dataclass(frozen=True)
class AgentSettings:
    """What this agent flies with: the map's entry for it with the command line's overrides.

    Attributes:
        beta: rationality level. prior: the loaded prior. goal: (3,) [m]. num_samples: D.
        seed: the run seed its generators derive from. kl_budget_bits: an information budget
            [bits] instead of the fixed beta.
    """

    beta: float
    prior: Prior
    goal: np.ndarray
    num_samples: int
    seed: int
    kl_budget_bits: float | None = None


def scenario_name(arg: str) -> str:
    """The scenario name ``--scenario`` stands for: a shipped name, or a file's ``name`` field
    (its stem when the file does not say, or cannot be read: the world's check then tells)."""
    path = Path(arg)
    if path.suffix != ".toml":
        return arg
    try:
        with open(path, "rb") as f:
            name = tomllib.load(f).get("name")
    except (OSError, tomllib.TOMLDecodeError):
        return path.stem
    return name if isinstance(name, str) else path.stem


def settings_from_map(cfg: NodeConfig, world: WorldMap) -> AgentSettings:
    """This agent's settings: its entry in ``world`` with ``cfg``'s overrides; loads the prior.

    Raises:
        AgentStartError: the agent is not in the map, the world flies another scenario, or the
            prior cannot be loaded.
    """
    if cfg.scenario is not None and scenario_name(cfg.scenario) != world.scenario:
        raise AgentStartError(
            f"--scenario {cfg.scenario}: the world on the bus flies {world.scenario!r}"
        )
    entries: dict[str, AgentEntry] = {a.id: a for a in world.agents}
    mine = entries.get(cfg.id)
    if mine is None:
        raise AgentStartError(
            f"agent {cfg.id!r} is not in the world's map ({world.scenario}; agents: "
            f"{', '.join(entries)})"
        )
    spec, flag = (mine.prior, "the map's prior") if cfg.prior is None else (cfg.prior, "--prior")
    try:
        prior = load_prior(spec)
    except PriorSpecError as e:
        raise AgentStartError(f"{flag}: {e}") from None
    budget = mine.kl_budget_bits if cfg.kl_budget_bits is None else cfg.kl_budget_bits
    if cfg.beta is not None and cfg.kl_budget_bits is None:
        budget = None  # --beta asks for a fixed beta
    return AgentSettings(
        beta=mine.beta if cfg.beta is None else cfg.beta,
        prior=prior,
        goal=np.array(mine.goal if cfg.goal is None else cfg.goal, dtype=np.float64),
        num_samples=mine.num_samples if cfg.samples is None else cfg.samples,
        seed=world.seed if cfg.seed is None else cfg.seed,
        kl_budget_bits=budget,
    )


class Neighbourhood:
    """The subscriptions to the plans of the drones that can reach this one.

    Plans are published in the coarse cell of their drone's position (`keys.cell_of`, cells as
    wide as `reach_m`); this agent subscribes to its own cell and the eight around it, which hold
    every drone within reach, and moves them as it flies. The router filters the rest: far plans
    never reach the process. The subscriptions' threads (`guarded`) only note each plan and its
    arrival; the planner files them (`_Inbox.take_plans`).
    """

    def __init__(self, session, handle, size_m: float) -> None:
        self.session, self.size_m = session, size_m
        self.cells: dict[str, object] = {}
        self.here: str | None = None  # the cell the subscriptions are around
        self.handler = guarded(handle, log, "plans")

    def move_to(self, x: float, y: float) -> None:
        import zenoh

        here = keys.cell_of(x, y, self.size_m)
        if here == self.here:  # the same cell: the same subscriptions
            return
        want = set(keys.cells_around(x, y, self.size_m))
        for c in set(self.cells) - want:
            self.cells.pop(c).undeclare()
        for c in want - set(self.cells):
            self.cells[c] = self.session.declare_subscriber(
                keys.plans_in(c), self.handler, allowed_origin=zenoh.Locality.REMOTE
            )
        self.here = here  # only once they all are declared


class PlanningRate:
    """The planning rate: a whole number of updates per world step, moved one step at a time by
    how congested the machine and the bus are.

    Once per `PERIOD_S` of wall time, whatever the rate, it looks at what that period saw: the
    wall time the updates took against the CPU time they used (over `STARVED` times: they waited
    for a core most of the time) and the queueing delay of the peers' plans received (how much
    longer than the quickest from that sender a plan took from its publisher's put to this
    process; its 90th percentile over `LATE_MS`: plans queue on the way). Two congested periods
    in a row take a step down, four clear ones a step up; anything between holds. It starts at
    one update per step, the least load while a team starts, and doubles every two clear
    periods until the first congested one, which halves it (as TCP's slow start: the last
    doubling overshot, and the whole team overshot with it); below `BASE` (peers get two plans
    a step) a period that is not congested is enough to step up, so an agent cut by a passing
    burst comes back. A step up that is cut again within `HOLD` periods doubles the clear
    periods the next one needs (up to `MAX_BACKOFF` times), one that holds resets them: on a
    machine that cannot afford the next step, agents stop probing it every second, and each
    probe had congested everyone's plans. It stays within [one per step, ``max_hz``]
    (``max_hz`` alone if it is less than one per step).

    A step up must also leave the host room (``host``, `host_cpu_s`): agents on one machine
    share its cores and see the same signals, so a step up is taken only if, had every process
    on the machine grown its load as this one would (its updates' share of its CPU scaled by
    the step, two where there was one: twice; the rest, the plans and states it receives, the
    same), the period's idle share would still be `RESERVE` or more. A doubling that does not
    fit ends the slow start; a step that does not fit waits, clear, until it does. At 50 agents
    on two cores the updates were a quarter of an agent's CPU, and the team had stepped up to
    two updates a world step on a machine a quarter idle; when the drones then met in the
    middle, what each received grew and the queues with it, before either signal above could
    say so: at one update per step the machine went from 25-50% idle to 8-24% as the crossing
    densified. The reserve keeps fifty agents at one update per step and lets twenty climb to
    three and more (40% held them at two, where a late update costs a plan; docs/benchmarks.md).

    Why steps and not a continuous rate (the AIMD this replaced): a team's congestion signals
    are the machine's and the bus's, so every agent on a machine sees the same ones; a few rates
    that agents share, with their update times spread over the period (`wait_s`), keep the load
    even, while continuous rates drifted apart, cut the agents that heard more peers and stacked
    updates into bursts that queued everyone's plans. A rate held steady beat one that searched
    (docs/benchmarks.md).
    """

    PERIOD_S = 0.5
    LATE_MS = 12.0  # the 90th percentile of a period's peer-plan queueing delay, at most
    STARVED = 4.0  # a period's update wall time over its CPU time, at most
    STREAK = 2  # congested periods in a row that take a step down (clear ones: twice as many up)
    BASE = 2  # updates per world step to come back to: peers get two plans a step
    HOLD = 8  # periods a step up must last to count as held
    MAX_BACKOFF = 16  # a step up that did not hold doubles the wait for the next, up to this
    RESERVE = 0.3  # the host's idle share a step up must leave, had every process scaled alike

    def __init__(
        self,
        max_hz: float,
        dt_s: float,
        phase: float = 0.0,
        host: Callable[[], tuple[float, float, float]] | None = None,
    ) -> None:
        """``max_hz``: the cap (0: none); ``dt_s``: the world step; ``phase`` in [0, 1): where
        in each period this agent's updates fall (`wait_s`); ``host``: the host's idle and total
        CPU seconds so far and this process's (`host_cpu_s`), or None to step up without
        looking at the host."""
        self.dt_s = dt_s
        self.host = host
        self._host_at = host() if host is not None else None
        self.idle: float | None = None  # the host's idle share in the last period
        self.scaling = 1.0  # the share of this process's CPU its updates took, last period
        self.max_hz = max_hz if max_hz > 0 else 1000.0
        self.max_steps = max(1, int(self.max_hz * dt_s + 1e-9))
        self.steps = 1  # updates per world step: the least, until a clear period says more
        self.phase = phase % 1.0
        self._since: float | None = None
        self._wall = self._cpu = 0.0
        self._delays: list[float] = []
        self._streak = 0  # > 0: clear periods in a row; < 0: congested ones
        self._starting = True  # no congested period yet
        self._period = 0  # control periods so far
        self._probe: int | None = None  # the period of the last step up, until it holds
        self._backoff = 1  # the clear periods a step up needs, times this

    @property
    def hz(self) -> float:
        """The planning rate in force [Hz]."""
        return min(self.max_hz, self.steps / self.dt_s)

    def observe(
        self, wall_s: float, cpu_s: float, delays_ms: Sequence[float] = (), now: float | None = None
    ) -> None:
        """One update took ``wall_s`` of wall time and ``cpu_s`` of this thread's CPU; the peer
        plans that arrived since the last call queued ``delays_ms``. ``now``: monotonic [s]."""
        now = time.monotonic() if now is None else now
        if self._since is None:
            self._since = now
        self._wall += wall_s
        self._cpu += cpu_s
        self._delays.extend(delays_ms)
        if now - self._since < self.PERIOD_S:
            return
        if self.host is not None:
            at = self.host()
            d_idle, d_total, d_own = (a - b for a, b in zip(at, self._host_at, strict=True))
            self._host_at = at
            if d_total > 0:
                self.idle = min(1.0, max(0.0, d_idle / d_total))
            if d_own > 0:
                self.scaling = min(1.0, self._cpu / d_own)
        starved = self._wall / max(self._cpu, 1e-6)
        d = sorted(self._delays)
        late = d[int(0.9 * (len(d) - 1))] if d else 0.0  # one outlier in a few does not count
        congested = starved > self.STARVED or late > self.LATE_MS
        if congested:
            self._streak = min(self._streak, 0) - 1
        elif self.steps < self.BASE or (starved < 0.5 * self.STARVED and late < self.LATE_MS / 3):
            self._streak = max(self._streak, 0) + 1
        else:
            self._streak = 0
        self._period += 1
        if congested and self._starting:
            # The end of the slow start: the last doubling overshot, so go back halfway (as
            # TCP does) instead of a step at a time while the whole team is congested.
            self._starting = False
            self.steps, self._streak = max(1, self.steps // 2), 0
        elif self._streak <= -self.STREAK:
            if self._probe is not None:  # a step up that did not hold: probe half as often
                self._backoff = min(self.MAX_BACKOFF, 2 * self._backoff)
            self.steps, self._streak, self._probe = max(1, self.steps - 1), 0, None
        elif self._streak >= self._clear_needed() and (up := self._step_up()) > self.steps:
            if self._starting:  # doubling until the first congestion
                self.steps = up
            else:
                self.steps, self._probe = up, self._period
            self._streak = 0
        if self._probe is not None and self._period - self._probe >= self.HOLD:
            self._backoff, self._probe = 1, None  # the step up held
        self._since, self._wall, self._cpu, self._delays = now, 0.0, 0.0, []

    def _step_up(self) -> int:
        """The steps a step up goes to: twice as many in the slow start, one more after, if the
        host has room for it (`RESERVE`); else ``steps`` itself. A doubling without room ends
        the slow start, as congestion would, without the halving: the team goes on one step
        at a time, every agent to the same few rates (partial doublings scattered them)."""
        up = min(self.max_steps, 2 * self.steps if self._starting else self.steps + 1)
        if self.idle is None or up == self.steps:
            return up
        grows = 1.0 + self.scaling * (up / self.steps - 1.0)  # only the updates scale
        fits = 1.0 - (1.0 - self.idle) * grows >= self.RESERVE
        if not fits and self._starting:
            self._starting = False
        return up if fits else self.steps

    def _clear_needed(self) -> int:
        """Clear periods in a row that take a step up now."""
        if self._starting:
            return self.STREAK
        return self.STREAK * (1 if self.steps < self.BASE else 2) * self._backoff

    def wait_s(self, started: float, now: float) -> float:
        """How long to wait after an update that started at ``started``, at ``now`` (both wall
        clock, `time.time` [s]): until this agent's next slot about a period later. Slots are
        ``(k + phase) / hz`` on the shared wall clock, so agents with their phases spread over
        [0, 1) take turns instead of waking together: a machine's cores see the team's updates
        one after another, not in bursts that queue everyone's plans behind each other. Never
        more than one and a half periods, even if the wall clock steps back in between."""
        k = round((started + 1.0 / self.hz) * self.hz - self.phase)
        return min(1.5 / self.hz, max(0.0, (k + self.phase) / self.hz - now))


def host_cpu_s() -> tuple[float, float, float]:
    """The idle and the total CPU seconds of this host since boot, all cores summed (psutil),
    and this process's CPU seconds: what `PlanningRate` reads the machine's headroom from.
    Time stolen by a hypervisor counts as busy; I/O wait as idle."""
    import psutil

    t = psutil.cpu_times()
    idle = t.idle + getattr(t, "iowait", 0.0)
    # Linux counts a guest's time in user (and nice) too.
    total = sum(t) - getattr(t, "guest", 0.0) - getattr(t, "guest_nice", 0.0)
    return idle, total, time.process_time()


def plan_qos(lockstep: bool) -> dict:
    """How an agent publishes its plans (`declare_publisher`'s keywords), for the benchmarks too.

    Each plan goes at once (``express``). Lockstep waits for every plan of a round: a full
    queue blocks rather than drops. The free clock drops rather than queues. Letting Zenoh batch
    plans (not express) was measured and not kept: it saves a receiver a quarter of its CPU a
    plan only when plans reach it in bursts, and agents spread their updates over a world step,
    so plans arrive one by one, and batched cost 0.93-1.12× as much (`benchmarks/bus.py`
    ``--receive-pattern``, docs/benchmarks.md).
    """
    import zenoh

    cc = zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP
    return {"congestion_control": cc, "express": True}


class PublicationBudget:
    """Which finished updates publish their plan: at most ``rate_hz`` plans a second on
    average, the first update after a quiet spell at once, an update a little early after a
    late one too (a token bucket of `BURST` plans). Updates at the publication rate all
    publish, however they drift against the world's ticks; updates at three times the rate
    publish one in three."""

    BURST = 1.5

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self._tokens = self.BURST
        self._at: float | None = None

    def take(self, now: float) -> bool:
        """Whether an update that ended at ``now`` (monotonic [s]) publishes its plan."""
        if self._at is not None:
            self._tokens = min(self.BURST, self._tokens + (now - self._at) * self.rate_hz)
        self._at = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


class AgentNode:
    """The planning loop of one agent around the pure planner core.

    The operator controls (`set_prior`, `set_beta`, `set_goal`, `set_mode`, called by
    `agent.commands`) swap a setting under one lock, which the planner takes once per update,
    so a change always lands between two updates.
    """

    def __init__(
        self,
        cfg: NodeConfig,
        session,
        world: WorldMap,
        settings: AgentSettings,
        bad: BadMessages,
        model_cache: Path,
    ) -> None:
        self.cfg, self.session, self.map = cfg, session, world
        self.id = cfg.id
        self.order = [a.id for a in world.agents]
        self.peers = [a for a in self.order if a != self.id]
        self._prior, self.beta, self.goal = settings.prior, settings.beta, settings.goal
        self.D, self.seed = settings.num_samples, settings.seed
        self.H = world.horizon_steps
        self.reach_m = reach_m(world)
        # The world executes a plan this fresh; an older one leaves its drone holding.
        self.fresh_ticks = min(world.plan_fresh_ticks, self.H - 1)
        self.obstacles, self.limits, self.weights = (
            map_obstacles(world),
            map_limits(world),
            map_weights(world),
        )
        self.bad = bad
        self.inbox = _Inbox(self.id, self.H, bad, rounds=world.clock == "lockstep")
        self.seq = 0
        self.A = np.zeros((self.H, 3))
        self.ess = 0.0
        self.kl_bits = 0.0  # the KL the last update spent [bits]
        self.kl_budget_bits = settings.kl_budget_bits
        self.beta_used = settings.beta  # the last update's beta (a budget's choice)
        # When the updates ended, published or not [s, monotonic]; the status's rate counts
        # the last RATE_WINDOW_S of them.
        self.updates: deque[float] = deque(maxlen=1000)
        self._windows = threading.Lock()  # pruning the status's windows
        self._heard: deque[tuple[float, int]] = deque()  # (time, plans received) a status
        # Phases spread over the team in the map's order (`PlanningRate.wait_s`).
        phase = self.order.index(self.id) / len(self.order) if self.id in self.order else 0.0
        self.rate = PlanningRate(cfg.max_rate_hz, world.dt_s, phase, host=host_cpu_s)
        self.position: np.ndarray | None = None
        self.state_stamp_ns = 0  # wall-clock stamp of the state the plans start from
        self._positions_cache: tuple | None = None  # (state, positions by id, ids, (N, 3))
        self._decoded: dict[str, tuple[Plan, np.ndarray]] = {}
        self.tick = -1
        self.state_name = "waiting"
        self.ctl = threading.Lock()  # guards the operator controls below
        self._mode = "planning"  # or paused, landing, stopped
        self.model_cache = model_cache

    # --- operator controls (agent/commands.py) ------------------------------------------------
    @property
    def prior(self) -> Prior:
        return self._prior

    @property
    def mode(self) -> str:
        return self._mode

    def set_prior(self, prior: Prior) -> str:
        """Fly ``prior`` from the next update on; returns the previous prior's id."""
        with self.ctl:
            old, self._prior = self._prior.prior_id, prior
        return old

    def set_beta(self, beta: float) -> None:
        """Plan with rationality ``beta`` (checked by the caller) from the next update on; a
        budget in force is dropped."""
        with self.ctl:
            self.beta = self.beta_used = float(beta)
            self.kl_budget_bits = None

    def set_budget(self, bits: float) -> None:
        """Plan with an information budget of ``bits`` (checked by the caller) from the next
        update on: each update picks the beta that spends it."""
        with self.ctl:
            self.kl_budget_bits = float(bits)

    def set_goal(self, goal: tuple[float, float, float]) -> None:
        """Steer to ``goal`` [m] from the next update on.

        Raises:
            ValueError: the goal (with the drone's radius) is outside the world's bounds.
        """
        g = np.array(goal, dtype=np.float64)
        lo, hi = np.array(self.map.bounds[:3]), np.array(self.map.bounds[3:])
        r = self.map.drone_radius_m
        if np.any(g - r < lo) or np.any(g + r > hi):
            raise ValueError(
                f"goal {tuple(g.tolist())} is outside the world's bounds "
                f"{tuple(lo.tolist())}..{tuple(hi.tolist())}"
            )
        with self.ctl:
            self.goal = g

    def set_mode(self, mode: str) -> None:
        """Enter an operator mode: ``planning``, ``paused``, ``landing`` or ``stopped``.

        Raises:
            ValueError: the mode is unknown or cannot be entered from the current one.
        """
        with self.ctl:
            if mode not in MODES_FROM or self._mode not in MODES_FROM[mode]:
                raise ValueError(f"cannot go from {self._mode} to {mode}")
            self._mode = mode

    # --- bus -------------------------------------------------------------------------------
    def declare(self):
        import zenoh

        s = self.session
        # Each subscription has its own thread (`guarded`). The state is decoded there as it
        # arrives and the inbox keeps the newest; free-clock plans are only noted there and
        # filed by the planner (`_Inbox.take_plans`), lockstep's are filed on arrival.
        s.declare_subscriber(keys.WORLD_STATE, guarded(self.inbox.on_state, log, "states"))
        if self.map.clock == "lockstep":  # every plan of every round: the exact, Jacobi order
            s.declare_subscriber(
                keys.ALL_PLANS,
                guarded(self.inbox.on_plan, log, "plans"),
                allowed_origin=zenoh.Locality.REMOTE,  # our own need not come back to us
            )
        else:  # only the plans of drones that can reach this one (`Neighbourhood`)
            self.neighbourhood = Neighbourhood(s, self.inbox.on_plan, self.reach_m)
            start = next(a.start for a in self.map.agents if a.id == self.id)
            self.neighbourhood.move_to(start[0], start[1])
        s.liveliness().declare_subscriber(
            keys.ALL_ALIVE, guarded(self.inbox.on_alive, log, "alive"), history=True
        )
        self._plan_pubs: dict[str | None, object] = {}
        self.plan_pub_for(None if self.map.clock == "lockstep" else self._cell())
        self.status_pub = s.declare_publisher(keys.status(self.id), encoding="application/msgpack")
        s.declare_queryable(keys.agent_cmd(self.id), CommandHandler(self).on_query)
        self.warm_up()
        self.inbox.take_plans()  # what came during the warm-up, before the first update
        # The token goes last: whoever sees it alive can rely on the subscriptions above, and
        # on an agent that plans at once (its kernels are compiled).
        self.token = s.liveliness().declare_token(keys.alive(self.id))
        self.state_name = "waiting"

    def _cell(self) -> str:
        p = self.position
        if p is None:
            p = next(a.start for a in self.map.agents if a.id == self.id)
        return keys.cell_of(p[0], p[1], self.reach_m)

    def plan_pub_for(self, cell: str | None):
        """The publisher of this agent's plans in ``cell`` (None: the plain key, lockstep)."""
        pub = self._plan_pubs.get(cell)
        if pub is None:
            pub = self._plan_pubs[cell] = self.session.declare_publisher(
                keys.plan(self.id, cell),
                encoding="application/msgpack",
                **plan_qos(self.map.clock == "lockstep"),
            )
        return pub

    def warm_up(self) -> None:
        """One update of a throw-away problem in this world, with this prior and D, before the
        agent says it is alive: numba compiles its kernels on first use (seconds, on a cold
        cache), and a world clock running meanwhile would leave the drone standing. Status says
        ``warming up`` while it lasts."""
        self.state_name = "warming up"
        self.publish_status()
        t0 = time.monotonic()
        prior, beta, goal = self.controls()
        start = np.array(next(a.start for a in self.map.agents if a.id == self.id), dtype=float)
        peers = np.tile(start + 1.0, (max(len(self.peers), 1), self.H, 1))[: len(self.peers)]
        problem = self._problem(start, goal, peers)
        params = AgentParams(beta, prior, self.D, kl_budget_bits=self.kl_budget_bits)
        # The generator is a throw-away one: the run's draws stay the run's.
        agent_update(np.zeros((self.H, 3)), problem, params, np.random.default_rng(0))
        plan_rollout(start, np.zeros((self.H, 3)), prior, goal, self.limits)
        prior.reset()  # a spread that tunes itself starts the run where it was configured
        log.info("warmed up in %.1f s", time.monotonic() - t0)

    def publish_plan(
        self,
        tick: int,
        ibr_round: int,
        actions: np.ndarray,
        positions: np.ndarray,
        *,
        planned: bool = True,
    ) -> None:
        msg = Plan(
            agent_id=self.id,
            seq=self.seq,
            tick=tick,
            dt_s=self.limits.dt_s,
            actions=Array.of(actions),
            positions=Array.of(positions),
            beta=self.beta_used,
            prior_id=self._prior.prior_id,
            ibr_round=ibr_round,
            ess=self.ess,
            kl_bits=self.kl_bits,
            stamp_ns=time.time_ns(),
            origin=None if self.position is None else tuple(float(p) for p in self.position),
            state_stamp_ns=self.state_stamp_ns,
            goal=tuple(float(g) for g in self.goal),
            kl_budget_bits=self.kl_budget_bits,
        )
        if self.map.clock == "lockstep":
            self.plan_pub_for(None).put(encode(msg))
        else:  # published in the cell the drone is in; its neighbours listen there
            cell = self._cell()
            self.plan_pub_for(cell).put(encode(msg))
            self.neighbourhood.move_to(self.position[0], self.position[1])
        self.seq += 1
        if planned:  # the status's rate is the planning rate: a held drone's plans are not
            self.updates.append(time.monotonic())

    def publish_status(self) -> None:
        with self._windows:  # commands publish a status too, from their own thread
            now = time.monotonic()
            updates, window = self.updates, self.inbox.latency_ms  # both in time order
            while updates and now - updates[0] > RATE_WINDOW_S:
                updates.popleft()
            while window and now - window[0][0] > LATENCY_WINDOW_S:
                window.popleft()
            recent, recent_lat = list(updates), [ms for _, ms in list(window)]
            heard = self._heard  # (time, plans received so far) at each status
            heard.append((now, self.inbox.received))
            while len(heard) > 2 and now - heard[1][0] >= LATENCY_WINDOW_S:
                heard.popleft()
            (t0, n0), (t1, n1) = heard[0], heard[-1]
        heard_per_s = (n1 - n0) / (t1 - t0) if t1 > t0 else 0.0
        rate = (
            (len(recent) - 1) / (recent[-1] - recent[0])
            if len(recent) > 1 and recent[-1] > recent[0]
            else 0.0
        )
        lat = np.percentile(np.array(recent_lat), [50, 99]) if recent_lat else None
        prior, beta, goal = self.controls()
        with self.inbox.cond:
            alive = set(self.inbox.alive)
        msg = AgentStatus(
            agent_id=self.id,
            seq=self.seq,
            stamp_ns=time.time_ns(),
            state=self.state_name,
            beta=self.beta_used if self.kl_budget_bits is not None else beta,
            prior_id=prior.prior_id,
            prior_kind=prior.kind,
            prior_spread_mps=prior.spread_mps,
            model_sha256=prior.model_sha256,
            goal=tuple(float(g) for g in goal),
            position=None if self.position is None else tuple(float(p) for p in self.position),
            tick=self.tick,
            plan_seq=self.seq - 1,
            plan_rate_hz=rate,
            plan_rate_cap_hz=self.rate.hz,
            ess=self.ess,
            kl_budget_bits=self.kl_budget_bits,
            kl_bits=self.kl_bits,
            peer_latency_p50_ms=None if lat is None else float(lat[0]),
            peer_latency_p99_ms=None if lat is None else float(lat[1]),
            peer_plans_received=n1,
            peer_plans_per_s=heard_per_s,
            peers_alive=sorted(alive - {self.id}),
            bad_messages=self.bad.snapshot(),
        )
        self.status_pub.put(encode(msg))

    # --- planning --------------------------------------------------------------------------
    def _positions_of(self, st: WorldState) -> dict[str, np.ndarray]:
        # The free clock replans many times per world state: convert each state once.
        cached = self._positions_cache
        if cached is not None and cached[0] is st:
            return cached[1]
        ids = [d.id for d in st.drones]
        P = np.array([d.position for d in st.drones], dtype=np.float64).reshape(-1, 3)
        pos = dict(zip(ids, P, strict=True))
        self._positions_cache = (st, pos, ids, P)
        return pos

    def _in_reach(self) -> list[str]:
        """The peers that can reach this drone within the horizon (`reach_m`) by the positions
        of the world state `_positions_of` converted last, in map order; a peer the state does
        not hold counts."""
        _, st_pos, ids, P = self._positions_cache
        near = np.flatnonzero(np.linalg.norm(P - self.position, axis=1) <= self.reach_m)
        close = {ids[i] for i in near}
        return [p for p in self.peers if p in close or p not in st_pos]

    def _decoded_positions(self, peer: str, plan: Plan) -> np.ndarray:
        """A peer's predicted positions, decoded once per plan received (the free clock
        replans many times per plan)."""
        cached = self._decoded.get(peer)
        if cached is not None and cached[0] is plan:
            return cached[1]
        pos = plan.positions.to_numpy("positions", (self.H, 3))
        self._decoded[peer] = (plan, pos)
        return pos

    def _peer_array(
        self, st_pos: dict[str, np.ndarray], plans: dict[str, Plan], tick: int, alive: set[str]
    ) -> np.ndarray:
        """(P, H, 3) predictions in map order: fresh plans shifted by age, else a fixed obstacle.

        In the free clock only the peers that can reach this drone within the horizon count
        (`_in_reach`): a peer farther away adds no cost to any sample, and leaving it out saves
        the kernel the work.
        """
        peers = self.peers
        if self.map.clock == "free" and self.position is not None:
            peers = self._in_reach()
        out = np.empty((len(peers), self.H, 3))
        for j, peer in enumerate(peers):
            p = plans.get(peer) if peer in alive else None
            age = tick - p.tick if p is not None else -1
            if p is not None and 0 <= age <= self.fresh_ticks:
                out[j] = plan_at_age(self._decoded_positions(peer, p), age)
            else:
                out[j] = st_pos.get(peer, np.full(3, 1e6))
        return np.ascontiguousarray(out) if peers else np.zeros((0, self.H, 3))

    def _plan(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        prior, _, goal = self.controls()
        return plan_rollout(x, self.A, prior, goal, self.limits)

    def _fixed_plan(self, t: int, x: np.ndarray, mode: str) -> None:
        """Publish the plan of a drone that is not planning: hold, or descend when landing.

        In lockstep every round is published, so that neither the peers nor the world wait.
        """
        if mode == "landing":
            floor = self.map.bounds[2] + self.map.drone_radius_m + 0.01
            step = LAND_SPEED_MPS * self.limits.dt_s
            z = np.maximum(floor, x[2] - step * np.arange(1, self.H + 1))
            positions = np.tile(x, (self.H, 1))
            positions[:, 2] = z
            actions = np.diff(np.vstack([x, positions]), axis=0) / self.limits.dt_s
            if x[2] <= floor + 1e-6:
                self.set_mode("stopped")  # landed
        else:
            positions, actions = np.tile(x, (self.H, 1)), np.zeros((self.H, 3))
        rounds = range(self.map.ibr_rounds + 1) if self.map.clock == "lockstep" else [0]
        for r in rounds:
            self.publish_plan(t, r, actions, positions, planned=False)

    def controls(self) -> tuple[Prior, float, np.ndarray]:
        """The prior, beta and goal to use for the next update (one consistent snapshot)."""
        with self.ctl:
            return self._prior, self.beta, self.goal

    def _problem(self, x: np.ndarray, goal: np.ndarray, peers: np.ndarray) -> AgentProblem:
        """This agent's update problem from ``x`` toward ``goal`` among ``peers`` (P, H, 3)."""
        return AgentProblem(
            x0=x,
            goal=goal,
            obstacles=self.obstacles,
            limits=self.limits,
            weights=self.weights,
            peers=peers,
        )

    def _update(self, x: np.ndarray, peers: np.ndarray, rng: np.random.Generator) -> None:
        prior, beta, goal = self.controls()
        problem = self._problem(x, goal, peers)
        budget = self.kl_budget_bits
        params = AgentParams(beta=beta, prior=prior, num_samples=self.D, kl_budget_bits=budget)
        for _ in range(self.map.updates_per_round):
            # With a budget the root find starts from the beta it last chose (as in-process).
            up = agent_update(self.A, problem, params, rng, beta=self.beta_used)
            self.A, self.ess, self.kl_bits = up.result.A_bar, up.result.ess, up.kl_bits
            self.beta_used = up.beta if budget is not None else beta

    def _wait_state(self, stop: threading.Event, after_tick: int) -> WorldState | None:
        next_status = time.monotonic()
        with self.inbox.cond:
            while not stop.is_set():
                st = self.inbox.state
                if st is not None and (st.tick > after_tick or st.done):
                    return st
                self.inbox.cond.wait(0.05)
                if time.monotonic() >= next_status:
                    self.inbox.cond.release()
                    try:
                        self.inbox.take_plans()  # checked and counted while there is no state
                        self.publish_status()
                    finally:
                        self.inbox.cond.acquire()
                    next_status = time.monotonic() + self.cfg.status_period_s
        return None

    def run(self, stop: threading.Event) -> None:
        self.declare()
        last_status = 0.0
        last_tick = -1
        plan_tick = -1
        rng = None
        said_done = False
        # Peers need a plan per world step, not one per update (docs/runtime.md): the updates
        # publish at most the publication rate (two plans per world step by default), the
        # rest only warm-start the next.
        publications = PublicationBudget(self.cfg.publish_rate_hz or 2.0 / self.limits.dt_s)
        while not stop.is_set():
            st = self._wait_state(stop, last_tick if self.map.clock == "lockstep" else -1)
            if st is None:
                break
            # Every plan received is filed (checked, counted if bad) each time round, whatever
            # the mode; the free clock's update plans against these.
            plans = self.inbox.take_plans()
            if st.done:
                self.state_name = "stopped"
                self.publish_status()
                if self.cfg.exit_when_done:
                    break
                if not said_done:
                    print(
                        f"agent {self.id}: the episode ended ({st.reason}); waiting for the "
                        "next one (Ctrl-C stops, --exit-when-done exits)",
                        file=sys.stderr,
                        flush=True,
                    )
                    said_done = True
                stop.wait(0.2)
                continue
            said_done = False
            self.state_name = "planning"
            st_pos = self._positions_of(st)
            if self.id not in st_pos:
                stop.wait(0.1)
                continue
            x = st_pos[self.id].copy()  # a row of the state's array: this one is the planner's
            self.position, self.tick, self.state_stamp_ns = x, st.tick, st.stamp_ns
            t = st.tick
            if t != plan_tick:  # a new tick: warm start from the shifted plan, fresh draws
                if plan_tick >= 0 and t > plan_tick:
                    self.A = plan_at_age(self.A, t - plan_tick)
                plan_tick = t
                rng = agent_rng(self.seed, self.id, t)
                ibr_round = 0
            mode = self._mode
            if mode != "planning":
                self.state_name = mode
                self._fixed_plan(t, x, mode)
                if self.map.clock == "lockstep":
                    last_tick = t
                else:
                    stop.wait(0.1)
            elif self.map.clock == "lockstep":
                self._lockstep_tick(stop, t, x, st_pos, rng)
                last_tick = t
            else:
                t_start, cpu_start, wall_start = time.monotonic(), time.thread_time(), time.time()
                with self.inbox.cond:
                    alive = set(self.inbox.alive)
                self._update(x, self._peer_array(st_pos, plans, t, alive), rng)
                ibr_round += 1
                actions, positions = self._plan(x)
                if publications.take(time.monotonic()):
                    self.publish_plan(t, ibr_round, actions, positions)
                else:
                    self.updates.append(time.monotonic())
                self.rate.observe(
                    time.monotonic() - t_start,
                    time.thread_time() - cpu_start,
                    self.inbox.take_delays_ms(),
                )
                stop.wait(self.rate.wait_s(wall_start, time.time()))
            if time.monotonic() - last_status >= self.cfg.status_period_s:
                self.publish_status()
                last_status = time.monotonic()

    def _lockstep_tick(
        self, stop, t: int, x: np.ndarray, st_pos: dict[str, np.ndarray], rng
    ) -> None:
        """Round 0 (the warm start), then N_IBR rounds against the previous round's plans."""
        actions, positions = self._plan(x)
        self.publish_plan(t, 0, actions, positions)
        for r in range(1, self.map.ibr_rounds + 1):
            deadline = time.monotonic() + self.cfg.round_deadline_s
            with self.inbox.cond:
                while not stop.is_set():
                    got = self.inbox.by_round.get((t, r - 1), {})
                    missing = [p for p in self.peers if p in self.inbox.alive and p not in got]
                    if not missing or time.monotonic() > deadline:
                        if missing:
                            log.warning(
                                "tick %d round %d: no plan from %s; they count as obstacles",
                                t,
                                r,
                                missing,
                            )
                        break
                    self.inbox.cond.wait(0.05)
                got = dict(self.inbox.by_round.get((t, r - 1), {}))
                alive = set(self.inbox.alive)
            if stop.is_set():
                return
            self._update(x, self._peer_array(st_pos, got, t, alive), rng)
            actions, positions = self._plan(x)
            self.publish_plan(t, r, actions, positions)


def run_agent(cfg: NodeConfig, stop: threading.Event) -> None:
    """Start the agent on the bus and plan until ``stop`` (or the end, with exit_when_done).

    Raises:
        AgentStartError: no world map in time, or this agent cannot fly in it.
    """
    validate_agent_id(cfg.id)
    bad = BadMessages(log)
    node = None
    # Models sent by set-prior live here for the agent's lifetime and go with it.
    with (
        tempfile.TemporaryDirectory(prefix=f"ibr-{cfg.id}-models-") as cache,
        open_session(cfg.bus) as session,
    ):
        supervisor = Supervisor(session, stop, log, who=f"agent {cfg.id}")
        supervisor.start()
        try:
            world = fetch_world_map(
                session, timeout_s=cfg.map_timeout_s, stop=stop, bad=bad, log=log, who=cfg.id
            )
        except WorldMapUnavailableError as e:
            if stop.is_set():
                return
            raise AgentStartError(str(e)) from None
        settings = settings_from_map(cfg, world)
        try:
            node = AgentNode(cfg, session, world, settings, bad, Path(cache))
        except ValueError as e:  # the map's limits or weights are inconsistent
            raise AgentStartError(f"the world's map cannot be planned in: {e}") from None
        try:
            node.run(stop)
        finally:
            supervisor.close()


def _parser() -> argparse.ArgumentParser:
    d = NodeConfig
    p = argparse.ArgumentParser(
        prog="agent", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--id", required=True, help="this agent's id, as in the world's map")
    p.add_argument(
        "--scenario", help="refuse a world that flies another scenario (a name or a TOML path)"
    )
    p.add_argument("--beta", type=float, help="rationality level (overrides the map)")
    p.add_argument(
        "--kl-budget-bits",
        type=float,
        metavar="K",
        help="an information budget [bits] instead of a fixed beta (docs/planner.md)",
    )
    p.add_argument("--prior", metavar="SPEC", help="prior spec, e.g. informed:sigma=0.5")
    p.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "Z"), help="goal [m]")
    p.add_argument("--seed", type=int, help="run seed (overrides the map)")
    p.add_argument("--samples", type=int, metavar="D", help="samples per update")
    p.add_argument(
        "--max-rate-hz",
        type=float,
        default=d.max_rate_hz,
        help="free clock: plan at most this often",
    )
    p.add_argument(
        "--publish-rate-hz",
        type=float,
        default=d.publish_rate_hz,
        help="publish plans at most this often (default 0: two per world step)",
    )
    p.add_argument("--exit-when-done", action="store_true", help="exit when the episode ends")
    p.add_argument(
        "--map-timeout-s",
        type=float,
        default=d.map_timeout_s,
        help="wait this long for the world map",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log more")
    add_bus_arguments(p)
    return p


def _checked_budget(bits: float) -> float:
    try:
        return check_budget(bits, "--kl-budget-bits")
    except ValueError as e:
        raise AgentStartError(str(e)) from None


def _checked_spec(text: str) -> str:
    try:
        parse_prior_spec(text)  # the grammar and the ranges now; the model loads with the map
    except PriorSpecError as e:
        raise AgentStartError(f"--prior: {e}") from None
    return text


def config_from_args(args: argparse.Namespace) -> NodeConfig:
    """The `NodeConfig` of parsed arguments.

    Raises:
        LimitError: an override is out of range (the message names the flag).
        AgentStartError: ``--prior`` does not parse.
        BusConfigError: the bus flags are invalid.
    """
    return NodeConfig(
        id=args.id,
        scenario=args.scenario,
        beta=None if args.beta is None else check_beta(args.beta, "--beta"),
        kl_budget_bits=None
        if args.kl_budget_bits is None
        else _checked_budget(args.kl_budget_bits),
        prior=None if args.prior is None else _checked_spec(args.prior),
        goal=None if args.goal is None else check_point(args.goal, "--goal"),
        seed=None if args.seed is None else check_seed(args.seed, "--seed"),
        samples=None if args.samples is None else check_samples(args.samples, "--samples"),
        bus=bus_from_args(args, identity=args.id),
        exit_when_done=args.exit_when_done,
        map_timeout_s=args.map_timeout_s,
        max_rate_hz=args.max_rate_hz,
        publish_rate_hz=args.publish_rate_hz,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `agent` console script."""
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format=f"%(asctime)s agent {args.id} %(levelname)s %(message)s",
    )
    try:
        cfg = config_from_args(args)
        with stop_on_signals() as stop:
            run_agent(cfg, stop)
    except (AgentStartError, LimitError, BusConfigError, InvalidAgentIdError) as e:
        print(f"agent: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
