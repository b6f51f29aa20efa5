"""The agent process on a live bus: real Zenoh on loopback, the world and each agent a real
process."""

import signal
import subprocess
import sys
import time

import msgspec
import pytest

from agent.cli import NodeConfig
from bus_schemas import keys
from bus_schemas.messages import encode
from tests.support.bus import child_env
from tests.support.payloads import garbage_payloads, valid_plan


def test_garbage_on_every_key_is_counted_and_never_stops_the_agents(bus):
    bus.world("swap-gap", "--steps", "400")
    bus.agent("cf1", "swap-gap")
    bus.agent("cf2", "swap-gap")
    bus.wait_status(
        lambda s: {"cf1", "cf2"} <= set(s) and all(st.plan_seq > 5 for st in s.values())
    )
    before = {a: st.plan_seq for a, st in bus.status.items()}
    pub = bus.router
    # Plans travel in the cells of their drones' positions; the agents listen to theirs.
    from agent.planner.mapview import reach_m
    from scenario.files import load_scenario
    from scenario.worldmap import world_map

    cells = {keys.cell_of(x, y, reach_m(world_map(load_scenario("swap-gap"), "free")))
             for x, y in ((1.5, 3.0), (6.5, 3.0))}  # fmt: skip
    for _ in range(5):
        for key in (
            keys.WORLD_STATE,
            *(keys.plan(a, c) for a in ("cf1", "cf2", "ghost") for c in cells),
            keys.WORLD_MAP,
        ):
            for payload in garbage_payloads():
                pub.put(key, payload)
        time.sleep(0.05)
    snap = bus.wait_status(
        lambda s: (
            all(sum(s[a].bad_messages.values()) >= 20 for a in ("cf1", "cf2"))
            and all(s[a].plan_seq > before[a] + 10 for a in ("cf1", "cf2"))
        )
    )
    for a in ("cf1", "cf2"):
        reasons = snap[a].bad_messages
        assert {"malformed", "invalid", "bad-shape", "non-finite", "version"} <= set(reasons), (
            reasons
        )
    assert all(p.poll() is None for p in bus.procs.values()), bus.logs()
    assert "bad message" in (bus.tmp / "cf1.log").read_text()  # logged with the sender...
    assert "from world" in (bus.tmp / "cf1.log").read_text()
    # ... and SIGINT / SIGTERM stop an agent cleanly: within a second on an idle machine (the
    # bound leaves a loaded one room: Python and Zenoh's own teardown).
    for agent, sig in (("cf1", signal.SIGINT), ("cf2", signal.SIGTERM)):
        p = bus.procs[agent]
        t0 = time.monotonic()
        p.send_signal(sig)
        assert p.wait(timeout=5) == 0, bus.logs()
        assert time.monotonic() - t0 < 3.0


def _flat(text: str) -> str:
    """``text`` on one line: a message boxed and wrapped to the terminal, read as written."""
    return " ".join(text.replace("│", " ").split())


def test_agent_cli_refuses_bad_input_clearly(bus):
    def run(*args, timeout=30):
        return subprocess.run(
            [sys.executable, "-m", "agent.cli", *args, *bus.bus_args()],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=child_env(),
        )

    # Refused before the bus is asked anything:
    out = run("--id", "cf1", "--prior", "levy")
    assert out.returncode == 2 and "--prior: prior spec 'levy': unknown kind" in _flat(out.stderr)
    out = run("--id", "cf/1")
    assert out.returncode == 2 and "agent id 'cf/1' is invalid" in _flat(out.stderr)
    out = run("--id", "cf1", "--samples", "0")
    assert out.returncode == 2 and "--samples must be in 1..1000000, got 0" in _flat(out.stderr)
    t0 = time.monotonic()
    out = run("--id", "cf1", "--map-timeout-s", "1")
    assert (
        out.returncode == 2
        and "no world map on ibr/world/map" in out.stderr
        and "sim-world" in out.stderr
    )
    assert time.monotonic() - t0 < 10
    # Refused by what the world's map says:
    bus.world("swap-gap", "--steps", "400", "--start-timeout-s", "30")
    out = run("--id", "cf9")
    assert (
        out.returncode == 2
        and "agent 'cf9' is not in the world's map (swap-gap; agents: cf1, cf2)" in out.stderr
    )
    out = run("--id", "cf1", "--scenario", "passage")
    assert out.returncode == 2 and "the world on the bus flies 'swap-gap'" in out.stderr
    assert "Traceback" not in out.stderr


def test_a_plan_with_another_agents_id_on_my_key_is_refused(bus):
    # The key names the sender: a plan claiming to be cf2's on cf1's key is a bad message.
    bus.world("swap-gap", "--steps", "400", "--start-timeout-s", "1")  # cf1 never comes
    bus.agent("cf2", "swap-gap")
    bus.wait_status(lambda s: "cf2" in s and s["cf2"].plan_seq > 2)
    spoof = valid_plan(agent_id="cf2")
    for _ in range(10):  # in cf2's own cell, where it listens
        bus.router.put(keys.plan("cf1", keys.cell_of(6.5, 3.0, 9.0)), encode(spoof))
    snap = bus.wait_status(lambda s: s["cf2"].bad_messages.get("wrong-sender", 0) >= 5)
    assert snap["cf2"].plan_seq > 2
    assert msgspec.msgpack.decode(encode(spoof))["agent_id"] == "cf2"


def test_scenario_is_a_name_the_world_map_must_match_never_a_file():
    # Agents read no scenario file: the launcher passes the resolved scenario's name.
    with pytest.raises(
        ValueError, match=r"--scenario scenarios/bench\.toml: expected a scenario's name"
    ):
        NodeConfig(id="cf1", scenario="scenarios/bench.toml")
    assert NodeConfig(id="cf1", scenario="swap-gap").scenario == "swap-gap"
    out = subprocess.run(
        [sys.executable, "-m", "agent.cli", "--id", "cf1", "--scenario", "swap-gap.toml"],
        capture_output=True, text=True, timeout=60, env=child_env(),
    )  # fmt: skip
    assert out.returncode == 2
    assert "--scenario swap-gap.toml: expected a scenario's name" in _flat(out.stderr)
