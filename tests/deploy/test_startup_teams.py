"""Big teams through the flight path: thirty simulated Crazyflies connect and answer through
cflib's real udp:// driver (CI), and fly crossing-30 and crossing-20 through ``--sitl``
(``--run-slow``)."""

import json
import subprocess
import sys
import time

import pytest

from coordinator.sitl import write_fleet
from deploy.fleet import load_fleet
from deploy.link import cflib_factory
from deploy.startup import start_fleet
from scenario.files import load_scenario
from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console

# Start-up of thirty links, measured on 2 cores: about 4 s alone, 9 s beside twenty agents
# warming up; the bound leaves room for a loaded CI machine.
THIRTY_START_S = 60.0


def test_thirty_drones_connect_and_answer_at_start(tmp_path):
    scenario = load_scenario("crossing-30")
    path, ports, _, _ = write_fleet(scenario, tmp_path)
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_crazyflie",
            *(
                f"--vehicle={a.id}={ports[a.id]}@{a.start[0]},{a.start[1]},0"
                for a in scenario.agents
            ),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
        env=child_env(),
    )
    try:
        assert "ready" in sim.stdout.readline()
        t0 = time.monotonic()
        started = start_fleet(load_fleet(path), cflib_factory, require_all=True)
        took_s = time.monotonic() - t0
        try:
            assert sorted(started.links) == sorted(scenario.ids)
            assert all(a.firmware and a.battery_v for a in started.answers.values())
            slowest = max(a.connect_s for a in started.answers.values())
            print(f"thirty drones up in {took_s:.1f} s (slowest link {slowest:.1f} s)")
            assert took_s < THIRTY_START_S, took_s
        finally:
            for link in started.links.values():
                link.close()
    finally:
        sim.terminate()
        sim.wait(timeout=10)


def launch_sitl(scenario: str, timeout_s: float, *more: str) -> dict:
    out = subprocess.run(
        [
            *console("coordinator", "coordinator.cli"),
            "launch",
            scenario,
            "--sitl",
            "--json",
            "--listen",
            free_endpoint(),
            *more,
        ],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        stdin=subprocess.DEVNULL,
        env=child_env(),
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def assert_every_drone_flew_to_its_goal(s: dict) -> None:
    where = {a["id"]: (a["reached_goal"], a["flight"]) for a in s["agents"]}
    assert s["end_reason"] == "all drones at their goals", (s["end_reason"], where)
    assert s["collisions_total"] == 0 and s["success"], s["collisions_total"]
    for a in s["agents"]:
        f = a["flight"]
        assert f["took_off"] and f["landed"] and f["final_phase"] == "landed", (a["id"], f)
        assert f["reason"].startswith("the world ended"), (a["id"], f)  # none landed early
        assert a["reached_goal"], a["id"]


# Both fly since the agents run at a lower CPU priority than the flight path in a --sitl run
# (`coordinator.sitl.AGENT_NICE_SITL`); before, they landed for lost tracking on 2 cores.
@pytest.mark.slow
def test_thirty_drones_fly_crossing_30_through_sitl():
    assert_every_drone_flew_to_its_goal(launch_sitl("crossing-30", 900))


@pytest.mark.slow
def test_twenty_drones_fly_crossing_20_through_sitl():
    assert_every_drone_flew_to_its_goal(launch_sitl("crossing-20", 900))


@pytest.mark.slow
def test_twenty_drones_on_four_simulated_radios_fly_crossing_20():
    """Five drones per radio (the budget fits: docs/deploy.md): every drone at its goal, its
    extpos near the rate asked (measured 46-48 Hz of 55) and its setpoints at 30 Hz."""
    s = launch_sitl("crossing-20", 900, "--radios", "4")
    assert_every_drone_flew_to_its_goal(s)
    for a in s["agents"]:
        assert a["flight"]["extpos_rate_hz"] >= 40 and a["flight"]["setpoint_rate_hz"] >= 25, a
