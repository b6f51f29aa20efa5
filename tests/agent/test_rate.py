"""The adaptive planning rate: whole updates per world step, a step down when peer plans queue
or the CPU is short, back up when both clear; update times spread over the team; and a clock
offset between hosts does not read as queueing."""

import itertools
import logging
import random
import time
from types import SimpleNamespace

from agent.inbox import Inbox
from agent.pacing import PlanningRate, PublicationBudget, host_cpu_s
from bus_schemas import keys
from bus_schemas.messages import encode
from runtime.process import BadMessages
from tests.support.payloads import garbage_payloads, valid_plan

DT = 0.2  # a world step [s]


def _rate(max_hz: float = 50.0, phase: float = 0.0) -> PlanningRate:
    """A planning rate whose first period starts at t = 0."""
    rate = PlanningRate(max_hz=max_hz, dt_s=DT, phase=phase)
    rate.observe(0.0, 0.0, [], now=0.0)
    return rate


def _periods(rate: PlanningRate, n: int, t0: float, *, late_ms=0.0, starved=1.0) -> float:
    """Feed ``n`` control periods of ten updates each; returns the time after them."""
    for k in range(n):
        start = t0 + k * rate.PERIOD_S
        for j in range(1, 11):  # the last exactly at the period's end
            rate.observe(0.001 * starved, 0.001, [late_ms] * 3, now=start + j * rate.PERIOD_S / 10)
    return t0 + n * rate.PERIOD_S


def test_queued_plans_step_the_rate_down_to_one_plan_per_world_step_and_a_clear_bus_restores_it():
    rate = _rate()
    assert rate.hz == 5.0, "starts at one update a world step"
    t = _periods(rate, 2, 0.0, late_ms=PlanningRate.LATE_MS * 0.75)
    assert rate.hz == 10.0, "two periods not congested: two a world step"
    t = _periods(rate, 2, t)
    assert rate.hz == 20.0, "doubling while nothing was congested yet"
    t = _periods(rate, 1, t, late_ms=PlanningRate.LATE_MS * 2)
    assert rate.hz == 10.0, "the first congested period ends the slow start: half the rate"
    t = _periods(rate, 1, t, late_ms=PlanningRate.LATE_MS * 2)
    t = _periods(rate, 1, t, late_ms=0.0)
    t = _periods(rate, 1, t, late_ms=PlanningRate.LATE_MS * 2)
    assert rate.hz == 10.0, "one congested period is a passing burst"
    t = _periods(rate, 1, t, late_ms=PlanningRate.LATE_MS * 2)
    assert rate.hz == 5.0, "two in a row take a step down"
    t = _periods(rate, 10, t, late_ms=PlanningRate.LATE_MS * 2)
    assert rate.hz == 5.0, "never below a plan per world step"
    t = _periods(rate, 2, t, late_ms=PlanningRate.LATE_MS * 0.75)
    assert rate.hz == 10.0, "below two a step, not congested is enough to come back"
    t = _periods(rate, 8, t, late_ms=PlanningRate.LATE_MS * 0.75)
    assert rate.hz == 10.0, "above it, plans that queue a little hold the rate"
    t = _periods(rate, 4, t, late_ms=0.0)
    assert rate.hz == 15.0, "four clear periods: a step up"
    t = _periods(rate, 200, t, late_ms=0.0)
    assert rate.hz == 50.0, "up to the cap, never above"
    _periods(rate, 2, t, starved=10.0)  # updates waited for a core 9 ms of every 10
    assert rate.hz == 45.0, "a starved CPU steps down too"


def test_the_rate_decides_per_period_of_wall_time_not_per_update():
    fast, slow = _rate(), _rate()
    for i in range(1, 401):  # 4 s: four hundred updates for one, forty for the other, all clear
        fast.observe(0.001, 0.001, [1.0], now=i / 100)
        if i % 10 == 0:
            slow.observe(0.001, 0.001, [1.0] * 10, now=i / 100)
    assert fast.hz > 10.0, "both climbed"
    assert fast.hz == slow.hz, "an agent that plans fast climbs no faster than a slow one"


def test_one_late_plan_among_many_is_not_congestion_but_a_tenth_of_them_is():
    rate = _rate()
    late = PlanningRate.LATE_MS * 3
    t = _periods(rate, 2, 0.0)
    for _ in range(2):
        t += rate.PERIOD_S  # exact: a power of two
        rate.observe(0.001, 0.001, [1.0] * 29 + [late], now=t)
    assert rate.hz == 20.0, "the 90th percentile, not the worst: clear, it climbs on"
    for _ in range(2):
        t += rate.PERIOD_S
        rate.observe(0.001, 0.001, [1.0] * 25 + [late] * 5, now=t)
    assert rate.hz == 10.0, "a tenth of them is: the first congestion halves the rate"


def test_a_step_up_that_does_not_hold_makes_the_next_wait_twice_as_long():
    """At fifty agents on two cores every agent sits at one update a step; each one that
    stepped up after a second without congestion congested everyone's plans again."""
    congested, fine = PlanningRate.LATE_MS * 2, PlanningRate.LATE_MS * 0.75
    rate = _rate()
    t = _periods(rate, 1, 0.0, late_ms=congested)  # the slow start ends at once
    waits = []
    for _ in range(6):
        n = 0
        while rate.hz == 5.0:
            t, n = _periods(rate, 1, t, late_ms=fine), n + 1
        waits.append(n)
        t = _periods(rate, 2, t, late_ms=congested)  # the probe fails
        assert rate.hz == 5.0
    assert waits == [2, 4, 8, 16, 32, 32], "twice as long each time, up to a limit"
    while rate.hz == 5.0:
        t = _periods(rate, 1, t, late_ms=fine)
    t = _periods(rate, PlanningRate.HOLD, t, late_ms=fine)
    assert rate.hz == 10.0, "this one holds"
    t = _periods(rate, 2, t, late_ms=congested)
    assert rate.hz == 5.0, "a cut long after a held step is congestion, not a failed probe"
    t = _periods(rate, 2, t, late_ms=fine)
    assert rate.hz == 10.0, "and the wait is back to two periods"


def test_a_cap_below_one_plan_per_world_step_is_kept():
    rate = _rate(2.0)
    assert rate.hz == 2.0
    _periods(rate, 20, 0.0)
    assert rate.hz == 2.0
    assert PlanningRate(max_hz=0.0, dt_s=DT).max_steps > 100, "0 means no cap"


def test_update_times_spread_over_the_team_by_phase():
    n = 20
    rates = [PlanningRate(max_hz=50.0, dt_s=DT, phase=i / n) for i in range(n)]
    started = 1_000_000.0123  # all agents start an update at the same moment
    period = 1.0 / rates[0].hz
    wakes = sorted((started + r.wait_s(started, started + 0.001)) % period for r in rates)
    gaps = [b - a for a, b in itertools.pairwise(wakes)]
    assert min(gaps) > period / n * 0.9, "one agent every period / N, not all at once"
    for r in rates:  # and each keeps about its period
        w = r.wait_s(started, started + 0.001)
        assert 0.5 / r.hz <= w + 0.001 <= 1.5 / r.hz
    assert rates[0].wait_s(started, started + 1.0) == 0.0, "an overrun goes on at once"
    stepped_back = rates[0].wait_s(started, started - 3600.0)  # the wall clock set back an hour
    assert stepped_back <= 1.5 / rates[0].hz, "a clock step never parks the planner"


def _raw_sample(key: str, data: bytes):
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: data))


def _sample(plan):
    return _raw_sample(keys.plan(plan.agent_id, "0_0"), encode(plan))


def test_queueing_delay_is_measured_above_the_quickest_plan_so_a_clock_offset_is_not_congestion():
    inbox = Inbox("cf2", 20, BadMessages(logging.getLogger("test")))
    offset_ns = 400_000_000  # the peer's clock runs 400 ms behind ours
    for seq in range(20):
        inbox.on_plan(_sample(valid_plan(seq=seq, stamp_ns=time.time_ns() - offset_ns)))
    inbox.take_plans()
    assert inbox.latency_ms[-1][1] >= 400, "the raw latency carries the offset"
    delays = inbox.take_delays_ms()
    assert len(delays) == 20 and max(delays) < 20, "the queueing delay does not"
    assert inbox.take_delays_ms() == [], "taken: empty until the next plan"
    inbox.on_plan(_sample(valid_plan(seq=21, stamp_ns=time.time_ns() - offset_ns - 60_000_000)))
    inbox.take_plans()
    (late,) = inbox.take_delays_ms()
    assert 55 < late < 80, "a plan 60 ms later than the others queued 60 ms"


def test_the_inbox_keeps_rounds_only_in_lockstep_and_only_for_the_last_ticks():
    """A free-clock agent updates many times a tick and never asks for rounds: keeping every
    plan by (tick, round) grew without bound (about a hundred plans a second at 50 agents)."""
    free = Inbox("cf2", 20, BadMessages(logging.getLogger("test")))
    lockstep = Inbox("cf2", 20, BadMessages(logging.getLogger("test")), rounds=True)
    for tick in range(200):
        for r in range(4):
            for inbox in (free, lockstep):
                inbox.on_plan(_sample(valid_plan(seq=tick * 4 + r, tick=tick, ibr_round=r)))
    assert free.take_plans()["cf1"].tick == 199 and free.by_round == {}
    kept = sorted({t for t, _ in lockstep.by_round})
    assert kept == [197, 198, 199], "the rounds of the last ticks, no more"
    assert len(lockstep.by_round) == 3 * 4
    assert lockstep.by_round[(199, 3)]["cf1"].seq == 199 * 4 + 3


def test_free_clock_plans_are_filed_by_the_planner_all_checked_and_timed_at_their_arrival():
    """The subscription's thread only notes a plan; the planner decodes the batch (a thread
    woken per plan decoded at several times the cost). Nothing is lost by the wait: every plan
    is checked and a bad one counted, even one a good plan overtook, and the latency is the
    arrival's, not the filing's."""
    bad = BadMessages(logging.getLogger("test"))
    inbox = Inbox("cf2", 20, bad)
    garbage = garbage_payloads()
    for k, payload in enumerate(garbage):
        inbox.on_plan(_sample(valid_plan(seq=2 * k)))
        inbox.on_plan(_raw_sample(keys.plan("cf1", "0_0"), payload))
    inbox.on_plan(_sample(valid_plan(seq=99, stamp_ns=time.time_ns())))
    assert inbox.latest == {} and bad.total == 0, "nothing decoded on the callback"
    time.sleep(0.1)
    plans = inbox.take_plans()
    assert plans["cf1"].seq == 99, "the latest good plan, whatever came between"
    assert bad.total == len(garbage), bad.snapshot()
    assert {"malformed", "invalid", "bad-shape", "non-finite", "version"} <= set(bad.snapshot())
    assert inbox.latency_ms[-1][1] < 50, "timed when it arrived, not 100 ms later when filed"
    assert inbox.take_plans()["cf1"].seq == 99 and bad.total == len(garbage), "filed once"
    inbox.on_plan(_sample(valid_plan(agent_id="cf2", seq=5)))  # under the agent's own id
    assert "cf2" not in inbox.take_plans() and bad.snapshot()["wrong-sender"] == 1


def test_free_clock_plans_past_the_pending_bound_are_counted_not_dropped_silently():
    """The planner files the pending plans each time round its loop; if it could not for
    long (a warm-up on a cold cache), the oldest go unread, and each is counted."""
    bad = BadMessages(logging.getLogger("test"))
    inbox = Inbox("cf2", 20, bad)
    inbox.PENDING = 8
    inbox.pending = type(inbox.pending)(maxlen=8)
    for seq in range(11):
        inbox.on_plan(_sample(valid_plan(seq=seq, stamp_ns=time.time_ns())))
    assert bad.snapshot() == {"overflow": 3}
    assert inbox.take_plans()["cf1"].seq == 10 and len(inbox.latency_ms) == 8
    assert inbox.received == 11, "what it heard counts the plans it could not read"


def test_updates_at_the_publication_rate_all_publish_however_they_drift_against_the_ticks():
    """Publication slots counted per world tick lost a plan whenever three updates fell in one
    tick and one in the next: twenty agents at two updates a step published 8.7 plans/s."""
    rng = random.Random(0)
    budget, published = PublicationBudget(10.0), 0
    for k in range(1000):  # ten update slots a second, each update ending 0-40 ms into its slot
        published += budget.take(k * 0.1 + rng.uniform(0.0, 0.04))
    assert published >= 990, "every update at the rate publishes"
    fast, t, published = PublicationBudget(10.0), 0.0, 0
    for _ in range(3000):  # thirty updates a second
        t += 1 / 30
        published += fast.take(t)
    assert abs(published / t - 10.0) < 0.2, "faster updates publish at the rate, no more"
    assert fast.take(t + 5.0) and fast.take(t + 5.01) is False, "after a pause: one at once"


class _Host:
    """A host whose idle share each period is `share`, with this process's updates a share
    `scaling` of its CPU: (idle, total, own) CPU seconds so far, one second of the host's more
    each call (`PlanningRate` reads it once a period; `_periods` feeds 10 ms of updates)."""

    def __init__(self, share: float, scaling: float = 1.0) -> None:
        self.share, self.scaling = share, scaling
        self.idle = self.total = self.own = 0.0

    def __call__(self) -> tuple[float, float, float]:
        self.idle, self.total = self.idle + self.share, self.total + 1.0
        self.own += 0.01 / self.scaling
        return self.idle, self.total, self.own


def test_a_step_up_waits_until_the_host_could_afford_every_process_taking_it():
    """Fifty agents on two cores see the same clear signals: had they all doubled on a machine
    a third idle, the queues would grow before any signal said so."""
    host = _Host(0.3)
    rate = PlanningRate(max_hz=50.0, dt_s=DT, host=host)
    rate.observe(0.0, 0.0, [], now=0.0)
    t = _periods(rate, 6, 0.0)
    assert rate.hz == 5.0, "clear, but twice the load would leave the host no idle share"
    host.share = 0.75  # twice the load leaves 50% idle: more than the reserve (30%)
    t = _periods(rate, 1, t)
    assert rate.hz == 10.0, "the step that waited is taken once it fits, clear periods kept"
    host.share = 0.62
    t = _periods(rate, 3, t)
    assert rate.hz == 10.0, "a doubling from 62% idle leaves 24%: no, and the slow start ends"
    t = _periods(rate, 1, t)  # a step is one more now, after four clear periods
    assert rate.hz == 15.0, "x1.5 from 62% idle leaves 43%"
    assert abs(rate.idle - 0.62) < 1e-9, "the share it judged by"
    host.share = 0.45
    t = _periods(rate, 12, t)
    assert rate.hz == 15.0, "x4/3 from 45% idle leaves 27%: under the reserve"
    host.scaling = 0.25  # the updates are a quarter of the process's CPU: the rest stays
    _periods(rate, 1, t)
    assert rate.hz == 20.0, "only the updates grow with the step: 1 - 0.55 * (1 + 0.25 / 3)"
    assert abs(rate.scaling - 0.25) < 1e-9


def test_the_host_reading_is_the_machine_s_idle_and_total_cpu_seconds():
    idle0, total0, own0 = host_cpu_s()
    t = time.process_time()
    while time.process_time() - t < 0.2:  # busy: this process's CPU grows
        pass
    idle1, total1, own1 = host_cpu_s()
    assert 0.0 <= idle0 <= total0 and total1 > total0, "seconds since boot, growing"
    assert -1e-6 <= idle1 - idle0 <= total1 - total0 + 1e-6, "sums of clock ticks, rounded"
    assert own1 - own0 >= 0.2, "this process's CPU seconds"
