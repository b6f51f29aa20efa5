"""`deploy check`, run as a subprocess against cflib's real link drivers (no hardware here)."""

import socket
import subprocess
import time

from runtime.children import free_port
from tests.support.clis import console

FLEET = """
[types.cf21]
battery_warning_v = 3.8
battery_critical_v = 3.7
[robots.cf1]
uri = "radio://0/80/2M/E7E7E7E701"
initial_position = [1.5, 3.0, 0.0]
type = "cf21"
[robots.cf2]
uri = "udp://127.0.0.1:{port}"
initial_position = [6.5, 3.0, 0.0]
type = "cf21"
[robots.cf3]
uri = "radio://0/80/2M/E7E7E7E703"
initial_position = [6.5, 3.0, 0.0]
type = "cf21"
enabled = false
"""


def deploy(*args):
    cmd = console("deploy", "deploy.cli")
    return subprocess.run(
        [*cmd, *args], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL
    )


def test_check_reports_each_drone_within_its_timeout(tmp_path):
    port = free_port(socket.SOCK_DGRAM)
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(FLEET.format(port=port))
    t0 = time.monotonic()
    out = deploy("check", str(fleet), "--timeout-s", "1.5")
    assert time.monotonic() - t0 < 15
    assert out.returncode == 1
    lines = out.stdout.splitlines()
    assert "3 drones, 2 enabled" in lines[0]
    assert any(
        line.split()[:1] == ["cf1"]
        and "FAILED" in line
        and "Cannot find a Crazyradio Dongle" in line
        for line in lines
    )
    assert any(line.split()[:1] == ["cf2"] and "FAILED" in line for line in lines)
    assert any(line.split()[:1] == ["cf3"] and "disabled" in line for line in lines)
    assert "Traceback" not in out.stdout + out.stderr


def test_check_refuses_a_bad_fleet_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        FLEET.format(port=1).replace('type = "cf21"\n[robots.cf2]', 'type = "nope"\n[robots.cf2]')
    )
    out = deploy("check", str(bad))
    assert out.returncode == 2 and "robots.cf1.type: unknown type 'nope'" in out.stderr
