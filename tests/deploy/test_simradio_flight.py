"""Flights through simulated Crazyradios: `coordinator launch --sitl --radios N`, cflib's radio
driver (`deploy.simradio`) to sim-radio processes relaying to the simulated Crazyflies.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from coordinator.cli import CliError, LaunchConfig, radio_losses
from coordinator.sitl import (
    CONNECT_PACKETS,
    plan_radios,
    radio_connect_s,
    radio_uris,
    takeoff_ticks,
)
from deploy.budget import EXTPOS_MIN_HZ
from deploy.radio_sender import safety_budget
from deploy.safety import SafetyConfig
from deploy.startup import MOCAP_HZ
from runtime.radio import RADIO_PACKETS_PER_S, radio_of
from scenario.files import load_scenario
from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console


def launch(scenario: str, *args: str, timeout_s: float = 300.0) -> dict:
    """`coordinator launch SCENARIO --sitl --json ARGS` as a process: its summary."""
    out = subprocess.run(
        [*console("coordinator", "coordinator.cli"), "launch", scenario, "--sitl", "--json",
         "--listen", free_endpoint(), *args],
        capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL,
        env=child_env(),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def flights(summary: dict) -> dict[str, dict]:
    return {a["id"]: a["flight"] for a in summary["agents"]}


def assert_flown_and_landed(summary: dict, radios: int) -> None:
    """Every drone took off, flew until the world ended (none landed early) and landed, no
    collision, each on its radio with its extpos and setpoint rates in the summary.

    The bridge asks each drone's radio for at least `EXTPOS_MIN_HZ` (the budget); what arrives
    depends on the machine too (ten cflib links in one Python process: 54 Hz idle, 39.7 Hz seen
    beside another flight), so the flight asserts a floor above what a sender that blocks its
    radio's drones gives (25 Hz), and the rate got against the rate asked is measured by
    benchmarks/radio.py."""
    assert summary["part_lost"] == "" and summary["collisions_total"] == 0, summary
    on = {f["radio"] for f in flights(summary).values()}
    assert on == {f"radio-{k}" for k in range(radios)}, on
    per_radio = -(-len(summary["agents"]) // radios)
    assert safety_budget(per_radio, MOCAP_HZ, SafetyConfig()).extpos_hz >= EXTPOS_MIN_HZ
    for drone, f in flights(summary).items():
        assert f["took_off"] and f["landed"] and f["final_phase"] == "landed", (drone, f)
        assert f["reason"].startswith("the world ended"), (drone, f)
        assert f["extpos_rate_hz"] >= 33.0 and f["setpoint_rate_hz"] >= 20.0, (drone, f)


def test_swap_gap_flies_through_one_simulated_radio_with_its_rates_in_the_summary():
    s = launch("swap-gap", "--radios", "1")
    assert s["mode"] == "distributed-sitl"
    assert_flown_and_landed(s, radios=1)


def test_ten_drones_on_two_radios_fly_crossing_10_and_land():
    s = launch("crossing-10", "--radios", "2")
    assert_flown_and_landed(s, radios=2)
    assert s["end_reason"] == "all drones at their goals", s["end_reason"]


def test_ten_percent_loss_on_one_radio_the_flight_completes():
    s = launch("swap-gap", "--radios", "2", "--radio-loss", "0.1")
    assert_flown_and_landed(s, radios=2)


@pytest.mark.parametrize(
    "flags, why",
    [
        (dict(radios=2), "--radios sets the simulated Crazyradios of --sitl: add --sitl"),
        (dict(sitl=True, radios=17), "--radios must be within 0..16, got 17"),
        (dict(sitl=True, radio_loss="0.1"), "--radio-loss sets the loss .* add --radios N"),
        (dict(sitl=True, radios=1, radio_loss="x"), r"expected LOSS\[,LOSS...\], got 'x'"),
        (dict(sitl=True, radios=1, radio_loss="0.1,0.2"), "at most 1, got '0.1,0.2'"),
        (dict(sitl=True, radios=1, radio_loss="1.0"), r"within 0..1 \(1 excluded\)"),
    ],
)
def test_launch_refuses_radio_flags_that_cannot_fly(flags, why):
    with pytest.raises(CliError, match=why):
        radio_losses(LaunchConfig(scenario="swap-gap", **flags))


def test_launch_deals_the_drones_over_the_radios():
    s = load_scenario("crossing-10")
    plans = plan_radios(s.ids, 2)
    assert [list(p.addresses) for p in plans] == [s.ids[0::2], s.ids[1::2]]
    uris = radio_uris(plans)
    assert len({radio_of(u) for u in uris.values()}) == 2 and len(set(uris.values())) == 10
    assert radio_connect_s(10, 2) == pytest.approx(5 * CONNECT_PACKETS / RADIO_PACKETS_PER_S)
    assert takeoff_ticks(s, 2) > takeoff_ticks(s) == takeoff_ticks(s, 0)
