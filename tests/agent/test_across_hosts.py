"""Agents on separate hosts: each in a network namespace this test makes, joined to the bus
through a router over veth links. Skips, saying why, where namespaces cannot be made."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from bus_schemas.session import BusConfig, open_session
from tests.support.bus import child_env, free_endpoint


def sh(*cmd):
    return subprocess.run(list(cmd), capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    if shutil.which("ip") is None:
        pytest.skip("iproute2's `ip` is not installed")
    tag = f"{os.getpid() % 10000}"
    hosts = []
    probe = sh("ip", "netns", "add", f"ibr-probe-{tag}")
    if probe.returncode != 0:
        pytest.skip(f"cannot create network namespaces here: {probe.stderr.strip()}")
    sh("ip", "netns", "del", f"ibr-probe-{tag}")
    try:
        for i, name in enumerate(("a", "b"), start=1):
            ns, root_if, ns_if = f"ibr-{name}-{tag}", f"ibr{name}{tag}r", f"ibr{name}{tag}n"
            subnet = f"10.199.{i}"
            for cmd in (
                ["ip", "netns", "add", ns],
                ["ip", "link", "add", root_if, "type", "veth", "peer", "name", ns_if],
                ["ip", "link", "set", ns_if, "netns", ns],
                ["ip", "addr", "add", f"{subnet}.1/24", "dev", root_if],
                ["ip", "link", "set", root_if, "up"],
                ["ip", "netns", "exec", ns, "ip", "addr", "add", f"{subnet}.2/24", "dev", ns_if],
                ["ip", "netns", "exec", ns, "ip", "link", "set", ns_if, "up"],
                ["ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"],
            ):
                r = sh(*cmd)
                if r.returncode != 0:
                    pytest.skip(
                        f"cannot set up the test hosts ({' '.join(cmd)}): {r.stderr.strip()}"
                    )
            hosts.append((ns, f"{subnet}.1", root_if))
        yield hosts
    finally:
        for ns, _, root_if in hosts:
            sh("ip", "link", "del", root_if)
            sh("ip", "netns", "del", ns)


def test_agents_in_separate_network_namespaces_fly_through_a_router(two_hosts, tmp_path):
    port = free_endpoint().rsplit(":", 1)[1]
    listen = [f"tcp/{ip}:{port}" for _, ip, _ in two_hosts] + [f"tcp/127.0.0.1:{port}"]
    record = tmp_path / "run.json"
    procs = []
    with open_session(BusConfig(mode="router", connect=(), listen=tuple(listen))):
        try:
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "sim_world.process",
                        "--scenario",
                        "swap-gap",
                        "--record",
                        str(record),
                        "--connect",
                        f"tcp/127.0.0.1:{port}",
                    ],
                    env=child_env(),
                    stdout=subprocess.DEVNULL,
                    stderr=open(tmp_path / "world.log", "w"),
                )
            )
            for (ns, ip, _), agent in zip(two_hosts, ("cf1", "cf2"), strict=True):
                procs.append(
                    subprocess.Popen(
                        [
                            "ip",
                            "netns",
                            "exec",
                            ns,
                            sys.executable,
                            "-m",
                            "agent.node",
                            "--id",
                            agent,
                            "--scenario",
                            "swap-gap",
                            "--exit-when-done",
                            "--connect",
                            f"tcp/{ip}:{port}",
                        ],
                        env=child_env(),
                        stdout=subprocess.DEVNULL,
                        stderr=open(tmp_path / f"{agent}.log", "w"),
                    )
                )
            assert procs[0].wait(timeout=120) == 0, (tmp_path / "world.log").read_text()
        finally:
            for p in procs:
                if p.poll() is None:
                    p.terminate()
                    p.wait(timeout=10)
    rec = json.loads(record.read_text())
    assert rec["reason"] == "all drones at their goals", rec["reason"]
    assert rec["lost_at_step"] == {}
