"""Crazyswarm2's crazyflies.yaml read as Crazyswarm2 reads it, and our TOML still strict.

The fixtures are written here after the two forms Crazyswarm2 has shipped: fileversion 3 (with
`tracking`, `reference_frame`, `broadcasts`) and the earlier form without a fileversion (with
`motion_capture.enabled`), the latter as a lab brings it (`relative`, robots' `role`).
"""

import math
import re
import subprocess

import pytest
import yaml

from deploy.fleet import (
    DEFAULT_MAX_ACCEL_MPS2,
    DEFAULT_MAX_SPEED_MPS,
    FleetError,
    load_fleet,
    load_yaml,
)
from tests.support.clis import console

CURRENT = """\
fileversion: 3
robots:
  alpha:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E701
    initial_position: [0.5, -1.0, 0.0]
    type: quad
    firmware_params:
      kalman: {pNAcc_xy: .5}
    firmware_logging:
      enabled: true
      custom_topics:
        accel: {frequency: 5, vars: ["acc.x", "acc.y"]}
    reference_frame: "odom_alpha"
  bravo:
    enabled: false
    uri: radio://0/80/2M/E7E7E7E702
    initial_position: [1.5, -1.0, 0.0]
    type: deck
robot_types:
  quad:
    motion_capture:
      tracking: "librigidbodytracker"
      marker: single
      dynamics: gentle
    big_quad: false
    battery:
      voltage_warning: 3.9
      voltage_critical: 3.6
    firmware_params:
      kalman: {pNAcc_xy: 0.7, mNGyro_rollpitch: 1E-1}
    firmware_logging:
      default_topics:
        odom: {frequency: 20}
    reference_frame: "odom"
  deck:
    motion_capture:
      tracking: "vendor"
      marker: deck_four
      dynamics: gentle
    big_quad: false
    battery: {voltage_warning: 3.8, voltage_critical: 3.7}
all:
  firmware_logging:
    enabled: true
    default_topics:
      pose: {frequency: 10}
      status: {frequency: 1}
  firmware_params:
    commander: {enHighLevel: +1}
    stabilizer: {estimator: 2, controller: 0x2}
    locSrv:
      extPosStdDev: 1e-3
      extQuatStdDev: 0.5e-1
  reference_frame: "world"
  broadcasts:
    num_repeats: 12
    delay_between_repeats_ms: 2
"""

EARLIER = """\
robots:
  charlie:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E711
    initial_position: [0.0, 0.0, 0.0]
    type: brushless
    role: evader
  delta:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E712
    initial_position: [1.0, 0.0, 0.0]
    type: brushless
    role: pursuer
robot_types:
  brushless:
    motion_capture:
      enabled: true
      marker: brushless_frame
      dynamics: default
    big_quad: false
    battery:
      voltage_warning: 3.4
      voltage_critical: 3.2
all:
  firmware_logging:
    enabled: false
  firmware_params:
    stabilizer: {estimator: 2, controller: 1}
    locSrv: {extPosStdDev: 2e-3}
  broadcasts:
    num_repeats: 15
    delay_between_repeats_ms: 1
relative: false
"""

CURRENT_IGNORED = [
    "fileversion",
    "robots.alpha.firmware_logging",
    "robots.alpha.reference_frame",
    "robot_types.quad.motion_capture.tracking",
    "robot_types.quad.motion_capture.marker",
    "robot_types.quad.motion_capture.dynamics",
    "robot_types.quad.big_quad",
    "robot_types.quad.firmware_logging",
    "robot_types.quad.reference_frame",
    "robot_types.deck.motion_capture.tracking",
    "robot_types.deck.motion_capture.marker",
    "robot_types.deck.motion_capture.dynamics",
    "robot_types.deck.big_quad",
    "all.firmware_logging",
    "all.reference_frame",
    "all.broadcasts",
]


def write(tmp_path, text, name="crazyflies.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("scalar", "value"),
    [
        ("1e-3", 0.001),  # YAML 1.1 (PyYAML): a string
        ("1E3", 1000.0),
        ("1.5e3", 1500.0),  # 1.1 needs the exponent's sign
        ("2e+5", 200000.0),
        ("0.5e-1", 0.05),
        (".5", 0.5),
        ("-.5", -0.5),  # 1.1: a string
        ("+.5", 0.5),
        ("+1", 1),
        ("-3", -3),
        ("0x10", 16),  # YAML 1.2 core: base 16
        ("0o17", 15),  # YAML 1.2 core: base 8 (1.1: a string)
        ("09", 9),  # 1.2: decimal (1.1: a string)
        ("010", 8),  # 1.1 octal kept: what Crazyswarm2's PyYAML, then ROS's strtoll, read
        ("-.inf", -math.inf),
        ("yes", True),  # booleans stay PyYAML's, as in Crazyswarm2's launch file
        ("1e", "1e"),
        ("1.2.3", "1.2.3"),
        ("'1e-3'", "1e-3"),  # quoted stays a string
        ("radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E701"),
    ],
)
def test_numbers_are_read_in_yaml_1_2_form(scalar, value):
    got = load_yaml(f"k: {scalar}")["k"]
    assert got == value and type(got) is type(value)


def test_pyyamls_own_safe_loader_is_left_alone():
    load_yaml("k: 1e-3")
    assert yaml.safe_load("k: 1e-3") == {"k": "1e-3"}


def test_the_current_file_form_is_read_as_crazyswarm2_reads_it(tmp_path):
    f = load_fleet(write(tmp_path, CURRENT))
    alpha, bravo = f.drones
    assert (alpha.id, alpha.uri, alpha.type, alpha.enabled) == (
        "alpha",
        "radio://0/80/2M/E7E7E7E701",
        "quad",
        True,
    )
    assert alpha.initial_position == (0.5, -1.0, 0.0)
    assert not bravo.enabled and [d.id for d in f.enabled] == ["alpha"]
    # layered all -> robot_types -> robots, every number in YAML 1.2 form
    assert alpha.params == {
        "commander.enHighLevel": 1,
        "stabilizer.estimator": 2,
        "stabilizer.controller": 2,
        "locSrv.extPosStdDev": 0.001,
        "locSrv.extQuatStdDev": 0.05,
        "kalman.pNAcc_xy": 0.5,
        "kalman.mNGyro_rollpitch": 0.1,
    }
    assert bravo.params["locSrv.extPosStdDev"] == 0.001 and "kalman.pNAcc_xy" not in bravo.params
    assert (alpha.battery_warning_v, alpha.battery_critical_v) == (3.9, 3.6)
    assert (bravo.battery_warning_v, bravo.battery_critical_v) == (3.8, 3.7)
    # a dynamics *name* needs motion_capture.yaml (sim_world.mocap_config): defaults here
    assert (alpha.max_speed_mps, alpha.max_accel_mps2) == (
        DEFAULT_MAX_SPEED_MPS,
        DEFAULT_MAX_ACCEL_MPS2,
    )
    assert list(f.ignored) == CURRENT_IGNORED


def test_the_earlier_file_form_is_read_with_a_labs_own_keys(tmp_path):
    f = load_fleet(write(tmp_path, EARLIER, "crazyflies.yml"))
    assert [d.id for d in f.enabled] == ["charlie", "delta"]
    assert f.drones[0].params == {
        "stabilizer.estimator": 2,
        "stabilizer.controller": 1,
        "locSrv.extPosStdDev": 0.002,
    }
    assert (f.drones[0].battery_warning_v, f.drones[0].battery_critical_v) == (3.4, 3.2)
    assert list(f.ignored) == [
        "relative",
        "robots.charlie.role",
        "robots.delta.role",
        "robot_types.brushless.motion_capture.enabled",
        "robot_types.brushless.motion_capture.marker",
        "robot_types.brushless.motion_capture.dynamics",
        "robot_types.brushless.big_quad",
        "all.firmware_logging",
        "all.broadcasts",
    ]


def test_a_tracked_object_is_not_a_drone(tmp_path):
    text = CURRENT.replace(
        "robot_types:\n",
        "  obstacle:\n    enabled: true\n    initial_position: [2, 2, 0]\n    type: marker\n"
        "    id: 255\nrobot_types:\n  marker:\n    connection: none\n"
        "    motion_capture: {enabled: true, marker: single, dynamics: gentle}\n",
    )
    f = load_fleet(write(tmp_path, text))
    assert [d.id for d in f.drones] == ["alpha", "bravo"]
    assert "robots.obstacle" in f.ignored and "robots.obstacle.id" not in f.ignored
    assert "robot_types.marker.motion_capture.enabled" in f.ignored


def test_a_file_of_tracked_objects_only_flies_nothing(tmp_path):
    text = (
        "robots:\n  box:\n    initial_position: [0, 0, 0]\n    type: marker\n    id: 7\n"
        "robot_types:\n  marker: {connection: none}\n"
    )
    path = write(tmp_path, text)
    with pytest.raises(
        FleetError, match=r"robots: needs at least one drone \(only tracked objects: box\)"
    ):
        load_fleet(path)


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("fileversion: 3\n", "fileversion: 3\ncolour: red\n", "colour"),
        ("    type: deck\n", "    type: deck\n    colour: red\n", "robots.bravo.colour"),
        (
            "      marker: single\n",
            "      markers: single\n",
            "robot_types.quad.motion_capture.markers",
        ),
        (
            "    big_quad: false\n    battery:\n",
            "    bigquad: false\n    battery:\n",
            "robot_types.quad.bigquad",
        ),
        (
            "      voltage_critical: 3.6\n",
            "      voltage_crit: 3.6\n",
            "robot_types.quad.battery.voltage_crit",
        ),
        (
            "      status: {frequency: 1}\n",
            "      statuss: {frequency: 1}\n",
            "all.firmware_logging.default_topics.statuss",
        ),
        (
            "        accel: {frequency: 5,",
            "        accel: {freq: 5,",
            "robots.alpha.firmware_logging.custom_topics.accel.freq",
        ),
        ("    num_repeats: 12\n", "    repeats: 12\n", "all.broadcasts.repeats"),
        ('  reference_frame: "world"\n', '  frame: "world"\n', "all.frame"),
        ("  bravo:\n", "  bravo:\n    battery_warning_v: 3.8\n", "robots.bravo.battery_warning_v"),
    ],
)
def test_a_key_neither_crazyswarm2_nor_we_know_is_an_error(tmp_path, old, new, key):
    assert old in CURRENT
    path = write(tmp_path, CURRENT.replace(old, new, 1))
    with pytest.raises(FleetError) as info:
        load_fleet(path)
    assert str(info.value).startswith(f"{path}: {key}: unknown key")


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "fileversion: 3",
            "fileversion: three",
            "fileversion: expected an integer >= 1, got 'three'",
        ),
        (
            "      extPosStdDev: 1e-3",
            "      extPosStdDev: 1e-3x",
            "all: firmware_params.locSrv.extPosStdDev must be a number, got '1e-3x'",
        ),
        (
            "      voltage_critical: 3.6",
            "      voltage_critical: 4.0",
            "robot_types.quad.battery: need 3.0 <= voltage_critical < voltage_warning <= 4.3, got 4.0, 3.9",
        ),
        (
            "    big_quad: false\n    battery: {",
            "    connection: wifi\n    battery: {",
            "robot_types.deck.connection: expected one of crazyflie, none, got 'wifi'",
        ),
        ("    type: deck", "    type: cf2x", "robots.bravo.type: unknown type 'cf2x'"),
        (
            "    enabled: false",
            "    enabled: nope",
            "robots.bravo.enabled: expected true or false, got 'nope'",
        ),
        ("  broadcasts:\n", "  broadcasts: 15\n  b:\n", "all.broadcasts: must be a table, got 15"),
    ],
)
def test_bad_values_name_file_and_key(tmp_path, old, new, message):
    assert old in CURRENT
    path = write(tmp_path, CURRENT.replace(old, new, 1))
    with pytest.raises(FleetError) as info:
        load_fleet(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


def test_not_yaml_is_an_error_naming_the_file(tmp_path):
    path = write(tmp_path, "robots: [unclosed\n")
    with pytest.raises(FleetError, match="^" + re.escape(f"{path}: not valid YAML")):
        load_fleet(path)


# --- our TOML stays strict --------------------------------------------------------------------

TOML = """
[types.cf21]
battery_warning_v = 3.8
battery_critical_v = 3.7
dynamics = { max_speed_mps = 2.5, max_accel_mps2 = 15 }

[robots.cf1]
uri = "radio://0/80/2M/E7E7E7E701"
initial_position = [1.5, 3.0, 0.0]
type = "cf21"
"""


def test_our_toml_dynamics_take_effect(tmp_path):
    (d,) = load_fleet(write(tmp_path, TOML, "fleet.toml")).drones
    assert (d.max_speed_mps, d.max_accel_mps2) == (2.5, 15.0)
    (d,) = load_fleet(
        write(tmp_path, TOML.replace(", max_accel_mps2 = 15", ""), "fleet.toml")
    ).drones
    assert (d.max_speed_mps, d.max_accel_mps2) == (2.5, DEFAULT_MAX_ACCEL_MPS2)
    f = load_fleet(write(tmp_path, TOML.replace("dynamics = {", "# {"), "fleet.toml"))
    assert f.drones[0].max_speed_mps == DEFAULT_MAX_SPEED_MPS and f.ignored == ()


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "[types.cf21]",
            "fileversion = 3\n[types.cf21]",
            "fileversion: unknown section (expected all, robots, safety, types)",
        ),
        (
            "[types.cf21]",
            "[robot_types.x]\n[types.cf21]",
            "robot_types: unknown section (expected all, robots, safety, types)",
        ),
        (
            "[types.cf21]",
            "[all]\nreference_frame = 'world'\n[types.cf21]",
            "all.reference_frame: unknown field",
        ),
        (
            "battery_warning_v = 3.8",
            "battery = { voltage_warning = 3.8 }",
            "types.cf21.battery: unknown field",
        ),
        (
            "battery_warning_v = 3.8",
            "battery_warning_v = 3.8\nbig_quad = false",
            "types.cf21.big_quad: unknown field",
        ),
        (
            'type = "cf21"',
            'type = "cf21"\nreference_frame = "odom"',
            "robots.cf1.reference_frame: unknown field",
        ),
        (
            "max_speed_mps = 2.5",
            "max_speed_mps = -1.0",
            "types.cf21.dynamics.max_speed_mps: expected a finite number > 0, got -1.0",
        ),
        (
            "max_speed_mps = 2.5",
            "max_speed_mps = nan",
            "types.cf21.dynamics.max_speed_mps: expected a finite number > 0, got nan",
        ),
        (
            "max_accel_mps2 = 15",
            "max_accel_mps2 = '15'",
            "types.cf21.dynamics.max_accel_mps2: expected a finite number > 0, got '15'",
        ),
        (
            "max_accel_mps2 = 15",
            "max_accel_mps2 = true",
            "types.cf21.dynamics.max_accel_mps2: expected a finite number > 0, got True",
        ),
        (
            "max_accel_mps2 = 15",
            "max_velocity = 2",
            "types.cf21.dynamics.max_velocity: unknown field (expected max_speed_mps, max_accel_mps2)",
        ),
        (
            "dynamics = { max_speed_mps = 2.5, max_accel_mps2 = 15 }",
            "dynamics = 'default'",
            "types.cf21.dynamics: expected a table of max_speed_mps, max_accel_mps2, got 'default'",
        ),
    ],
)
def test_our_toml_is_strict(tmp_path, old, new, message):
    assert old in TOML
    path = write(tmp_path, TOML.replace(old, new, 1), "fleet.toml")
    with pytest.raises(FleetError) as info:
        load_fleet(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


# --- deploy check -----------------------------------------------------------------------------


def test_deploy_check_prints_the_ignored_keys_once_and_each_drone(tmp_path):
    path = write(tmp_path, CURRENT)
    out = subprocess.run(
        [*console("deploy", "deploy.cli"), "check", str(path), "--timeout-s", "0.5"],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    lines = out.stdout.splitlines()
    assert out.returncode == 1, out.stdout + out.stderr  # no Crazyradio here: alpha's link fails
    assert lines[0] == f"{path}: 2 drones, 1 enabled"
    ignored = [line for line in lines if "ignored (Crazyswarm2 only):" in line]
    assert ignored == ["  ignored (Crazyswarm2 only): " + ", ".join(CURRENT_IGNORED)]
    assert any(
        line.split()[:2] == ["alpha", "radio://0/80/2M/E7E7E7E701"] and "FAILED" in line
        for line in lines
    )
    assert any(
        line.split() == ["bravo", "radio://0/80/2M/E7E7E7E702", "disabled"] for line in lines
    )
    assert "Traceback" not in out.stdout + out.stderr


def test_deploy_check_prints_no_ignored_line_for_our_toml(tmp_path):
    path = write(tmp_path, TOML, "fleet.toml")
    out = subprocess.run(
        [*console("deploy", "deploy.cli"), "check", str(path), "--timeout-s", "0.5"],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert "ignored" not in out.stdout and "cf1" in out.stdout
