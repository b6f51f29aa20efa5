"""How often an agent plans and publishes: the planning rate (`PlanningRate`), read from how
congested the machine and the bus are and how much room the host has (`host_cpu_s`), and which
finished updates publish their plan (`PublicationBudget`). docs/runtime.md tells the why.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import psutil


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
    t = psutil.cpu_times()
    idle = t.idle + getattr(t, "iowait", 0.0)
    # Linux counts a guest's time in user (and nice) too.
    total = sum(t) - getattr(t, "guest", 0.0) - getattr(t, "guest_nice", 0.0)
    return idle, total, time.process_time()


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
