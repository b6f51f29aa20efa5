"""Neighbourhoods: an agent hears only the drones that can reach it, and never loses one that
can. Real processes on a real router; the world is long enough for several cells."""

import json
import subprocess

import numpy as np
import pytest

from agent.planner.mapview import reach_m
from bus_schemas import keys
from scenario.files import load_scenario
from scenario.worldmap import world_map
from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console

HEAD_ON = """
name = "head-on"
description = "Two drones 36 m apart fly head-on along one line."
[world]
bounds_min = [0.0, 0.0, 0.0]
bounds_max = [40.0, 8.0, 4.0]
[planner]
horizon_steps = 10
steps = 260
num_samples = 100
beta = 0.1
ibr_rounds = 1
order = "simultaneous"
goal_tolerance_m = 0.5
[[agents]]
id = "cf1"
start = [2.0, 4.0, 2.0]
goal = [38.0, 4.0, 2.0]
[[agents]]
id = "cf2"
start = [38.0, 4.0, 2.0]
goal = [2.0, 4.0, 2.0]
"""


def test_cells_around_hold_every_drone_within_reach():
    rng = np.random.default_rng(0)
    size = 5.0
    for _ in range(2000):
        a, b = rng.uniform(-50, 50, 2), rng.uniform(-6, 6, 2)
        p, q = a, a + b
        if np.linalg.norm(b) <= size:  # q can reach p: p's agent must listen to q's cell
            assert keys.cell_of(*q, size) in keys.cells_around(*p, size)


def test_far_plans_never_arrive_and_a_drone_in_reach_is_heard(bus, tmp_path):
    path = tmp_path / "head-on.toml"
    path.write_text(HEAD_ON)
    s = load_scenario(path)
    reach = reach_m(world_map(s, "free"))
    assert 36 > 3 * reach, "they start out of each other's neighbourhoods"
    bus.world(str(path))
    for a in ("cf1", "cf2"):
        bus.agent(a, "head-on", "--exit-when-done", "--max-rate-hz", "20")
    # Far apart: each plans, and has received no plan of the other (the router kept them).
    far = bus.wait_status(lambda st: {"cf1", "cf2"} <= set(st) and all(
        x.plan_seq > 20 for x in st.values()))  # fmt: skip
    assert all(far[a].peer_latency_p50_ms is None for a in ("cf1", "cf2")), far
    assert all(far[a].peer_plans_received == 0 for a in ("cf1", "cf2")), far
    assert all(far[a].peer_plans_per_s == 0 for a in ("cf1", "cf2")), far
    assert set(far["cf1"].peers_alive) == {"cf2"}, "alive, only not heard"
    # Closing in: each hears the other's plans, and they pass without touching.
    near = bus.wait_status(
        lambda st: all(st[a].peer_latency_p50_ms is not None for a in ("cf1", "cf2")),
        timeout=90,
    )
    assert abs(near["cf1"].position[0] - near["cf2"].position[0]) < 3 * reach
    # What it hears, counted: the other's plans, at most its publication rate (10/s).
    assert all(near[a].peer_plans_received > 0 for a in ("cf1", "cf2")), near
    assert all(0 < near[a].peer_plans_per_s <= 11 for a in ("cf1", "cf2")), near
    assert bus.procs["world"].wait(timeout=120) == 0, bus.logs()
    rec = bus.read_record()
    assert rec["reason"] == "all drones at their goals"
    p = np.array(rec["positions"])  # (T+1, 2, 3)
    assert np.linalg.norm(p[:, 0] - p[:, 1], axis=-1).min() > 0.3  # separation 0.5 m


@pytest.mark.slow
def test_twenty_drones_in_crossing_traffic_fly_distributed_without_collision():
    out = subprocess.run(
        [*console("coordinator", "coordinator.cli"), "launch", "crossing-20", "--json",
         "--listen", free_endpoint()],
        capture_output=True, text=True, timeout=900, env=child_env(), stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["collisions_total"] == 0 and s["success"], s["end_reason"]
