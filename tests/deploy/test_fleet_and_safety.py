import pytest

from deploy.fleet import FleetError, load_fleet
from deploy.safety import Action, DroneView, SafetyConfig, decide

FLEET = """
[all]
firmware_params = { stabilizer = { estimator = 2 }, kalman = { pNAcc_xy = 0.4 } }

[types.cf21]
battery_warning_v = 3.8
battery_critical_v = 3.7
firmware_params = { kalman = { pNAcc_xy = 0.5 } }

[robots.cf1]
uri = "radio://0/80/2M/E7E7E7E701"
initial_position = [1.5, 3.0, 0.0]
type = "cf21"
firmware_params = { kalman = { pNAcc_xy = 0.6 } }

[robots.cf2]
uri = "radio://0/80/2M/E7E7E7E702"
initial_position = [6.5, 3.0, 0.0]
type = "cf21"
enabled = false

[safety]
plan_stale_hover_s = 0.4
"""

YAML = """
fileversion: 3
robots:
  cf1:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E701
    initial_position: [0.0, 0.0, 0.0]
    type: cf21
robot_types:
  cf21:
    motion_capture: {enabled: true}
    battery: {voltage_warning: 3.8, voltage_critical: 3.7}
all:
  firmware_params:
    stabilizer: {estimator: 2}
"""


def write(tmp_path, text, name="fleet.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_fleet_loads_with_parameters_layered_all_type_robot(tmp_path):
    f = load_fleet(write(tmp_path, FLEET))
    cf1, cf2 = f.drones
    assert cf1.params == {"stabilizer.estimator": 2, "kalman.pNAcc_xy": 0.6}
    assert cf2.params["kalman.pNAcc_xy"] == 0.5 and not cf2.enabled
    assert [d.id for d in f.enabled] == ["cf1"]
    assert (cf1.battery_warning_v, cf1.battery_critical_v) == (3.8, 3.7)
    assert f.safety.plan_stale_hover_s == 0.4 and f.safety.plan_stale_land_s == 3.0


def test_crazyswarm2_yaml_is_read(tmp_path):
    f = load_fleet(write(tmp_path, YAML, "crazyflies.yaml"))
    assert f.drones[0].id == "cf1" and f.drones[0].battery_critical_v == 3.7
    assert f.drones[0].params == {"stabilizer.estimator": 2}


def test_crazyswarm2_keys_we_do_not_use_are_listed_and_our_toml_lists_none(tmp_path):
    f = load_fleet(write(tmp_path, YAML, "crazyflies.yaml"))
    assert f.ignored == ("fileversion", "robot_types.cf21.motion_capture.enabled")
    assert load_fleet(write(tmp_path, FLEET)).ignored == ()


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            'uri = "radio://0/80/2M/E7E7E7E701"',
            'uri = "http://x"',
            "robots.cf1.uri: expected a cflib URI",
        ),
        (
            'uri = "radio://0/80/2M/E7E7E7E702"',
            'uri = "radio://0/80/2M/E7E7E7E701"',
            "robots.cf2.uri: radio://0/80/2M/E7E7E7E701 is also cf1's",
        ),
        (
            "initial_position = [1.5, 3.0, 0.0]",
            "initial_position = [1.5, 3.0]",
            "robots.cf1.initial_position: expected 3 finite numbers",
        ),
        (
            'type = "cf21"\nfirmware',
            'type = "cf2x"\nfirmware',
            "robots.cf1.type: unknown type 'cf2x'",
        ),
        ("enabled = false", 'enabled = "no"', "robots.cf2.enabled: expected true or false"),
        (
            "battery_critical_v = 3.7",
            "battery_critical_v = 3.9",
            "types.cf21: need 3.0 <= battery_critical_v < battery_warning_v",
        ),
        ("[robots.cf1]", "[robots.cf1]\ncolour = 1", "robots.cf1.colour: unknown field"),
        (
            "[robots.cf1]",
            "[robots.\"c/f\"]\nuri = 'radio://x'\n[robots.cf1]",
            "robots.c/f: agent id 'c/f' is invalid",
        ),
        (
            "plan_stale_hover_s = 0.4",
            "plan_stale_hover_s = -1",
            "safety: plan_stale_hover_s must be a number > 0",
        ),
        (
            "pNAcc_xy = 0.6",
            'pNAcc_xy = "fast"',
            "robots.cf1: firmware_params.kalman.pNAcc_xy must be a number",
        ),
    ],
)
def test_validation_errors_name_the_drone_and_field(tmp_path, old, new, message):
    assert old in FLEET
    path = write(tmp_path, FLEET.replace(old, new, 1))
    with pytest.raises(FleetError) as info:
        load_fleet(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


BOUNDS = (0, 0, 0, 8, 6, 3)


def view(**kw):
    base = dict(
        position=(1.0, 1.0, 1.0),
        last_pose_s=9.9,
        last_plan_s=9.9,
        agent_alive=True,
        agent_lost_since_s=None,
        battery_v=4.0,
        battery_critical_v=3.7,
    )
    base.update(kw)
    return DroneView(**base)


@pytest.mark.parametrize(
    ("kw", "action", "reason"),
    [
        ({}, Action.FLY, "ok"),
        ({"last_plan_s": 9.3}, Action.HOVER, "plan stale"),
        ({"last_plan_s": 5.0}, Action.LAND, "no fresh plan"),
        ({"last_pose_s": 9.5}, Action.LAND, "lost tracking"),
        ({"agent_alive": False, "agent_lost_since_s": 9.0}, Action.HOVER, "agent lost"),
        ({"agent_alive": False, "agent_lost_since_s": 7.0}, Action.LAND, "agent lost"),
        ({"position": (8.5, 1.0, 1.0)}, Action.ESTOP, "left the geofence"),
        ({"battery_v": 3.6}, Action.LAND, "battery 3.60 V below critical"),
    ],
)
def test_safety_decisions(kw, action, reason):
    a, why = decide(view(**kw), 10.0, BOUNDS, SafetyConfig())
    assert a == action and reason in why


def test_estop_wins_over_everything():
    a, _why = decide(
        view(last_plan_s=1.0, agent_alive=False), 10.0, BOUNDS, SafetyConfig(), estop=True
    )
    assert a == Action.ESTOP
