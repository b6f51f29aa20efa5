"""The distributed runtime: real Zenoh on loopback, the world and each agent a real process."""

import json
import signal
import subprocess
import sys
import time

import msgspec
import numpy as np
import pytest

from bus_schemas import keys
from bus_schemas.messages import encode
from tests.clis import console
from tests.runtime.conftest import child_env, free_endpoint
from tests.runtime.test_garbage_helpers import garbage_payloads, valid_plan


def coordinator(*args, timeout=240):
    cmd = console("coordinator", "coordinator.cli")
    return subprocess.run(
        [*cmd, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
        env=child_env(),
    )


@pytest.mark.parametrize("scenario", ["swap-gap", "passage"])
def test_distributed_launch_succeeds_without_collision(scenario):
    out = coordinator("launch", scenario, "--json", "--listen", free_endpoint())
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["mode"] == "distributed-free" and s["order"] == "simultaneous"
    assert s["success"] is True and s["collisions_total"] == 0, s["end_reason"]
    assert s["lost_agents"] == {} and s["agent_errors"] == {}
    for a in s["agents"]:
        assert a["reached_goal"] and a["min_clearance_m"] > 0
        assert len(a["positions"]) == s["steps"] + 1


def test_lockstep_distributed_run_equals_the_in_process_simultaneous_run():
    args = ("swap-gap", "--json", "--seed", "3")
    dist = coordinator("launch", *args, "--lockstep", "--listen", free_endpoint())
    inproc = coordinator("launch", *args, "--in-process", "--order", "simultaneous")
    assert dist.returncode == 0 and inproc.returncode == 0, dist.stderr + inproc.stderr
    d, i = json.loads(dist.stdout), json.loads(inproc.stdout)
    assert d["mode"] == "distributed-lockstep"
    assert d["steps"] == i["steps"]
    for a, b in zip(d["agents"], i["agents"], strict=True):
        assert a["positions"] == b["positions"]  # exactly: the same floats
        assert a["utility"] == b["utility"]


def test_garbage_on_every_key_is_counted_and_never_stops_the_agents(bus):
    bus.world("swap-gap", "--steps", "400")
    bus.agent("cf1", "swap-gap")
    bus.agent("cf2", "swap-gap")
    bus.wait_status(
        lambda s: {"cf1", "cf2"} <= set(s) and all(st.plan_seq > 5 for st in s.values())
    )
    before = {a: st.plan_seq for a, st in bus.status.items()}
    pub = bus.router
    for _ in range(5):
        for key in (
            keys.WORLD_STATE,
            keys.plan("cf1"),
            keys.plan("cf2"),
            keys.plan("ghost"),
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
    # ... and SIGINT / SIGTERM stop an agent cleanly within a second.
    for agent, sig in (("cf1", signal.SIGINT), ("cf2", signal.SIGTERM)):
        p = bus.procs[agent]
        t0 = time.monotonic()
        p.send_signal(sig)
        assert p.wait(timeout=5) == 0, bus.logs()
        assert time.monotonic() - t0 < 1.0


def test_a_killed_agent_is_seen_to_vanish_held_by_the_world_and_reported(bus):
    bus.world("passage", "--steps", "60")
    for a in ("cf1", "cf2", "cf3", "cf4", "cf5"):
        bus.agent(a, "passage", "--samples", "100", "--max-rate-hz", "20")
    bus.wait_status(lambda s: len(s) == 5 and all(st.tick >= 8 for st in s.values()), timeout=90)
    bus.procs["cf3"].kill()
    snap = bus.wait_status(
        lambda s: all("cf3" not in s[a].peers_alive for a in ("cf1", "cf2", "cf4", "cf5")),
        timeout=5,
    )
    assert all(
        set(snap[a].peers_alive) == {"cf1", "cf2", "cf4", "cf5"} - {a}
        for a in ("cf1", "cf2", "cf4", "cf5")
    )
    assert bus.procs["world"].wait(timeout=60) == 0, bus.logs()
    rec = bus.read_record()
    lost = rec["lost_at_step"]["cf3"]
    pos = np.array(rec["positions"])
    held = pos[lost + 1 :, 2]
    assert np.allclose(held, held[0]), "the world holds the lost agent's drone"
    # The others kept clear of it: nobody came within the drones' contact distance.
    others = pos[lost + 1 :, [0, 1, 3, 4]]
    gaps = np.linalg.norm(others - held[:, None, :], axis=-1)
    assert gaps.min() > 2 * 0.07
    assert rec["reason"] == "60 steps"


def test_agent_cli_refuses_bad_input_clearly(bus):
    def run(*args, timeout=30):
        return subprocess.run(
            [sys.executable, "-m", "agent.node", *args, *bus.bus_args()],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=child_env(),
        )

    out = run("--id", "cf9", "--scenario", "swap-gap")
    assert (
        out.returncode == 2
        and "agent 'cf9' is not in scenario 'swap-gap' (agents: cf1, cf2)" in out.stderr
    )
    out = run("--id", "cf1", "--scenario", "swap-gap", "--prior", "levy")
    assert out.returncode == 2 and "--prior: prior spec 'levy': unknown kind" in out.stderr
    out = run("--id", "cf/1", "--scenario", "swap-gap")
    assert out.returncode == 2 and "agent id 'cf/1' is invalid" in out.stderr
    t0 = time.monotonic()
    out = run("--id", "cf1", "--scenario", "swap-gap", "--map-timeout-s", "1")
    assert (
        out.returncode == 2
        and "no world map on ibr/world/map" in out.stderr
        and "sim-world" in out.stderr
    )
    assert time.monotonic() - t0 < 10
    assert "Traceback" not in out.stderr


def test_ctrl_c_stops_a_distributed_launch_and_its_processes():
    ep = free_endpoint()
    cmd = console("coordinator", "coordinator.cli")
    proc = subprocess.Popen(
        [*cmd, "launch", "env1-team", "--listen", ep],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(),
    )
    time.sleep(6)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=15)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    left = subprocess.run(["pgrep", "-f", ep.split(":")[-1]], capture_output=True, text=True)
    assert left.stdout.strip() == "", f"processes left behind: {left.stdout}"


def test_a_busy_bus_port_gets_a_clear_error(bus):
    out = coordinator("launch", "env1", "--listen", bus.endpoint, timeout=60)
    assert out.returncode == 2
    assert "cannot open the Zenoh session" in out.stderr and "pass --listen" in out.stderr
    assert "Traceback" not in out.stderr


def test_a_plan_with_another_agents_id_on_my_key_is_refused(bus):
    # The key names the sender: a plan claiming to be cf2's on cf1's key is a bad message.
    bus.world("swap-gap", "--steps", "400", "--start-timeout-s", "1")  # cf1 never comes
    bus.agent("cf2", "swap-gap")
    bus.wait_status(lambda s: "cf2" in s and s["cf2"].plan_seq > 2)
    spoof = valid_plan(agent_id="cf2")
    for _ in range(10):
        bus.router.put(keys.plan("cf1"), encode(spoof))
    snap = bus.wait_status(lambda s: s["cf2"].bad_messages.get("wrong-sender", 0) >= 5)
    assert snap["cf2"].plan_seq > 2
    assert msgspec.msgpack.decode(encode(spoof))["agent_id"] == "cf2"
