"""The adaptive planning rate: it backs off when peer plans queue or the CPU is short, climbs
back when both clear, and a clock offset between hosts does not read as queueing."""

import logging
import time
from types import SimpleNamespace

from agent.node import PlanningRate, _Inbox
from bus_schemas import keys
from bus_schemas.messages import encode
from bus_schemas.process import BadMessages
from tests.support.payloads import valid_plan


def test_queued_plans_cut_the_rate_to_one_plan_per_world_step_and_a_clear_bus_restores_it():
    rate = PlanningRate(max_hz=50.0, min_hz=5.0)
    for _ in range(100):
        rate.observe(0.001, 0.001, late_ms=PlanningRate.LATE_MS * 2)
    assert rate.hz == 5.0, "never below a plan per world step"
    rate.observe(0.001, 0.001, late_ms=PlanningRate.LATE_MS / 4)
    assert rate.hz == 5.5, "additive increase"
    for _ in range(200):
        rate.observe(0.001, 0.001, late_ms=0.0)
    assert rate.hz == 50.0, "back to the cap, never above"
    rate.observe(0.001, 0.001, late_ms=PlanningRate.LATE_MS * 0.75)  # in the dead band
    assert rate.hz == 50.0
    rate.observe(0.010, 0.001)  # waited for a core for 9 of its 10 ms
    assert rate.hz == 40.0, "multiplicative decrease"


def _sample(plan):
    key = keys.plan(plan.agent_id, "0_0")
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: encode(plan)))


def test_queueing_delay_is_measured_above_the_quickest_plan_so_a_clock_offset_is_not_congestion():
    inbox = _Inbox("cf2", 20, BadMessages(logging.getLogger("test")))
    offset_ns = 400_000_000  # the peer's clock runs 400 ms behind ours
    for seq in range(20):
        inbox.on_plan(_sample(valid_plan(seq=seq, stamp_ns=time.time_ns() - offset_ns)))
    assert inbox.latency_ms[-1][1] >= 400, "the raw latency carries the offset"
    assert inbox.take_latest_ms() < 20, "the queueing delay does not"
    assert inbox.take_latest_ms() == 0.0, "taken: reset until the next plan"
    inbox.on_plan(_sample(valid_plan(seq=21, stamp_ns=time.time_ns() - offset_ns - 60_000_000)))
    assert 55 < inbox.take_latest_ms() < 80, "a plan 60 ms later than the others queued 60 ms"
