"""A secured team on loopback, run as people run it: keys made by `coordinator keys init`, the
router `coordinator bus --keys`, every process with its own certificate."""

import json
import subprocess
import sys
import time

from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console, stop_all


def coordinator(*args, timeout=60):
    return subprocess.run(
        [*console("coordinator", "coordinator.cli"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
        env=child_env(),
    )


def test_launch_secure_flies_as_the_plain_launch_does():
    # Lockstep: the free clock's ticks do not wait for plans, so on a loaded machine a team can
    # run out of steps; lockstep flies the same distributed team over the same TLS bus.
    out = coordinator("launch", "swap-gap", "--secure", "--lockstep", "--seed", "3", "--json",
                      "--listen", free_endpoint(), timeout=240)  # fmt: skip
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["secured"] and s["success"] and s["collisions_total"] == 0, s["end_reason"]
    assert s["agent_errors"] == {}


def test_only_the_coordinators_certificate_commands_the_team(tmp_path):
    keys = tmp_path / "keys"
    out = coordinator("keys", "init", str(keys), "--agents", "cf1,cf2")
    assert out.returncode == 0, out.stderr
    assert (keys / "cf1.key").stat().st_mode & 0o077 == 0
    ep = free_endpoint()
    tls = ep.replace("tcp/", "tls/")
    procs, logs = [], {}

    def start(name, *cmd):
        logs[name] = open(tmp_path / f"{name}.log", "w")
        p = subprocess.Popen([sys.executable, "-m", *cmd], stdout=logs[name],
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=child_env())  # fmt: skip
        procs.append(p)
        return p

    try:
        start("bus", "coordinator.cli", "bus", "--listen", ep, "--keys", str(keys))
        time.sleep(1.5)
        sec = ["--connect", tls, "--keys", str(keys)]
        start("world", "sim_world.process", "--scenario", "swap-gap", "--steps", "100000",
              "--no-stop-at-goal", *sec)  # fmt: skip
        for a in ("cf1", "cf2"):
            start(a, "agent.cli", "--id", a, "--max-rate-hz", "10", *sec)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            st = coordinator("status", "--json", *sec)
            snap = json.loads(st.stdout) if st.returncode == 0 else {}
            rows = {r["id"]: r for r in snap.get("agents", [])}
            if all(rows.get(a, {}).get("state") == "planning" for a in ("cf1", "cf2")):
                break
            time.sleep(1.0)
        else:
            raise AssertionError(st.stdout + st.stderr)
        assert snap["bus"] == {"secured": True, "identity": "coordinator", "endpoints": [tls]}
        # cf2's certificate cannot stop the team: the router's ACL drops its query.
        out = coordinator("estop", "--all", *sec, "--identity", "cf2", "--timeout-s", "2")
        assert out.returncode == 1 and "no answer" in out.stderr, out.stdout + out.stderr
        time.sleep(1.0)
        rows = {
            r["id"]: r for r in json.loads(coordinator("status", "--json", *sec).stdout)["agents"]
        }
        assert rows["cf1"]["state"] == "planning" and rows["cf2"]["state"] == "planning"
        # Nor can a client without a certificate reach the router at all.
        out = coordinator("status", "--connect", tls)
        assert out.returncode == 1, out.stdout
        out = coordinator("status", "--connect", ep)
        assert out.returncode == 1, out.stdout
        # The coordinator's can (a generous wait: a loaded machine's world answers late).
        out = coordinator("estop", "--all", *sec, "--timeout-s", "10")
        assert out.returncode == 0 and "cf1: ok" in out.stdout and "world: ok" in out.stdout
    finally:
        stop_all(procs)


def test_a_secured_launch_says_how_to_reach_it_and_its_estop_command_works():
    """`launch --secure` prints its key folder and the exact status and e-stop commands; run
    from another terminal (a process of their own), they reach the TLS-only bus."""
    ep = free_endpoint()
    launch = subprocess.Popen(
        [*console("coordinator", "coordinator.cli"), "launch", "swap-gap", "--secure",
         "--no-stop-at-goal", "--steps", "5000", "--json", "--listen", ep],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env(),
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        said = []
        while not any(line.strip().startswith("coordinator estop") for line in said):
            line = launch.stderr.readline()
            assert line, f"launch ended without saying how to reach it: {''.join(said)}"
            said.append(line)
        text = "".join(said)
        tls = "tls/" + ep.split("/", 1)[1]
        assert f"secured bus on {tls}" in text and "removed when the run ends" in text
        status_cmd = next(ln.split()[1:] for ln in said if ln.strip().startswith("coordinator status"))
        estop_cmd = next(ln.split()[1:] for ln in said if ln.strip().startswith("coordinator estop"))
        plain = coordinator("status", "--connect", ep)
        assert plain.returncode == 1 and "A secured run listens for TLS only" in plain.stderr
        deadline = time.monotonic() + 120
        while True:  # the printed command, as the operator pastes it, until the team plans
            st = coordinator(*status_cmd, "--json")
            if st.returncode == 0:
                snap = json.loads(st.stdout)
                if snap["agents"] and all(a["state"] == "planning" for a in snap["agents"]):
                    break
            assert time.monotonic() < deadline, st.stderr
            time.sleep(0.5)
        assert snap["bus"]["secured"] and snap["bus"]["identity"] == "coordinator"
        stop = coordinator(*estop_cmd)
        assert stop.returncode == 0, stop.stderr
        out, _ = launch.communicate(timeout=120)
        summary = json.loads(out)
        assert summary["secured"] and "stop" in summary["end_reason"], summary["end_reason"]
    finally:
        stop_all([launch])
