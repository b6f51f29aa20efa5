"""Rationality as an information budget and sigma=auto, through the runtime: scenario field,
the launch and agent flags, `coordinator set-budget`, status and summaries."""

import json
import subprocess
import time

import pytest

from scenario.files import ScenarioError, parse_scenario
from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console
from tests.support.ops import coord, status_json


def launch(*args, timeout=240):
    return subprocess.run(
        [*console("coordinator", "coordinator.cli"), "launch", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
        env=child_env(),
    )


@pytest.mark.parametrize("bits", [1.0, 2.0])
def test_a_budget_is_spent_as_asked_over_a_run(bits):
    out = launch(
        "env1", "--in-process", "--json", "--samples", "100", "--kl-budget-bits", str(bits)
    )
    assert out.returncode == 0, out.stderr
    a = json.loads(out.stdout)["agents"][0]
    assert a["kl_budget_bits"] == bits
    assert a["kl_bits_mean"] == pytest.approx(bits, rel=0.1)
    assert 1e-4 <= a["beta_mean"] <= 10


def test_lockstep_with_a_budget_equals_the_in_process_run():
    args = ("swap-gap", "--json", "--seed", "2", "--kl-budget-bits", "1.5", "--steps", "25")
    dist = launch(*args, "--lockstep", "--listen", free_endpoint())
    inproc = launch(*args, "--in-process", "--order", "simultaneous")
    assert dist.returncode == 0 and inproc.returncode == 0, dist.stderr + inproc.stderr
    d, i = json.loads(dist.stdout), json.loads(inproc.stdout)
    for a, b in zip(d["agents"], i["agents"], strict=True):
        assert a["positions"] == b["positions"]  # the same floats
        assert a["beta_mean"] == pytest.approx(b["beta_mean"], rel=1e-12)
        assert a["kl_bits_mean"] == pytest.approx(1.5, rel=0.1)


def test_set_budget_at_runtime_and_set_beta_drops_it(run):
    out = coord(run, "set-budget", "cf1", "2")
    assert out.returncode == 0 and "cf1: ok: budget 2 bits" in out.stdout, out.stdout
    time.sleep(1.5)
    agents, _ = status_json(run)
    assert agents["cf1"]["kl_budget_bits"] == 2.0
    assert agents["cf1"]["kl_bits"] == pytest.approx(2.0, rel=0.1)
    assert agents["cf2"]["kl_budget_bits"] is None
    out = coord(run, "set-beta", "cf1", "0.2")
    assert out.returncode == 0
    agents, _ = status_json(run)
    assert agents["cf1"]["kl_budget_bits"] is None and agents["cf1"]["beta"] == 0.2


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("-1", "BITS must be >= 0 bits, got -1"),
        ("nan", "BITS must be a number of bits, got NaN"),
        ("1e9", "BITS must be <= "),
    ],
)
def test_bad_budgets_are_refused_with_a_clear_message(value, message):
    out = subprocess.run(
        [*console("coordinator", "coordinator.cli"), "set-budget", "cf1", value, "--connect",
         free_endpoint()],
        capture_output=True, text=True, timeout=30, env=child_env(),
    )  # fmt: skip
    assert out.returncode == 2 and message in out.stderr, out.stderr
    out = launch("env1", "--in-process", "--kl-budget-bits", value)
    assert out.returncode == 2 and "--kl-budget-bits must be" in out.stderr, out.stderr


def test_a_scenario_budget_is_checked_and_named():
    text = """
name = "t"
[world]
bounds_min = [0, 0, 0]
bounds_max = [10, 10, 4]
[[agents]]
id = "cf1"
start = [1, 1, 1]
goal = [9, 9, 1]
kl_budget_bits = 100.0
"""
    with pytest.raises(ScenarioError, match=r"t.toml: agents\[0\].kl_budget_bits: .*<= "):
        parse_scenario(text, "t.toml")
    s = parse_scenario(text.replace("100.0", "2.0"), "t.toml")
    assert s.agents[0].kl_budget_bits == 2.0


def test_sigma_auto_tunes_the_informed_spread_within_its_bounds(bus):
    bus.world("env1", "--steps", "100000", "--prior", "informed:sigma=auto", "--samples", "30")
    bus.agent("cf1", "env1", "--max-rate-hz", "20")
    # The spread moves by factors of 1.25 up or down, so it can pass through its start again
    # (an ESS near a band's edge): what matters is that it moves, whenever a status samples it.
    spreads = []

    def moved(snap) -> bool:
        st = snap.get("cf1")
        if st is None or st.plan_seq < 5:
            return False
        spreads.append(st.prior_spread_mps)
        return st.prior_spread_mps != 0.5

    st = bus.wait_status(moved, timeout=60)["cf1"]
    assert st.prior_id == "informed:sigma=auto"
    assert all(0.1 <= s <= 1.0 for s in spreads), "within its bounds all along"
