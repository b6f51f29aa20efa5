"""The deploy layer on a live bus: the bridge flying autospec'd Crazyflies from real agents'
plans."""

import json
import subprocess
import threading
import time

import numpy as np

from deploy.cli import fly
from deploy.fleet import parse_fleet
from runtime.session import BusConfig
from tests.support.bus import child_env
from tests.support.clis import console
from tests.support.crazyflies import factory


def test_the_bridge_flies_from_the_agents_plans_and_obeys_estop(bus):
    # A simulating world publishes its drones' positions between ticks too, at 100 Hz.
    # The team stays up (no end at the goals): the test asks the bridge mid-flight.
    bus.world("swap-gap", "--steps", "100000", "--state-rate-hz", "100", "--no-stop-at-goal")
    bus.agent("cf1", "swap-gap", "--max-rate-hz", "20")
    bus.agent("cf2", "swap-gap", "--max-rate-hz", "20")
    bus.wait_status(
        lambda s: {"cf1", "cf2"} <= set(s) and all(st.plan_seq > 3 for st in s.values())
    )
    fleet = parse_fleet(
        {
            "types": {"t": {}},
            "safety": {"takeoff_duration_s": 0.5},
            "robots": {
                a: {
                    "uri": f"radio://0/80/2M/E7E7E7E70{i}",
                    "initial_position": [0, 0, 0],
                    "type": "t",
                }
                for i, a in enumerate(("cf1", "cf2"), start=1)
            },
        },
        "test",
    )
    make, made = factory()
    stop = threading.Event()
    t = threading.Thread(  # no pre-flight: these stand-ins answer no parameter read
        target=fly,
        args=(fleet, BusConfig(connect=(bus.endpoint,)), False, stop, make),
        kwargs={"preflight": None},
        daemon=True,
    )
    t.start()
    time.sleep(3.0)
    for a in ("cf1", "cf2"):
        cf = made[a][0]
        cf.high_level_commander.takeoff.assert_called_once()
        assert cf.commander.send_position_setpoint.call_count > 30  # streaming after take-off
        assert cf.extpos.send_extpos.call_count > 5  # poses forwarded
        x, y, z = cf.extpos.send_extpos.call_args.args
        assert 0 < x < 8 and 0 < y < 6 and 0 < z < 3
    (conf,), _ = made["cf1"][
        0
    ].log.add_config.call_args  # cflib logging, as the radio would fill it
    conf.data_received_cb.call(1, {"pm.vbat": 3.93, "radio.rssi": 35, "supervisor.info": 6}, conf)
    cmd = console("coordinator", "coordinator.cli")
    time.sleep(0.7)  # one deploy status period
    st = subprocess.run(
        [*cmd, "status", "--json", "--connect", bus.endpoint],
        capture_output=True,
        text=True,
        timeout=30,
        env=child_env(),
    )
    rows = {r["id"]: r for r in json.loads(st.stdout)["agents"]}
    assert rows["cf1"]["flight"]["phase"] == "flying", rows["cf1"]["flight"]
    assert rows["cf1"]["flight"]["battery_v"] == 3.93
    assert rows["cf1"]["flight"]["link_rssi"] == 35.0 and rows["cf1"]["flight"]["supervisor"] == 6
    assert rows["cf2"]["flight"]["action"] == "fly"
    out = subprocess.run(
        [*cmd, "estop", "--all", "--connect", bus.endpoint],
        capture_output=True,
        text=True,
        timeout=30,
        env=child_env(),
    )
    assert out.returncode == 0 and "deploy: ok: motors off: cf1, cf2" in out.stdout, (
        out.stdout + out.stderr
    )
    time.sleep(0.3)
    for a in ("cf1", "cf2"):
        made[a][0].supervisor.send_emergency_stop.assert_called_once_with()
    stop.set()
    t.join(timeout=10)
    assert not t.is_alive()
    assert np.isfinite(made["cf1"][0].commander.send_position_setpoint.call_args.args).all()
