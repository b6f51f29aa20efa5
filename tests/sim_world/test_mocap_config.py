"""Crazyswarm2's motion_capture.yaml, with and without the ROS parameter nesting, and the rigid
bodies of a crazyflies.yaml fleet. The fixtures are written here after Crazyswarm2's forms."""

import math
import subprocess
import sys

import pytest

from deploy.fleet import DEFAULT_MAX_ACCEL_MPS2, DEFAULT_MAX_SPEED_MPS, FleetError, load_fleet
from sim_world.mocap_config import (
    BACKENDS,
    PYPI_BACKENDS,
    MocapConfigError,
    RigidBody,
    apply_dynamics,
    load_mocap_config,
    rigid_bodies,
)

PARAMETERS = """\
type: "qualisys"
hostname: "10.0.0.7"
topics:
  frame_id: "mocap"
  poses:
    qos: {mode: "sensor", deadline: 100.0}
  tf: {child_frame_id: "{}_mocap"}
logfilepath: ''
marker_configurations:
  single:
    offset: [0.0, -0.01, -0.04]
    points:
      p0: [0.0177, 0.0139, 0.0557]
  deck_four:
    offset: [0, 0, -0.01]
    points:
      front: [0.03, 0.0, 0.0]
      right: [0.0, -0.03, 0.0]
      back: [-0.015, 0.0, 0.0]
      left: [0.0, 0.03, 0.0]
dynamics_configurations:
  gentle:
    max_velocity: [1, 2, 2]
    max_angular_velocity: [10, 10, 5]
    max_roll: 0.8
    max_pitch: .8
    max_fitness_score: 1e-3
rigid_bodies:
  wand:
    initial_position: [0, 0, 0]
    marker: single
    dynamics: gentle
"""


def nested(params: str, node: str = "/motion_capture_tracking") -> str:
    body = "".join(f"    {line}\n" if line else "\n" for line in params.splitlines())
    return f"{node}:\n  ros__parameters:\n{body}"


FLEET_V3 = """\
fileversion: 3
robots:
  alpha:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E701
    initial_position: [0.5, -1.0, 0.0]
    type: quad
  bravo:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E702
    initial_position: [1.5, -1.0, 0.0]
    type: deck
  charlie:
    enabled: false
    uri: radio://0/80/2M/E7E7E7E703
    initial_position: [2.5, -1.0, 0.0]
    type: quad
  post:
    enabled: true
    initial_position: [3, 3, 0]
    type: marker
    id: 200
robot_types:
  quad:
    motion_capture: {tracking: "librigidbodytracker", marker: single, dynamics: gentle}
  deck:
    motion_capture: {tracking: "vendor", marker: not_in_the_file, dynamics: unknown}
  marker:
    connection: none
    motion_capture: {tracking: "librigidbodytracker", marker: single, dynamics: gentle}
"""

FLEET_V1 = """\
robots:
  delta:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E711
    initial_position: [0, 0, 0]
    type: old
  echo:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E712
    initial_position: [1, 0, 0]
    type: vendor_tracked
robot_types:
  old:
    motion_capture: {enabled: true, marker: deck_four, dynamics: gentle, tracking: vendor}
  vendor_tracked:
    motion_capture: {enabled: false}
"""


def write(tmp_path, text, name):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_the_file_reads_the_same_with_and_without_the_ros_nesting(tmp_path):
    bare = load_mocap_config(write(tmp_path, PARAMETERS, "bare.yaml"))
    ros = load_mocap_config(write(tmp_path, nested(PARAMETERS), "motion_capture.yaml"))
    plain = load_mocap_config(
        write(tmp_path, nested(PARAMETERS, "motion_capture_tracking"), "plain.yaml")
    )
    assert ros.ros_nested and plain.ros_nested and not bare.ros_nested
    for c in (bare, plain):
        assert (c.type, c.hostname, c.markers, c.dynamics, c.ignored) == (
            ros.type,
            ros.hostname,
            ros.markers,
            ros.dynamics,
            ros.ignored,
        )
    assert (ros.type, ros.backend, ros.hostname) == ("qualisys", "qualisys", "10.0.0.7")
    assert ros.in_pypi_wheel
    assert ros.ignored == ("topics", "logfilepath", "rigid_bodies")
    assert ros.markers["single"].offset == (0.0, -0.01, -0.04)
    assert list(ros.markers["deck_four"].points) == ["front", "right", "back", "left"]
    assert ros.markers["deck_four"].points["back"] == (-0.015, 0.0, 0.0)
    g = ros.dynamics["gentle"]
    assert g.max_velocity_mps == (1.0, 2.0, 2.0) and g.max_angular_velocity_radps == (10, 10, 5)
    assert (g.max_roll_rad, g.max_pitch_rad, g.max_fitness_score) == (0.8, 0.8, 0.001)
    assert g.max_speed_mps == pytest.approx(3.0)


def test_an_earlier_file_and_the_defaults(tmp_path):
    earlier = nested('type: "optitrack"\nhostname: "optitrackPC"\nmode: "libobjecttracker"\n')
    c = load_mocap_config(write(tmp_path, earlier, "old.yaml"))
    assert (c.type, c.hostname, c.ignored, c.markers, c.dynamics) == (
        "optitrack",
        "optitrackPC",
        ("mode",),
        {},
        {},
    )
    empty = load_mocap_config(write(tmp_path, "", "empty.yaml"))
    assert (empty.type, empty.hostname) == ("vicon", "localhost")  # motion_capture_tracking's


def test_backend_names_are_crazyswarm2s_and_the_librarys():
    assert set(PYPI_BACKENDS) <= set(BACKENDS)
    assert {"vicon", "optitrack", "qualisys", "vrpn", "mock", "nokov"} <= set(BACKENDS)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('type: "qualisys"', 'type: "Vicon"', "type: unknown motion-capture type 'Vicon'"),
        (
            'hostname: "10.0.0.7"',
            "hostname: 7",
            "hostname: expected a host name or IP address, got 7",
        ),
        ("logfilepath: ''", "logfile: ''", "logfile: unknown key"),
        ("  tf: {child_frame_id", "  tf: {child_frame", "topics.tf.child_frame: unknown key"),
        ("    max_roll: 0.8\n", "", "dynamics_configurations.gentle.max_roll: missing"),
        (
            "    max_pitch: .8",
            "    max_pitch: -0.8",
            "dynamics_configurations.gentle.max_pitch: expected a finite number > 0, got -0.8",
        ),
        (
            "max_velocity: [1, 2, 2]",
            "max_velocity: [1, 2]",
            "dynamics_configurations.gentle.max_velocity: expected 3 finite numbers > 0, got [1, 2]",
        ),
        (
            "max_velocity: [1, 2, 2]",
            "max_velocity: [1, 0, 2]",
            "dynamics_configurations.gentle.max_velocity: expected 3 finite numbers > 0",
        ),
        (
            "    max_fitness_score: 1e-3",
            "    max_fitness_score: 1e-3\n    max_yaw: 1",
            "dynamics_configurations.gentle.max_yaw: unknown key",
        ),
        (
            "      p0: [0.0177, 0.0139, 0.0557]",
            "      p0: [0.0177, x, 0.0557]",
            "marker_configurations.single.points.p0: expected 3 finite numbers",
        ),
        ("    offset: [0.0, -0.01, -0.04]\n", "", "marker_configurations.single.offset: missing"),
        (
            "    marker: single\n    dynamics: gentle",
            "    markers: single",
            "rigid_bodies.wand.markers: unknown key",
        ),
    ],
)
def test_bad_files_name_the_file_and_key(tmp_path, old, new, message):
    assert old in PARAMETERS
    path = write(tmp_path, nested(PARAMETERS.replace(old, new, 1)), "motion_capture.yaml")
    with pytest.raises(MocapConfigError) as info:
        load_mocap_config(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "/crazyflie_server:\n  ros__parameters:\n    type: vicon\n",
            "/crazyflie_server: expected the node /motion_capture_tracking",
        ),
        (
            "/motion_capture_tracking:\n  ros__parameters: {}\n  extra: 1\n",
            "/motion_capture_tracking.extra: unknown key (expected ros__parameters)",
        ),
        (
            "/motion_capture_tracking:\n  ros__parameters: [1]\n",
            "/motion_capture_tracking.ros__parameters: must be a table",
        ),
        ("- vicon\n", "top level: expected a table"),
        ("type: [unclosed\n", "not valid YAML"),
    ],
)
def test_bad_structure_is_an_error(tmp_path, text, message):
    path = write(tmp_path, text, "motion_capture.yaml")
    with pytest.raises(MocapConfigError) as info:
        load_mocap_config(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


def test_a_missing_file_is_an_error_naming_it(tmp_path):
    with pytest.raises(MocapConfigError, match="cannot read motion-capture file"):
        load_mocap_config(tmp_path / "nope.yaml")


def test_rigid_bodies_are_named_like_their_robots(tmp_path):
    cfg = load_mocap_config(write(tmp_path, nested(PARAMETERS), "motion_capture.yaml"))
    fleet = write(tmp_path, FLEET_V3, "crazyflies.yaml")
    bodies = rigid_bodies(fleet, cfg)
    # enabled drones only: not the disabled charlie, not the tracked object post
    assert bodies == {
        "alpha": RigidBody(
            "alpha", "alpha", "librigidbodytracker", "single", "gentle", (0.5, -1.0, 0.0)
        ),
        "bravo": RigidBody(
            "bravo", "bravo", "vendor", "not_in_the_file", "unknown", (1.5, -1.0, 0.0)
        ),
    }
    assert rigid_bodies(fleet) == bodies  # without a configuration, names are not checked


def test_fileversion_1_tracks_by_motion_capture_enabled(tmp_path):
    cfg = load_mocap_config(write(tmp_path, nested(PARAMETERS), "motion_capture.yaml"))
    bodies = rigid_bodies(write(tmp_path, FLEET_V1, "crazyflies.yaml"), cfg)
    assert bodies["delta"].tracking == "librigidbodytracker"  # `tracking` is not read in 1
    assert bodies["echo"].tracking == "vendor" and bodies["echo"].marker is None


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "marker: single, dynamics: gentle}\n  deck",
            "marker: big, dynamics: gentle}\n  deck",
            "robot_types.quad.motion_capture.marker: librigidbodytracker needs one of the marker_configurations of",
        ),
        (
            "marker: single, dynamics: gentle}\n  deck",
            "marker: single, dynamics: wild}\n  deck",
            "robot_types.quad.motion_capture.dynamics: librigidbodytracker needs one of the dynamics_configurations",
        ),
        (
            'tracking: "vendor"',
            'tracking: "optitrack"',
            "robot_types.deck.motion_capture.tracking: expected one of vendor, librigidbodytracker, got 'optitrack'",
        ),
        (
            "marker: not_in_the_file",
            "marker: 3",
            "robot_types.deck.motion_capture.marker: expected a configuration name, got 3",
        ),
    ],
)
def test_a_fleet_that_does_not_fit_the_configuration(tmp_path, old, new, message):
    cfg = load_mocap_config(write(tmp_path, nested(PARAMETERS), "motion_capture.yaml"))
    assert old in FLEET_V3
    fleet = write(tmp_path, FLEET_V3.replace(old, new, 1), "crazyflies.yaml")
    with pytest.raises(MocapConfigError) as info:
        rigid_bodies(fleet, cfg)
    assert str(info.value).startswith(f"{fleet}: ") and message in str(info.value)


def test_a_bad_fleet_file_is_the_fleets_error(tmp_path):
    fleet = write(tmp_path, FLEET_V3.replace("type: deck", "type: nope"), "crazyflies.yaml")
    with pytest.raises(FleetError, match=r"robots\.bravo\.type: unknown type 'nope'"):
        rigid_bodies(fleet)


def test_a_toml_fleet_is_tracked_by_the_vendor(tmp_path):
    toml = (
        '[types.t]\n[robots.cf1]\nuri = "radio://0/80/2M/E7E7E7E701"\n'
        'initial_position = [1, 2, 0]\ntype = "t"\n'
    )
    bodies = rigid_bodies(write(tmp_path, toml, "fleet.toml"))
    assert bodies == {"cf1": RigidBody("cf1", "cf1", "vendor", None, None, (1.0, 2.0, 0.0))}


def test_dynamics_from_the_named_configuration(tmp_path):
    cfg = load_mocap_config(write(tmp_path, nested(PARAMETERS), "motion_capture.yaml"))
    fleet = load_fleet(write(tmp_path, FLEET_V3, "crazyflies.yaml"))
    limited = apply_dynamics(fleet, cfg)
    speed = {d.id: d.max_speed_mps for d in limited.drones}
    assert speed["alpha"] == pytest.approx(math.hypot(1, 2, 2))
    assert speed["charlie"] == pytest.approx(3.0)  # disabled drones get their type's limits too
    assert speed["bravo"] == DEFAULT_MAX_SPEED_MPS  # vendor tracking, a name not in the file
    assert all(d.max_accel_mps2 == DEFAULT_MAX_ACCEL_MPS2 for d in limited.drones)
    assert limited.ignored == fleet.ignored and limited.safety == fleet.safety


def test_the_mock_backend_streams_the_bodies_at_their_initial_positions(tmp_path):
    import motioncapture

    cfg = load_mocap_config(
        write(tmp_path, nested(PARAMETERS.replace('"qualisys"', '"mock"')), "mc.yaml")
    )
    bodies = rigid_bodies(write(tmp_path, FLEET_V3, "crazyflies.yaml"), cfg)
    mc = motioncapture.connect(cfg.backend, cfg.connect_args(bodies.values()))
    try:
        mc.waitForNextFrame()
        seen = {name: tuple(b.position) for name, b in mc.rigidBodies.items()}
    finally:
        del mc
    assert seen == {"alpha": (0.5, -1.0, 0.0), "bravo": (1.5, -1.0, 0.0)}
    assert cfg.connect_args() == {"rigid_bodies": ""}
    assert load_mocap_config(write(tmp_path, PARAMETERS, "bare.yaml")).connect_args() == {
        "hostname": "10.0.0.7"
    }


def test_the_world_reads_fleet_files_without_the_flight_layer(tmp_path):
    # rigid_bodies reads a crazyflies.yaml through fleetfile: deploy is never loaded
    path = write(tmp_path, FLEET_V3, "crazyflies.yaml")
    code = (
        "import sys; from sim_world.mocap_config import rigid_bodies; "
        f"rigid_bodies({str(path)!r}); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'deploy'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
