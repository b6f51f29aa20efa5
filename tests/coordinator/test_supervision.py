"""A run that loses a part ends cleanly: no orphans, no silent deaths, and a router that comes
back brings everyone back."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from bus_schemas import keys
from bus_schemas.messages import WorldState, decode
from coordinator.cli import LaunchConfig, agent_nice
from coordinator.launch import _Team
from coordinator.sitl import AGENT_NICE_SITL
from runtime.session import BusConfig, open_session
from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console, stop_all


def processes_of(port: str) -> list[str]:
    """Command lines of the processes that name ``port`` (every child of a run does)."""
    out = subprocess.run(["pgrep", "-af", f"127.0.0.1:{port}"], capture_output=True, text=True)
    return [ln for ln in out.stdout.splitlines() if "pgrep" not in ln]


def wait_for_tick(ep: str, tick: int, timeout_s: float = 120.0) -> None:
    """Until the world on ``ep`` has published a state past ``tick`` (its clock runs): a
    loaded machine takes its time to warm a team up, and a sleep would guess."""
    ticks = [0]

    def on_state(sample) -> None:
        ticks.append(decode(sample.payload.to_bytes(), WorldState).tick)

    with open_session(BusConfig(connect=(ep,)), wait_s=30) as session:
        sub = session.declare_subscriber(keys.WORLD_STATE, on_state)
        ok = wait_for(lambda: max(ticks) > tick, timeout_s)
        sub.undeclare()
    assert ok, f"the world's clock did not pass tick {tick} within {timeout_s:g} s"


def wait_for(pred, timeout: float, step: float = 0.1):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        got = pred()
        if got:
            return got
        time.sleep(step)
    return pred()


def test_kill_9_of_the_launcher_leaves_no_process_of_its_run():
    ep = free_endpoint()
    port = ep.rsplit(":", 1)[1]
    launcher = subprocess.Popen(
        [*console("coordinator", "coordinator.cli"), "launch", "env1-team", "--listen", ep],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=child_env(),
    )
    assert wait_for(lambda: len(processes_of(port)) >= 6, 30), processes_of(port)
    time.sleep(2.0)  # planning
    launcher.kill()
    launcher.wait()
    assert wait_for(lambda: not processes_of(port), 5.0), processes_of(port)


def test_kill_9_of_the_world_ends_the_launch_with_a_summary_and_its_own_exit_code():
    ep = free_endpoint()
    port = ep.rsplit(":", 1)[1]
    launcher = subprocess.Popen(
        [*console("coordinator", "coordinator.cli"), "launch", "passage", "--json", "--listen", ep],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(),
    )

    pid = wait_for(lambda: pid_of(port, "sim_world.process"), 30)
    assert pid, processes_of(port)
    wait_for_tick(ep, 10)  # some ticks flown
    os.kill(pid, signal.SIGKILL)
    out, err = launcher.communicate(timeout=60)
    assert launcher.returncode == 3, err
    s = json.loads(out)
    assert s["part_lost"] == "world" and s["end_reason"].startswith("world lost at tick "), s
    tick = int(s["end_reason"].split("tick ")[1].split()[0])
    assert tick > 5 and s["steps"] >= tick - 1
    assert all(len(a["positions"]) == s["steps"] + 1 for a in s["agents"])
    assert wait_for(lambda: not processes_of(port), 5.0), processes_of(port)


def pid_of(port: str, marker: str) -> int | None:
    for ln in processes_of(port):
        if marker in ln:
            return int(ln.split()[0])
    return None


@pytest.mark.parametrize(
    ("marker", "part"),
    [("sim_world.process", "world"), ("--id cf2 ", "cf2")],
    ids=["world", "agent"],
)
def test_a_part_killed_during_the_warm_up_ends_the_launch_with_3_and_a_summary(marker, part):
    """Before the clock starts (the agents are still importing and compiling): the launch
    still ends with the code of a lost part and a summary naming it, nothing flown."""
    ep = free_endpoint()
    port = ep.rsplit(":", 1)[1]
    launcher = subprocess.Popen(
        [*console("coordinator", "coordinator.cli"), "launch", "passage", "--json", "--listen", ep],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(),
    )
    try:
        pid = wait_for(lambda: pid_of(port, marker), 30, step=0.02)
        assert pid, processes_of(port)
        os.kill(pid, signal.SIGKILL)
        out, err = launcher.communicate(timeout=90)
    finally:
        stop_all([launcher])
    assert launcher.returncode == 3, err
    s = json.loads(out)
    assert s["part_lost"] == part, s
    assert s["end_reason"] == f"{part} lost during the warm-up (exit code -9)", s["end_reason"]
    assert s["steps"] == 0 and all(len(a["positions"]) == 1 for a in s["agents"]), s
    assert not any(a["reached_goal"] for a in s["agents"])
    assert wait_for(lambda: not processes_of(port), 10.0), processes_of(port)


def test_a_run_by_hand_survives_its_router_killed_and_restarted(tmp_path):
    ep = free_endpoint()
    logs = {}

    def start(name, *cmd):
        logs[name] = open(tmp_path / f"{name}.log", "w")
        return subprocess.Popen(
            [sys.executable, "-m", *cmd],
            stdout=logs[name],
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=child_env(),
        )

    def bus():
        return start("bus", "coordinator.cli", "bus", "--listen", ep)

    router = bus()
    bus_args = ["--connect", ep]
    record = tmp_path / "run.json"
    procs = [router]
    try:
        time.sleep(1.0)
        world = start(
            "world", "sim_world.process", "--scenario", "swap-gap", "--record", str(record),
            "--steps", "500", *bus_args,
        )  # fmt: skip
        agents = [
            start(a, "agent.cli", "--id", a, "--exit-when-done", *bus_args) for a in ("cf1", "cf2")
        ]
        procs += [world, *agents]
        wait_for_tick(ep, 5)  # flying
        router.kill()
        router.wait()
        time.sleep(2.0)
        router = bus()
        procs.append(router)
        assert world.wait(timeout=90) == 0, (tmp_path / "world.log").read_text()[-2000:]
        rec = json.loads(record.read_text())
        assert rec["reason"] == "all drones at their goals", rec["reason"]
        # The agents were gone while the router was, and came back.
        assert set(rec["lost_at_step"]) == {"cf1", "cf2"}
        for a, p in zip(("cf1", "cf2"), agents, strict=True):
            assert p.wait(timeout=20) == 0
            assert "no router for" in (tmp_path / f"{a}.log").read_text()  # said so, by hand
    finally:
        stop_all(procs)


def test_ctrl_c_of_a_sitl_launch_lands_the_drones_before_the_vehicles_stop(tmp_path):
    """Ctrl-C reaches the launcher alone (its children have their own process group): the
    world ends its episode, the bridge lands every drone, the vehicles stop last, and the
    summary of what was flown is printed with the interrupted code."""
    ep = free_endpoint()
    run_dir = tmp_path / "run"
    flags = ["--sitl", "--json", "--no-stop-at-goal", "--listen", ep, "--run-dir", str(run_dir)]
    launcher = subprocess.Popen(
        [*console("coordinator", "coordinator.cli"), "launch", "swap-gap", *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(),
        process_group=0,  # a terminal of its own: its Ctrl-C goes to this group only
    )
    try:
        events = run_dir / "crazyflies.jsonl"

        def airborne():  # both drones on streamed setpoints, well off the floor
            if not events.exists():
                return False
            rows = [json.loads(ln) for ln in events.read_text().splitlines() if ln]
            return len({r["id"] for r in rows if r["event"] == "motors-on"}) == 2

        assert wait_for(airborne, 180, step=0.2), "never took off"
        time.sleep(4.0)  # flying on plans
        os.killpg(os.getpgid(launcher.pid), signal.SIGINT)  # what a terminal's Ctrl-C does
        out, err = launcher.communicate(timeout=90)
    finally:
        stop_all([launcher])
    assert launcher.returncode == 130, err
    s = json.loads(out)
    assert s["end_reason"] == "interrupted" and not s["part_lost"], s["end_reason"]
    assert all(a["flight"]["took_off"] and a["flight"]["landed"] for a in s["agents"]), [
        a["flight"] for a in s["agents"]
    ]
    rows = [json.loads(ln) for ln in events.read_text().splitlines() if ln]
    offs = [r for r in rows if r["event"] == "motors-off"]
    assert offs and all(r["z"] < 0.1 for r in offs), offs  # no motors stopped in the air
    last = {r["id"]: r["event"] for r in rows if r["event"] in ("motors-on", "motors-off")}
    assert set(last.values()) == {"motors-off"}, last


def test_the_agents_of_a_sitl_run_start_at_a_lower_cpu_priority(tmp_path):
    """`launch --sitl`'s agents at niceness 10 (`AGENT_NICE_SITL`), every other part at 0: on
    a small machine the flight path goes first (coordinator/sitl.py has the measurement)."""
    assert agent_nice(LaunchConfig(scenario="swap-gap", sitl=True)) == AGENT_NICE_SITL == 10
    assert agent_nice(LaunchConfig(scenario="swap-gap")) == 0
    assert agent_nice(LaunchConfig(scenario="swap-gap", sitl=True, agent_nice=0)) == 0
    says = [sys.executable, "-c", "import os, sys; print('nice', os.nice(0), file=sys.stderr)"]
    team = _Team({"world": says, "cf1": says}, tmp_path, {"cf1": AGENT_NICE_SITL})
    try:
        for p in team.procs.values():
            assert p.wait(timeout=30) == 0
    finally:
        team.close()
    base = os.nice(0)
    assert (tmp_path / "world.log").read_text().split() == ["nice", str(base)]
    assert (tmp_path / "cf1.log").read_text().split() == ["nice", str(min(19, base + 10))]
