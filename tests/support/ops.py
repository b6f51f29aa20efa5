"""Running the coordinator's operator commands against a live run, as a person would."""

import json
import subprocess
import time

from tests.support.bus import child_env
from tests.support.clis import console


def coord(bus, *args, timeout=30):
    cmd = console("coordinator", "coordinator.cli")
    connect = ["--connect", bus.endpoint] if bus is not None else []
    return subprocess.run(
        [*cmd, *args, *connect],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
        env=child_env(),
    )


def plans_prior_ids(bus, agent, n=5, timeout=5.0):
    from bus_schemas import keys
    from bus_schemas.messages import Plan, decode

    got = []
    sub = bus.router.declare_subscriber(
        keys.plans_of(agent),
        lambda s: got.append(decode(s.payload.to_bytes(), Plan, key="k").prior_id),
    )
    t_end = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < t_end:
        time.sleep(0.02)
    sub.undeclare()
    return got


def status_json(bus):
    out = coord(bus, "status", "--json")
    assert out.returncode == 0, out.stderr
    return {a["id"]: a for a in json.loads(out.stdout)["agents"]}, json.loads(out.stdout)["world"]
