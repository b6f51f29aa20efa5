"""The bridge against cflib's real classes, autospec'd: every call is the real API."""

import logging
import threading
import time

import numpy as np
import pytest

from deploy.bridge import Bridge
from deploy.fleet import parse_fleet
from deploy.link import LinkError, connect_fleet
from deploy.safety import Action
from tests.support.crazyflies import factory

BOUNDS = (0, 0, 0, 8, 6, 3)


def fleet(n=2, **safety):
    robots = {
        f"cf{i}": {
            "uri": f"radio://0/80/2M/E7E7E7E70{i}",
            "initial_position": [1.0 * i, 1, 0],
            "type": "t",
        }
        for i in range(1, n + 1)
    }
    return parse_fleet(
        {
            "types": {"t": {"firmware_params": {"kalman": {"pNAcc_xy": 0.5}}}},
            "robots": robots,
            "safety": safety,
        },
        "test",
    )


def sent(b):
    """Wait until each radio's sender sent what the bridge gave it: the link calls go out
    from the radio's thread (deploy.radio_sender), not from the caller's."""
    assert b.radios.flush(2.0)


def flying_bridge(n=2, **safety):
    make, made = factory()
    f = fleet(n, **safety)
    links, _ = connect_fleet(f, make, allow_partial=False)
    # No pre-flight: these stand-ins answer no parameter read (tests/deploy/test_preflight.py
    # flies it against simulated Crazyflies); the parameters are only written.
    b = Bridge(f, links, BOUNDS, preflight=None)
    for i, name in enumerate(sorted(links)):  # cf1 at x = 1, cf2 at x = 2, as the tests feed
        b.on_pose(name, np.array([1.0 + i, 1.0, 0.5]), 0.0)
    b.takeoff(0.0)
    return b, made


def test_takeoff_params_and_landing_use_the_real_api():
    b, made = flying_bridge()
    cf, _ = made["cf1"]
    cf.param.set_value.assert_called_with("kalman.pNAcc_xy", "0.5")
    cf.supervisor.send_arming_request.assert_called_with(True)
    cf.high_level_commander.takeoff.assert_called_once_with(0.5, 2.0, yaw=0.0)
    cf.commander.send_notify_setpoint_stop.assert_called_once_with()  # hands over to the HLC
    b.land_all(1.0)
    sent(b)
    assert cf.commander.send_notify_setpoint_stop.call_count == 2  # and back, to land
    cf.high_level_commander.land.assert_called_once_with(0.0, 3.0, yaw=0.0)


def test_setpoints_follow_the_plan_interpolated():
    b, made = flying_bridge(1)
    now = 2.5  # take-off done
    b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), now)
    positions = np.array([[1.0 + 0.2 * k, 1.0, 0.5] for k in range(1, 21)])
    b.on_plan("cf1", positions, 0.2, now)
    b.step(now)  # the take-off phase ends
    b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), now + 0.1)
    assert b.step(now + 0.1)["cf1"] == (Action.FLY, "ok")
    sent(b)
    x, y, z, yaw = made["cf1"][0].commander.send_position_setpoint.call_args.args
    # 0.1 s after the plan, plus the setpoint's lead, along a plan at 1 m/s:
    assert x == pytest.approx(1.0 + 0.1 + b.safety.setpoint_lead_s) and (y, z, yaw) == (1, 0.5, 0)
    # The keep-alives come from their own thread (deploy.keepalive), not from the step.
    watchdog = made["cf1"][0].supervisor.send_emergency_stop_watchdog
    t_end = time.monotonic() + 5.0
    while not watchdog.called and time.monotonic() < t_end:
        time.sleep(0.01)
    watchdog.assert_called()


def test_streaming_runs_at_the_configured_rate():
    b, made = flying_bridge(2, setpoint_rate_hz=30.0, takeoff_duration_s=0.01, land_duration_s=0.3)
    stop, fed = threading.Event(), threading.Event()

    def feed():
        while not stop.is_set():
            now = time.monotonic()
            for i, name in enumerate(("cf1", "cf2")):
                b.on_pose(name, np.array([1.0 + i, 1.0, 0.5]), now)
                b.on_plan(name, np.tile([1.0 + i, 1.0, 0.5], (20, 1)), 0.2, now)
            fed.set()
            time.sleep(0.02)

    threading.Thread(target=feed, daemon=True).start()
    # The drones have poses before the bridge starts: without one it would (rightly) not fly.
    assert fed.wait(5.0)
    threading.Timer(1.0, stop.set).start()
    b.run(stop)  # streams until stop, then lands both and steps on until they are down
    streamed = 1.0  # seconds until stop
    for name in ("cf1", "cf2"):
        rate = made[name][0].commander.send_position_setpoint.call_count / streamed
        assert rate >= 20, rate
        assert b.summary()[name]["setpoint_rate_hz"] >= 20
        made[name][0].high_level_commander.land.assert_called_once()  # landed on stop
        assert b.summary()[name]["landed"] and b.summary()[name]["took_off"]


def test_hover_on_a_stale_plan_land_on_lost_tracking_and_estop_on_command():
    b, made = flying_bridge(2, takeoff_duration_s=0.01)
    for name in ("cf1", "cf2"):
        b.on_plan(name, np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, 1.0)
        b.on_pose(name, np.array([1.0, 1.0, 0.5]), 1.6)
    d = b.step(1.6)  # plan 0.6 s old: hover
    assert d["cf1"][0] == Action.HOVER and "plan stale" in d["cf1"][1]
    sent(b)
    made["cf1"][0].commander.send_position_setpoint.assert_called_with(1.0, 1.0, 0.5, 0.0)
    b.on_pose("cf2", np.array([1.0, 1.0, 0.5]), 1.6)
    d = b.step(2.0)  # no pose for 0.4 s: land
    assert d["cf1"][0] == Action.LAND and "lost tracking" in d["cf1"][1]
    sent(b)
    made["cf1"][0].high_level_commander.land.assert_called_once()
    b2, made2 = flying_bridge(2, takeoff_duration_s=0.01)
    b2.on_estop("cf1")  # one drone: its motors off at once, the other flies on
    made2["cf1"][0].supervisor.send_emergency_stop.assert_called_once_with()
    made2["cf2"][0].supervisor.send_emergency_stop.assert_not_called()
    b2.on_estop()  # all
    made2["cf2"][0].supervisor.send_emergency_stop.assert_called_once_with()
    made2["cf1"][0].supervisor.send_emergency_stop.assert_called_once_with()  # not again


def test_a_lost_agent_makes_its_drone_hover_then_land():
    b, _made = flying_bridge(1, takeoff_duration_s=0.01)
    b.on_plan("cf1", np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, 1.0)
    b.on_alive("cf1", False, 1.0)
    for t in (1.0, 1.5):
        b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), t)
        b.on_plan("cf1", np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, t)
    assert b.step(1.5)["cf1"] == (Action.HOVER, "agent lost")
    b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), 3.5)
    b.on_plan("cf1", np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, 3.5)
    assert b.step(3.5)["cf1"] == (Action.LAND, "agent lost")


def test_a_drone_that_fails_to_connect_aborts_or_is_left_behind():
    make, made = factory(fail=("cf2",))
    with pytest.raises(
        LinkError, match=r"could not connect cf2: cf2 .*Cannot find a Crazyradio Dongle"
    ):
        connect_fleet(fleet(3), make, allow_partial=False)
    for name in ("cf1", "cf3"):  # rolled back: every opened link closed
        made[name][1].assert_called_once_with()
    make, made = factory(fail=("cf2",))
    links, failures = connect_fleet(fleet(3), make, allow_partial=True)
    assert set(links) == {"cf1", "cf3"} and set(failures) == {"cf2"}
    assert not made["cf1"][1].called


def test_telemetry_from_cflib_logging_feeds_status_and_safety():
    b, made = flying_bridge(1, takeoff_duration_s=0.01)
    cf = made["cf1"][0]
    (conf,), _ = cf.log.add_config.call_args
    assert {v.name for v in conf.variables} == {"pm.vbat", "radio.rssi", "supervisor.info"}
    conf.data_received_cb.call(
        1234, {"pm.vbat": 3.95, "radio.rssi": 40, "supervisor.info": 6}, conf
    )
    st = b.status()[0]
    assert (st["battery_v"], st["link_rssi"], st["supervisor"]) == (3.95, 40.0, 6)
    b.on_plan("cf1", np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, 1.0)
    b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), 1.0)
    conf.data_received_cb.call(1235, {"pm.vbat": 3.5}, conf)  # below the type's 3.7 V
    assert b.step(1.0)["cf1"] == (Action.LAND, "battery 3.50 V below critical")
    assert b.status()[0]["action"] == "land"


def test_a_forged_jump_is_ignored_and_never_reaches_the_drone_or_the_geofence():
    b, made = flying_bridge(1, takeoff_duration_s=0.01)
    cf = made["cf1"][0]
    t = 1.0
    for k in range(100):  # 1 s of motion capture at 100 Hz, a forged jump every 4th frame
        t = 1.0 + 0.01 * k
        b.on_pose("cf1", np.array([1.0 + 0.005 * k, 1.0, 0.5]), t)
        if k % 4 == 0:
            assert not b.on_pose("cf1", np.array([9.99, 0.5, 0.5]), t + 0.001)
        b.on_plan("cf1", np.tile([1.5, 1.0, 0.5], (20, 1)), 0.2, t)
        assert b.step(t)["cf1"][0] == Action.FLY
    sent(b)
    extpos = [c.args for c in cf.extpos.send_extpos.call_args_list]
    assert extpos and all(x < 2.0 for x, _, _ in extpos), "no extpos carries the jump"
    assert b.status()[0]["rejected_poses"] == 25
    cf.supervisor.send_emergency_stop.assert_not_called()


def test_poses_that_stay_implausible_land_the_drone_as_lost_tracking():
    b, made = flying_bridge(1, takeoff_duration_s=0.01)
    b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), 1.0)
    b.on_plan("cf1", np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, 1.0)
    b.step(1.0)
    for k in range(1, 50):  # half a second of a swapped marker, 3 m away
        t = 1.0 + 0.01 * k
        b.on_pose("cf1", np.array([4.0, 1.0, 0.5]), t)
        b.on_plan("cf1", np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, t)
    assert b.step(1.49)["cf1"] == (Action.LAND, "lost tracking")
    sent(b)
    made["cf1"][0].high_level_commander.land.assert_called_once()
    made["cf1"][0].supervisor.send_emergency_stop.assert_not_called()


def test_a_plausible_drift_past_the_geofence_still_stops_the_motors():
    b, made = flying_bridge(1, takeoff_duration_s=0.01)
    for k in range(400):  # 2 m/s along +x from 1 m: past the 8 m bound + 0.3 m margin at 8.3
        t = 0.01 * k
        b.on_pose("cf1", np.array([1.0 + 0.02 * k, 1.0, 0.5]), t)
        b.on_plan("cf1", np.tile([1.0 + 0.02 * k, 1.0, 0.5], (20, 1)), 0.2, t)
        d = b.step(t)
        if "cf1" in d and d["cf1"][0] == Action.ESTOP:
            break
    assert d["cf1"][0] == Action.ESTOP and "geofence" in d["cf1"][1]
    assert 8.3 < b.drones["cf1"].position[0] < 8.36
    sent(b)
    made["cf1"][0].supervisor.send_emergency_stop.assert_called_once_with()


def test_no_extpos_goes_until_cflib_has_read_the_parameter_values():
    """cflib reads every parameter's value once after connecting; poses streamed meanwhile take
    the link's slots from those reads (ten drones on one radio never finished them)."""
    make, made = factory()
    f = fleet(1)
    links, _ = connect_fleet(f, make, allow_partial=False)
    cf, _ = made["cf1"]
    cf.param.is_updated = False  # still reading
    b = Bridge(f, links, BOUNDS, preflight=None)
    b.radios.start()
    assert b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), 0.0)  # taken: the bridge knows it
    sent(b)
    cf.extpos.send_extpos.assert_not_called()
    cf.param.is_updated = True
    b.on_pose("cf1", np.array([1.0, 1.0, 0.5]), 0.01)
    deadline = time.monotonic() + 2.0
    while not cf.extpos.send_extpos.called and time.monotonic() < deadline:
        time.sleep(0.01)
    cf.extpos.send_extpos.assert_called_with(1.0, 1.0, 0.5)
    b.radios.stop()


def test_a_parameter_write_waits_for_the_values_read_and_names_the_drone_when_they_never_are(
    monkeypatch,
):
    import deploy.link

    monkeypatch.setattr(deploy.link, "PARAMS_READ_S", 0.2)
    make, made = factory()
    links, _ = connect_fleet(fleet(1), make, allow_partial=False)
    made["cf1"][0].param.is_updated = False
    t0 = time.monotonic()
    with pytest.raises(LinkError, match="cf1: its parameter values are not read yet"):
        links["cf1"].write_param("kalman.pNAcc_xy", 0.5, timeout_s=0.1)
    assert time.monotonic() - t0 < 1.0  # bounded by us, not by cflib's own 60 s
    made["cf1"][0].param.set_value.assert_not_called()


@pytest.mark.parametrize(
    ("reason", "level"),
    [("all drones at their goals", logging.INFO), ("interrupted", logging.WARNING)],
)
def test_a_landing_at_the_worlds_normal_end_is_no_warning(caplog, reason, level):
    b, _ = flying_bridge(2, takeoff_duration_s=0.01)
    for name in ("cf1", "cf2"):
        b.on_plan(name, np.tile([1.0, 1.0, 0.5], (20, 1)), 0.2, 1.0)
        b.on_pose(name, np.array([1.0, 1.0, 0.5]), 1.1)
    with caplog.at_level(logging.INFO, logger="deploy"):
        b.on_world_done(reason)
        d = b.step(1.1)
    assert d["cf1"][0] == Action.LAND
    landing = [r for r in caplog.records if "landing: the world ended" in r.getMessage()]
    assert landing and {r.name for r in landing} == {"deploy"}
    assert {r.levelno for r in landing} == {level}
