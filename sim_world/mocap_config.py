"""Crazyswarm2's ``motion_capture.yaml``, for the `motioncapture` library, and which rigid body
is which drone::

    cfg = load_mocap_config("motion_capture.yaml")
    cfg.backend, cfg.hostname                  # "optitrack", "141.23.110.143"
    motioncapture.connect(cfg.backend, cfg.connect_args())
    bodies = rigid_bodies("crazyflies.yaml", cfg)          # robot id -> RigidBody
    fleet = apply_dynamics(load_fleet("crazyflies.yaml"), cfg)

**The file** is read with its parameters under ``/motion_capture_tracking: ros__parameters:``
(as Crazyswarm2 ships it and its launch file reads it; ``motion_capture_tracking`` without the
slash is accepted too) or bare, with numbers in YAML 1.2 form (`fleetfile.load_yaml`). Used:
``type`` and ``hostname`` (motion_capture_tracking's defaults when absent: ``vicon``,
``localhost``), ``marker_configurations.<name>`` (``offset``, ``points``) and
``dynamics_configurations.<name>`` (``max_velocity``, ``max_angular_velocity``, ``max_roll``,
``max_pitch``, ``max_fitness_score``, all required as motion_capture_tracking requires them).
Listed in `MocapConfig.ignored`: ``topics`` (frame ids and the QoS of ``/poses``),
``logfilepath``, ``mode`` (files before 2024) and ``rigid_bodies`` (Crazyswarm2's launch file
replaces it with the bodies it derives from ``crazyflies.yaml``). Any other key is an error.

**Backend names**: motion_capture_tracking hands ``type`` unchanged to libmotioncapture's
``MotionCapture::connect``, which the `motioncapture` PyPI package binds as
``motioncapture.connect``; the names are the same, so `MocapConfig.backend` is ``type``. The PyPI
wheels are built with libmotioncapture's CMake defaults: vicon, optitrack, qualisys, vrpn and
mock (`PYPI_BACKENDS`); optitrack_closed_source, nokov, motionanalysis and fzmotion need the
library built from source with their option on.

**Rigid bodies**: Crazyswarm2's server matches each pose on ``/poses`` to a robot by name (the
robot's key in ``crazyflies.yaml``), whatever tracked it. With ``tracking: vendor`` (fileversion 2
and later; fileversion 1: ``motion_capture.enabled`` false) the vendor's software streams a rigid
body named like the robot. With ``librigidbodytracker`` (fileversion 1: ``enabled`` true)
motion_capture_tracking tracks the robot in the unlabelled markers from its type's ``marker``
configuration, its ``initial_position`` and its type's ``dynamics``, and names the result like the
robot. `rigid_bodies` therefore maps every enabled drone to its own id in both modes and says which
mode tracks it. We read the rigid bodies the `motioncapture` library gives (the vendor's) and do
not run librigidbodytracker: a ``librigidbodytracker`` drone is seen only if the vendor's software
also streams a body of its name (or with the ``mock`` backend, `MocapConfig.connect_args`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

from bus_schemas.ids import validate_agent_id
from fleetfile import (
    ANY,
    Checker,
    DroneConfig,
    is_crazyswarm2,
    is_finite,
    load_fleet_file,
    load_yaml,
    read_fleet_data,
)

# Every name motion_capture_tracking (libmotioncapture) accepts as `type`.
BACKENDS = (
    "vicon",
    "optitrack",
    "optitrack_closed_source",
    "qualisys",
    "nokov",
    "vrpn",
    "motionanalysis",
    "fzmotion",
    "mock",
)
# The backends compiled into the `motioncapture` wheels on PyPI (libmotioncapture's defaults).
PYPI_BACKENDS = ("vicon", "optitrack", "qualisys", "vrpn", "mock")
TRACKING_MODES = ("vendor", "librigidbodytracker")
NODE_NAMES = ("/motion_capture_tracking", "motion_capture_tracking")
DEFAULT_TYPE = "vicon"
DEFAULT_HOSTNAME = "localhost"

Vec3 = tuple[float, float, float]

_DYNAMICS_VECTORS = ("max_velocity", "max_angular_velocity")
_DYNAMICS_SCALARS = ("max_roll", "max_pitch", "max_fitness_score")
# The shapes of the ignored keys: a dict of the keys allowed below ("*": any name), None: any value.
_IGNORED = {
    "topics": {
        "frame_id": None,
        "poses": {"qos": {"mode": None, "deadline": None}},
        "tf": {"child_frame_id": None},
    },
    "logfilepath": None,
    "mode": None,
    "rigid_bodies": {ANY: {"initial_position": None, "marker": None, "dynamics": None}},
}
_USED = ("type", "hostname", "marker_configurations", "dynamics_configurations")


class MocapConfigError(ValueError):
    """Raised when a motion-capture configuration cannot be read or does not fit its fleet; the
    message names the file and the dotted key."""


@dataclass(frozen=True)
class MarkerConfiguration:
    """Where a type's markers sit on its body [m]: ``points`` by name, each displaced by
    ``offset`` (as librigidbodytracker adds them)."""

    offset: Vec3
    points: dict[str, Vec3]


@dataclass(frozen=True)
class DynamicsConfiguration:
    """librigidbodytracker's first-order limits: a frame is accepted while each velocity
    component stays below ``max_velocity_mps`` (x, y, z), each Euler rate below
    ``max_angular_velocity_radps`` (roll, pitch, yaw), roll and pitch below ``max_roll_rad`` and
    ``max_pitch_rad``, and the ICP fitness score (mean squared marker distance) below
    ``max_fitness_score``."""

    max_velocity_mps: Vec3
    max_angular_velocity_radps: Vec3
    max_roll_rad: float
    max_pitch_rad: float
    max_fitness_score: float

    @property
    def max_speed_mps(self) -> float:
        """The fastest speed these per-axis limits accept: the norm of ``max_velocity_mps``."""
        return math.hypot(*self.max_velocity_mps)


@dataclass(frozen=True)
class RigidBody:
    """A drone's rigid body: its ``name`` in the motion-capture stream, how Crazyswarm2 tracks it
    (``vendor`` or ``librigidbodytracker``), its type's marker and dynamics configuration names
    (None if the type names none) and its initial position [m]."""

    robot_id: str
    name: str
    tracking: str
    marker: str | None
    dynamics: str | None
    initial_position: Vec3


@dataclass(frozen=True)
class MocapConfig:
    """A validated ``motion_capture.yaml``; see the module's docstring."""

    source: str
    type: str
    hostname: str
    markers: dict[str, MarkerConfiguration]
    dynamics: dict[str, DynamicsConfiguration]
    ignored: tuple[str, ...] = ()
    ros_nested: bool = False

    @property
    def backend(self) -> str:
        """The name for ``motioncapture.connect``: Crazyswarm2's ``type`` as it is."""
        return self.type

    @property
    def in_pypi_wheel(self) -> bool:
        """Whether the `motioncapture` wheels on PyPI include this backend."""
        return self.type in PYPI_BACKENDS

    def connect_args(self, bodies: Iterable[RigidBody] = ()) -> dict[str, str]:
        """The configuration for ``motioncapture.connect(self.backend, ...)``: the hostname, or
        for ``mock`` the given bodies resting at their initial positions (as
        motion_capture_tracking builds its mock bodies)."""
        if self.type == "mock":
            return {
                "rigid_bodies": "".join(
                    f"{b.name}({b.initial_position[0]},{b.initial_position[1]},"
                    f"{b.initial_position[2]},1,0,0,0);"
                    for b in bodies
                )
            }
        return {"hostname": self.hostname}


def _check(source: str) -> Checker:
    return Checker(source, MocapConfigError)


def _vec3(check: Checker, where: str, value: Any, positive: bool = False) -> Vec3:
    if not (
        isinstance(value, list | tuple)
        and len(value) == 3
        and all(is_finite(x) and (x > 0 or not positive) for x in value)
    ):
        what = "3 finite numbers > 0" if positive else "3 finite numbers"
        raise check.fail(where, f"expected {what}, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _parameters(check: Checker, data: Any) -> tuple[dict[str, Any], bool]:
    """The parameters, and whether they were nested under the node's ``ros__parameters``."""
    if data is None:
        return {}, False
    if not isinstance(data, dict):
        raise check.fail("top level", f"expected a table, got {data!r}")
    if len(data) == 1:
        ((node, inner),) = data.items()
        if isinstance(inner, dict) and "ros__parameters" in inner:
            if node not in NODE_NAMES:
                raise check.fail(
                    str(node),
                    "expected the node /motion_capture_tracking (Crazyswarm2's launch file reads "
                    "/motion_capture_tracking.ros__parameters)",
                )
            for key in inner:
                if key != "ros__parameters":
                    raise check.fail(f"{node}.{key}", "unknown key (expected ros__parameters)")
            return check.table(f"{node}.ros__parameters", inner["ros__parameters"]), True
    return data, False


def _markers(check: Checker, configurations: Any) -> dict[str, MarkerConfiguration]:
    markers = {}
    for name, m in check.table("marker_configurations", configurations).items():
        where = f"marker_configurations.{name}"
        m = check.table(where, m)
        for key in m:
            if key not in ("offset", "points"):
                raise check.fail(f"{where}.{key}", "unknown key (expected offset, points)")
        if "offset" not in m:
            raise check.fail(f"{where}.offset", "missing (a marker configuration needs one)")
        points = check.table(f"{where}.points", m.get("points"))
        if not points:
            raise check.fail(f"{where}.points", "needs at least one marker")
        markers[name] = MarkerConfiguration(
            offset=_vec3(check, f"{where}.offset", m["offset"]),
            points={p: _vec3(check, f"{where}.points.{p}", v) for p, v in points.items()},
        )
    return markers


def _dynamics(check: Checker, configurations: Any) -> dict[str, DynamicsConfiguration]:
    dynamics = {}
    keys = _DYNAMICS_VECTORS + _DYNAMICS_SCALARS
    for name, d in check.table("dynamics_configurations", configurations).items():
        where = f"dynamics_configurations.{name}"
        d = check.table(where, d)
        for key in d:
            if key not in keys:
                raise check.fail(f"{where}.{key}", f"unknown key (expected {', '.join(keys)})")
        for key in keys:
            if key not in d:
                raise check.fail(f"{where}.{key}", "missing (motion_capture_tracking needs it)")
        for key in _DYNAMICS_SCALARS:
            if not (is_finite(d[key]) and d[key] > 0):
                raise check.fail(f"{where}.{key}", f"expected a finite number > 0, got {d[key]!r}")
        dynamics[name] = DynamicsConfiguration(
            max_velocity_mps=_vec3(check, f"{where}.max_velocity", d["max_velocity"], True),
            max_angular_velocity_radps=_vec3(
                check, f"{where}.max_angular_velocity", d["max_angular_velocity"], True
            ),
            max_roll_rad=float(d["max_roll"]),
            max_pitch_rad=float(d["max_pitch"]),
            max_fitness_score=float(d["max_fitness_score"]),
        )
    return dynamics


def parse_mocap_config(data: Any, source: str) -> MocapConfig:
    """Validate a ``motion_capture.yaml`` given as parsed YAML.

    Raises:
        MocapConfigError: naming ``source``, the dotted key and what it held.
    """
    check = _check(source)
    params, nested = _parameters(check, data)
    ignored = []
    for key, value in params.items():
        if key in _IGNORED:
            check.shape(key, value, _IGNORED[key])
            ignored.append(key)
        elif key not in _USED:
            raise check.unknown(str(key), _USED + tuple(_IGNORED))
    kind = params.get("type", DEFAULT_TYPE)
    if kind not in BACKENDS:
        raise check.fail(
            "type", f"unknown motion-capture type {kind!r} (expected one of {', '.join(BACKENDS)})"
        )
    hostname = params.get("hostname", DEFAULT_HOSTNAME)
    if not isinstance(hostname, str) or not hostname:
        raise check.fail("hostname", f"expected a host name or IP address, got {hostname!r}")
    return MocapConfig(
        source=source,
        type=kind,
        hostname=hostname,
        markers=_markers(check, params.get("marker_configurations")),
        dynamics=_dynamics(check, params.get("dynamics_configurations")),
        ignored=tuple(ignored),
        ros_nested=nested,
    )


def load_mocap_config(path: str | Path) -> MocapConfig:
    """Load Crazyswarm2's ``motion_capture.yaml`` (see the module's docstring).

    Raises:
        MocapConfigError: the file cannot be read, parsed or validated; names the file and key.
    """
    import yaml  # the deploy extra

    try:
        text = Path(path).read_text()
    except OSError as e:
        raise MocapConfigError(f"{path}: cannot read motion-capture file ({e.strerror})") from None
    try:
        data = load_yaml(text)
    except yaml.YAMLError as e:
        raise MocapConfigError(f"{path}: not valid YAML: {e}") from None
    return parse_mocap_config(data, str(path))


def _motion_capture(
    fleet_file: str, data: dict[str, Any], tname: str, config: MocapConfig | None
) -> tuple[str, str | None, str | None]:
    """A Crazyswarm2 type's tracking mode and marker and dynamics names, checked against
    ``config`` the way motion_capture_tracking would need them."""
    check = _check(fleet_file)
    where = f"robot_types.{tname}.motion_capture"
    mc = (data.get("robot_types") or {}).get(tname) or {}
    mc = mc.get("motion_capture") or {}
    if not isinstance(mc, dict):
        raise check.fail(where, f"must be a table, got {mc!r}")
    if data.get("fileversion", 1) == 1:
        enabled = mc.get("enabled", False)
        if not isinstance(enabled, bool):
            raise check.fail(f"{where}.enabled", f"expected true or false, got {enabled!r}")
        tracking = "librigidbodytracker" if enabled else "vendor"
    else:
        tracking = mc.get("tracking", "vendor")
        if tracking not in TRACKING_MODES:
            raise check.fail(
                f"{where}.tracking",
                f"expected one of {', '.join(TRACKING_MODES)}, got {tracking!r}",
            )
    names = []
    for key, known in (
        ("marker", None if config is None else config.markers),
        ("dynamics", None if config is None else config.dynamics),
    ):
        name = mc.get(key)
        if name is not None and not isinstance(name, str):
            raise check.fail(f"{where}.{key}", f"expected a configuration name, got {name!r}")
        if tracking == "librigidbodytracker" and known is not None and name not in known:
            raise check.fail(
                f"{where}.{key}",
                f"librigidbodytracker needs one of the {key}_configurations of {config.source} "
                f"({', '.join(known) or 'none'}), got {name!r}",
            )
        names.append(name)
    return tracking, names[0], names[1]


def rigid_bodies(fleet_file: str | Path, config: MocapConfig | None = None) -> dict[str, RigidBody]:
    """Robot id -> rigid body, for the enabled drones of a fleet file, as Crazyswarm2 names them
    (see the module's docstring). With ``config``, a ``librigidbodytracker`` type's marker and
    dynamics must name configurations of it, as motion_capture_tracking requires. A TOML fleet's
    drones are tracked by the vendor's software.

    Raises:
        FleetError: the fleet file is not valid.
        MocapConfigError: its motion-capture settings do not fit ``config``.
    """
    fleet = load_fleet_file(fleet_file, check_id=validate_agent_id)
    return _bodies(fleet, config, enabled_only=True)


class _Fleet(Protocol):
    """A fleet read from a fleet file: `fleetfile.FleetFile`, or the flight layer's
    `deploy.fleet.Fleet` (a frozen dataclass, so `dataclasses.replace` applies)."""

    @property
    def source(self) -> str: ...

    @property
    def drones(self) -> tuple[DroneConfig, ...]: ...


AnyFleet = TypeVar("AnyFleet", bound=_Fleet)


def _bodies(fleet: _Fleet, config: MocapConfig | None, enabled_only: bool) -> dict[str, RigidBody]:
    yaml_fleet = is_crazyswarm2(fleet.source)
    data = read_fleet_data(fleet.source) if yaml_fleet else {}
    out = {}
    for d in fleet.drones:
        if enabled_only and not d.enabled:
            continue
        if yaml_fleet:
            tracking, marker, dynamics = _motion_capture(fleet.source, data, d.type, config)
        else:
            tracking, marker, dynamics = "vendor", None, None
        out[d.id] = RigidBody(d.id, d.id, tracking, marker, dynamics, d.initial_position)
    return out


def apply_dynamics(fleet: AnyFleet, config: MocapConfig) -> AnyFleet:
    """``fleet`` (loaded from a ``crazyflies.yaml`` by `deploy.fleet.load_fleet`) with each
    drone's ``max_speed_mps`` taken from the dynamics configuration of ``config`` its type names:
    the norm of its per-axis ``max_velocity``, the fastest speed librigidbodytracker accepts.
    ``max_accel_mps2`` keeps its default (Crazyswarm2's limits are first-order). A drone whose type
    names no configuration of ``config`` (allowed for ``vendor`` tracking, which does not use it),
    and every drone of a TOML fleet, keeps its limits.

    Raises:
        FleetError: the fleet file cannot be read again.
        MocapConfigError: as `rigid_bodies`.
    """
    bodies = _bodies(fleet, config, enabled_only=False)
    drones = []
    for d in fleet.drones:
        dyn = config.dynamics.get(bodies[d.id].dynamics or "")
        drones.append(d if dyn is None else dataclasses.replace(d, max_speed_mps=dyn.max_speed_mps))
    return dataclasses.replace(fleet, drones=tuple(drones))
