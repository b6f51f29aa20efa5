"""Fleet configuration: which Crazyflies fly, on which links, with which parameters.

Two forms, told apart by the file's suffix. Our TOML (any suffix but ``.yaml``/``.yml``), strict:
every key is ours and a typo is an error::

    [all]
    firmware_params = { stabilizer = { estimator = 2 } }

    [types.cf21]
    battery_warning_v = 3.8
    battery_critical_v = 3.7
    dynamics = { max_speed_mps = 3.0, max_accel_mps2 = 20.0 }   # optional, see DroneConfig
    firmware_params = { commander = { enHighLevel = 1 } }

    [robots.cf1]
    uri = "radio://0/80/2M/E7E7E7E701"
    initial_position = [1.5, 3.0, 0.0]
    type = "cf21"
    enabled = true
    firmware_params = { kalman = { pNAcc_xy = 0.5 } }

    [safety]            # every threshold of deploy/safety.py, all optional

and Crazyswarm2's ``crazyflies.yaml`` as it is, read the way Crazyswarm2 reads it: numbers in
YAML 1.2 form (`load_yaml`), every key Crazyswarm2 defines accepted (fileversion 1 to 3). What we
use takes effect: the robots' ``uri``, ``enabled``, ``initial_position``, ``type`` and
``firmware_params``, a type's ``battery.voltage_warning``/``voltage_critical``,
``firmware_params`` and ``connection`` (a ``connection: none`` robot is a tracked object, not a
drone), ``all.firmware_params``, and our own ``safety`` section. The rest (``fileversion``,
``firmware_logging``, ``reference_frame``, ``broadcasts``, a type's ``motion_capture`` and
``big_quad``, ...) is listed in `Fleet.ignored`. A key neither Crazyswarm2 nor we define is an
error. See docs/crazyswarm2.md.

Firmware parameters are layered all -> type -> robot (a robot's value wins). Every error names
the file, the drone and the field.
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
from deploy.safety import SafetyConfig
from runtime.poses import DEFAULT_MAX_ACCEL_MPS2, DEFAULT_MAX_SPEED_MPS

URI_SCHEMES = ("radio://", "udp://", "usb://", "debug://")

DEFAULT_BATTERY_WARNING_V = 3.8
DEFAULT_BATTERY_CRITICAL_V = 3.7
DYNAMICS_FIELDS = ("max_speed_mps", "max_accel_mps2")


class FleetError(ValueError):
    """Raised when a fleet file cannot be read or fails validation."""


@dataclass(frozen=True)
class DroneConfig:
    """One drone: id (= its agent's id), cflib URI, initial position [m], type, enabled flag,
    battery thresholds [V] from its type, its layered firmware parameters ``group.name``, and the
    motion-capture plausibility limits of its type.

    ``max_speed_mps`` and ``max_accel_mps2`` bound how fast a tracked pose may move and change
    its velocity before the pose is taken for a tracking error (a swapped or mislabelled rigid
    body) rather than flight. They come from a type's ``dynamics`` in our TOML, or from the
    Crazyswarm2 dynamics configuration its type names (`sim_world.mocap_config.apply_dynamics`);
    absent, the Crazyflie 2.x defaults:

    - ``max_speed_mps = 3.0``: the firmware's default PID position controller caps the velocity
      at 1 m/s per axis (``posCtlPid.xVelMax``/``yVelMax``/``zVelMax``, +10 %), and Crazyswarm2's
      stock dynamics allow 2, 2, 3 m/s (x, y, z); 3 m/s accepts any real flight of a lab's
      trajectories, while a rigid body jumping by 0.3 m within one 100 Hz frame moves at 30 m/s.
    - ``max_accel_mps2 = 20.0`` (about 2 g): a Crazyflie 2.x's thrust-to-weight of about 2 gives
      about 10 m/s^2 upwards, free fall 9.8 m/s^2 down, and less than 4 m/s^2 sideways under the
      PID controller's 20 degree tilt limit; the same 0.3 m jump in 10 ms means some 6000 m/s^2.
      Estimate the acceleration over a few frames: a second difference of 100 Hz positions turns
      1 mm of noise into 10 m/s^2.
    """

    id: str
    uri: str
    initial_position: tuple[float, float, float]
    type: str
    enabled: bool
    battery_warning_v: float
    battery_critical_v: float
    params: dict[str, Any] = field(default_factory=dict)
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS
    max_accel_mps2: float = DEFAULT_MAX_ACCEL_MPS2


@dataclass(frozen=True)
class Fleet:
    """A validated fleet. ``ignored``: the dotted paths of the keys of a Crazyswarm2 file that
    Crazyswarm2 defines and we do not use, in the order fileversion, relative, robots,
    robot_types, all, each section in the file's order (empty for our TOML)."""

    source: str
    drones: tuple[DroneConfig, ...]
    safety: SafetyConfig
    ignored: tuple[str, ...] = ()

    @property
    def enabled(self) -> list[DroneConfig]:
        return [d for d in self.drones if d.enabled]


# ---------------------------------------------------------------------------------------------
# YAML as Crazyswarm2 reads it
#
# Crazyswarm2's launch file reads crazyflies.yaml with PyYAML (YAML 1.1), and launch_ros dumps
# the result into a parameter file that ROS 2's parser (rcl_yaml_param_parser: strtoll, strtod)
# reads again: a plain `1e-3`, a string to PyYAML, arrives as the double 0.001. Its chooser reads
# the file with ruamel.yaml (YAML 1.2). We keep PyYAML's resolvers and add YAML 1.2's core-schema
# numbers (YAML 1.2.2, 10.3.2) where YAML 1.1 leaves a string: an exponent without a dot or
# without a sign (1e-3, 1.5e3), a signed leading dot (-.5), 0o octal, and decimals with a leading
# zero (09 = 9). 0x hex, +1 and .5 are numbers in both.

_YAML12_INT = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_YAML12_FLOAT = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
)
_YAML12_INT_TAG = "tag:informed-br,2025:yaml12-int"


def _yaml12_int(value: str) -> int:
    if value.startswith("0o"):
        return int(value[2:], 8)
    if value.startswith("0x"):
        return int(value[2:], 16)
    return int(value, 10)


@functools.cache
def _loader() -> type:
    import yaml

    class Crazyswarm2Loader(yaml.SafeLoader):
        """PyYAML's SafeLoader with YAML 1.2 core-schema numbers added (see `load_yaml`)."""

    # Appended after PyYAML's own resolvers, so they only decide what YAML 1.1 leaves a string.
    Crazyswarm2Loader.add_implicit_resolver(_YAML12_INT_TAG, _YAML12_INT, list("-+0123456789"))
    Crazyswarm2Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float", _YAML12_FLOAT, list("-+.0123456789")
    )
    Crazyswarm2Loader.add_constructor(
        _YAML12_INT_TAG, lambda loader, node: _yaml12_int(loader.construct_scalar(node))
    )
    return Crazyswarm2Loader


def load_yaml(text: str) -> Any:
    """Parse YAML with numbers as Crazyswarm2's tools end up reading them: PyYAML's safe YAML
    1.1, plus YAML 1.2 core-schema numbers where 1.1 gives a string (``1e-3``, ``1.5e3``, ``-.5``,
    ``0o17``). Booleans and everything else stay PyYAML's. Raises ``yaml.YAMLError``."""
    import yaml

    return yaml.load(text, Loader=_loader())  # a SafeLoader subclass: safe


def read_fleet_data(path: str | Path) -> dict[str, Any]:
    """The top-level table of a fleet file (``*.yaml``/``*.yml``: `load_yaml`; else TOML).

    Raises:
        FleetError: the file cannot be read or parsed, or is not a table.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise FleetError(f"{path}: cannot read fleet file ({e.strerror})") from None
    if path.suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = load_yaml(text)
        except yaml.YAMLError as e:
            raise FleetError(f"{path}: not valid YAML: {e}") from None
        data = {} if data is None else data
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise FleetError(f"{path}: not valid TOML: {e}") from None
    if not isinstance(data, dict):
        raise FleetError(f"{path}: expected a table at the top level")
    return data


# ---------------------------------------------------------------------------------------------
# Validation shared by both forms


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _flatten(params: Any, where: str) -> dict[str, Any]:
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise FleetError(f"{where}: firmware_params must be a table of groups, got {params!r}")
    out = {}
    for group, values in params.items():
        if not isinstance(values, dict):
            raise FleetError(
                f"{where}: firmware_params.{group} must be a table of parameters, got {values!r}"
            )
        for name, value in values.items():
            if not _number(value):
                raise FleetError(
                    f"{where}: firmware_params.{group}.{name} must be a number, got {value!r}"
                )
            out[f"{group}.{name}"] = value
    return out


@dataclass(frozen=True)
class _Type:
    """A drone type, whichever form it came in."""

    warning_v: float
    critical_v: float
    params: dict[str, Any]
    max_speed_mps: float
    max_accel_mps2: float
    is_crazyflie: bool = True


def _battery(source: str, where: str, bw: Any, bc: Any, names: tuple[str, str]) -> None:
    if not (_number(bw) and _number(bc) and 3.0 <= bc < bw <= 4.3):
        warning, critical = names
        raise FleetError(
            f"{source}: {where}: need 3.0 <= {critical} < {warning} <= 4.3, got {bc!r}, {bw!r}"
        )


def _dynamics(source: str, where: str, d: Any) -> tuple[float, float]:
    """Our ``dynamics = { max_speed_mps, max_accel_mps2 }`` table (either key optional)."""
    if d is None:
        return DEFAULT_MAX_SPEED_MPS, DEFAULT_MAX_ACCEL_MPS2
    if not isinstance(d, dict):
        raise FleetError(
            f"{source}: {where}: expected a table of {', '.join(DYNAMICS_FIELDS)}, got {d!r}"
        )
    for key in d:
        if key not in DYNAMICS_FIELDS:
            raise FleetError(
                f"{source}: {where}.{key}: unknown field (expected {', '.join(DYNAMICS_FIELDS)})"
            )
    out = []
    for key, default in zip(
        DYNAMICS_FIELDS, (DEFAULT_MAX_SPEED_MPS, DEFAULT_MAX_ACCEL_MPS2), strict=True
    ):
        v = d.get(key, default)
        if not (_number(v) and math.isfinite(v) and v > 0):
            raise FleetError(f"{source}: {where}.{key}: expected a finite number > 0, got {v!r}")
        out.append(float(v))
    return out[0], out[1]


def _drones(
    source: str,
    robots: dict[str, Any],
    types: dict[str, _Type],
    all_params: dict[str, Any],
    check_fields: Callable[[str, dict[str, Any]], None],
) -> tuple[list[DroneConfig], list[str]]:
    """The drones of ``robots``, and the ids of the robots that are not drones (tracked objects
    of a type with a connection other than a Crazyflie's)."""

    def fail(where: str, what: str) -> FleetError:
        return FleetError(f"{source}: {where}: {what}")

    if not isinstance(robots, dict) or not robots:
        raise fail("robots", "needs at least one drone")
    drones, objects = [], []
    uris: dict[str, str] = {}
    for rid, r in robots.items():
        where = f"robots.{rid}"
        try:
            validate_agent_id(rid)
        except InvalidAgentIdError as e:
            raise fail(where, str(e)) from None
        if not isinstance(r, dict):
            raise fail(where, f"must be a table, got {r!r}")
        check_fields(rid, r)
        tname = r.get("type")
        if tname not in types:
            raise fail(
                f"{where}.type", f"unknown type {tname!r} (types: {', '.join(types) or 'none'})"
            )
        t = types[tname]
        if not t.is_crazyflie:
            objects.append(rid)
            continue
        uri = r.get("uri")
        if not isinstance(uri, str) or not uri.startswith(URI_SCHEMES):
            raise fail(
                f"{where}.uri", f"expected a cflib URI ({', '.join(URI_SCHEMES)}...), got {uri!r}"
            )
        if uri in uris:
            raise fail(f"{where}.uri", f"{uri} is also {uris[uri]}'s")
        uris[uri] = rid
        pos = r.get("initial_position")
        if not (
            isinstance(pos, list | tuple)
            and len(pos) == 3
            and all(_number(x) and math.isfinite(x) for x in pos)
        ):
            raise fail(f"{where}.initial_position", f"expected 3 finite numbers [m], got {pos!r}")
        enabled = r.get("enabled", True)
        if not isinstance(enabled, bool):
            raise fail(f"{where}.enabled", f"expected true or false, got {enabled!r}")
        params = {
            **all_params,
            **t.params,
            **_flatten(r.get("firmware_params"), f"{source}: {where}"),
        }
        drones.append(
            DroneConfig(
                id=rid,
                uri=uri,
                initial_position=tuple(float(x) for x in pos),
                type=tname,
                enabled=enabled,
                battery_warning_v=float(t.warning_v),
                battery_critical_v=float(t.critical_v),
                params=params,
                max_speed_mps=t.max_speed_mps,
                max_accel_mps2=t.max_accel_mps2,
            )
        )
    if not drones:
        raise fail(
            "robots", f"needs at least one drone (only tracked objects: {', '.join(objects)})"
        )
    return drones, objects


def _safety(source: str, s: Any) -> SafetyConfig:
    if s is not None and not isinstance(s, dict):
        raise FleetError(f"{source}: safety: expected a table of thresholds, got {s!r}")
    try:
        return SafetyConfig(**(s or {}))
    except (TypeError, ValueError) as e:
        raise FleetError(f"{source}: safety: {e}") from None


def _table(source: str, where: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise FleetError(f"{source}: {where}: must be a table, got {value!r}")
    return value


# ---------------------------------------------------------------------------------------------
# Our TOML

_OURS_SECTIONS = ("all", "robots", "safety", "types")
_OURS_ROBOT = ("uri", "initial_position", "type", "enabled", "firmware_params")
_OURS_TYPE = ("battery_warning_v", "battery_critical_v", "firmware_params", "dynamics")


def _parse_ours(data: dict[str, Any], source: str) -> Fleet:
    def fail(where: str, what: str) -> FleetError:
        return FleetError(f"{source}: {where}: {what}")

    for key in data:
        if key not in _OURS_SECTIONS:
            raise fail(key, "unknown section (expected " + ", ".join(_OURS_SECTIONS) + ")")
    all_ = _table(source, "all", data.get("all"))
    for key in all_:
        if key != "firmware_params":
            raise fail(f"all.{key}", "unknown field (expected firmware_params)")
    types = {}
    for tname, t in _table(source, "types", data.get("types")).items():
        where = f"types.{tname}"
        t = _table(source, where, t)
        for key in t:
            if key not in _OURS_TYPE:
                raise fail(f"{where}.{key}", "unknown field")
        bw = t.get("battery_warning_v", DEFAULT_BATTERY_WARNING_V)
        bc = t.get("battery_critical_v", DEFAULT_BATTERY_CRITICAL_V)
        _battery(source, where, bw, bc, ("battery_warning_v", "battery_critical_v"))
        speed, accel = _dynamics(source, f"{where}.dynamics", t.get("dynamics"))
        types[tname] = _Type(
            bw, bc, _flatten(t.get("firmware_params"), f"{source}: {where}"), speed, accel
        )

    def check_fields(rid: str, r: dict[str, Any]) -> None:
        unknown = set(r) - set(_OURS_ROBOT)
        if unknown:
            raise fail(f"robots.{rid}.{sorted(unknown)[0]}", "unknown field")

    all_params = _flatten(all_.get("firmware_params"), f"{source}: all")
    drones, _ = _drones(source, data.get("robots") or {}, types, all_params, check_fields)
    return Fleet(source=source, drones=tuple(drones), safety=_safety(source, data.get("safety")))


# ---------------------------------------------------------------------------------------------
# Crazyswarm2's crazyflies.yaml
#
# The keys Crazyswarm2 defines, from its stock crazyflie/config/crazyflies.yaml (fileversion
# absent = 1, 2 and 3) and the code that reads them: crazyflie/launch/launch.py,
# crazyflie/src/crazyflie_server.cpp, crazyflie_server_py/.../crazyflie_server.py,
# crazyflie/scripts/chooser.py, and docs2 (connection: none objects with an id). ``relative``
# (top level) and a robot's ``role`` come from IMRCLab/crazyswarm2 pull request #854, a lab's
# branch whose server subscribes to ``poses_relative`` when ``relative`` is true.
#
# Under an ignored key, a dict is the shape of what may appear below it ("*": any name) and None
# any value; an ignored key is listed once, however deep its value.

_ANY = "*"
_LOG_TOPIC = {"frequency": None}
_FIRMWARE_LOGGING = {
    "enabled": None,
    "default_topics": {name: _LOG_TOPIC for name in ("pose", "scan", "odom", "status")},
    "custom_topics": {_ANY: {"frequency": None, "vars": None}},
}
_CS2_TOP = ("fileversion", "relative", "robots", "robot_types", "all", "safety")
_CS2_ROBOT_USED = ("uri", "initial_position", "type", "enabled", "firmware_params")
_CS2_ROBOT_IGNORED = {
    "firmware_logging": _FIRMWARE_LOGGING,
    "reference_frame": None,
    "id": None,  # the id a connection: none object's pose is broadcast with
    "role": None,  # pull request #854
}
_CS2_TYPE_USED = ("battery", "firmware_params", "connection", "motion_capture")
_CS2_TYPE_IGNORED = {
    "big_quad": None,
    "firmware_logging": _FIRMWARE_LOGGING,
    "reference_frame": None,
}
# motion_capture: `enabled` (fileversion 1: track with librigidbodytracker; the C++ server also
# reads it for its rate warnings), `tracking` (2 and later: "vendor" or "librigidbodytracker"),
# and the names of a marker and a dynamics configuration of motion_capture.yaml. Each is listed.
_CS2_MOTION_CAPTURE = ("enabled", "tracking", "marker", "dynamics")
_CS2_BATTERY = ("voltage_warning", "voltage_critical")
_CS2_ALL_IGNORED = {
    "firmware_logging": _FIRMWARE_LOGGING,
    "reference_frame": None,
    "broadcasts": {"num_repeats": None, "delay_between_repeats_ms": None},
}
_CS2_CONNECTIONS = ("crazyflie", "none")


def _unknown(source: str, path: str, known: Iterable[str]) -> FleetError:
    return FleetError(
        f"{source}: {path}: unknown key (neither Crazyswarm2 nor we define it here; "
        f"expected one of {', '.join(known)})"
    )


def _check_shape(source: str, path: str, value: Any, shape: dict | None) -> None:
    if shape is None or value is None:
        return
    if not isinstance(value, dict):
        raise FleetError(f"{source}: {path}: must be a table, got {value!r}")
    for key, sub in value.items():
        if key in shape:
            _check_shape(source, f"{path}.{key}", sub, shape[key])
        elif _ANY in shape:
            _check_shape(source, f"{path}.{key}", sub, shape[_ANY])
        else:
            raise _unknown(source, f"{path}.{key}", [k for k in shape if k != _ANY])


def _parse_crazyswarm2(data: dict[str, Any], source: str) -> Fleet:
    def fail(where: str, what: str) -> FleetError:
        return FleetError(f"{source}: {where}: {what}")

    for key in data:
        if key not in _CS2_TOP:
            raise _unknown(source, key, _CS2_TOP)
    ignored = [key for key in ("fileversion", "relative") if key in data]
    version = data.get("fileversion", 1)
    if not (isinstance(version, int) and not isinstance(version, bool) and version >= 1):
        raise fail("fileversion", f"expected an integer >= 1, got {version!r}")

    robots = _table(source, "robots", data.get("robots"))
    robot_ignored: dict[str, list[str]] = {}

    def check_fields(rid: str, r: dict[str, Any]) -> None:
        found = robot_ignored.setdefault(rid, [])
        for key, value in r.items():
            if key in _CS2_ROBOT_IGNORED:
                _check_shape(source, f"robots.{rid}.{key}", value, _CS2_ROBOT_IGNORED[key])
                found.append(f"robots.{rid}.{key}")
            elif key not in _CS2_ROBOT_USED:
                raise _unknown(
                    source, f"robots.{rid}.{key}", _CS2_ROBOT_USED + tuple(_CS2_ROBOT_IGNORED)
                )

    types: dict[str, _Type] = {}
    type_ignored: list[str] = []
    for tname, t in _table(source, "robot_types", data.get("robot_types")).items():
        where = f"robot_types.{tname}"
        t = _table(source, where, t)
        for key, value in t.items():
            if key in _CS2_TYPE_IGNORED:
                _check_shape(source, f"{where}.{key}", value, _CS2_TYPE_IGNORED[key])
                type_ignored.append(f"{where}.{key}")
            elif key == "motion_capture":
                for sub in _table(source, f"{where}.motion_capture", value):
                    if sub not in _CS2_MOTION_CAPTURE:
                        raise _unknown(source, f"{where}.motion_capture.{sub}", _CS2_MOTION_CAPTURE)
                    type_ignored.append(f"{where}.motion_capture.{sub}")
            elif key not in _CS2_TYPE_USED:
                raise _unknown(source, f"{where}.{key}", _CS2_TYPE_USED + tuple(_CS2_TYPE_IGNORED))
        battery = _table(source, f"{where}.battery", t.get("battery"))
        for key in battery:
            if key not in _CS2_BATTERY:
                raise _unknown(source, f"{where}.battery.{key}", _CS2_BATTERY)
        bw = battery.get("voltage_warning", DEFAULT_BATTERY_WARNING_V)
        bc = battery.get("voltage_critical", DEFAULT_BATTERY_CRITICAL_V)
        _battery(source, f"{where}.battery", bw, bc, _CS2_BATTERY)
        connection = t.get("connection", "crazyflie")
        if connection not in _CS2_CONNECTIONS:
            raise fail(
                f"{where}.connection",
                f"expected one of {', '.join(_CS2_CONNECTIONS)}, got {connection!r}",
            )
        types[tname] = _Type(
            bw,
            bc,
            _flatten(t.get("firmware_params"), f"{source}: {where}"),
            DEFAULT_MAX_SPEED_MPS,
            DEFAULT_MAX_ACCEL_MPS2,
            is_crazyflie=connection == "crazyflie",
        )

    all_ = _table(source, "all", data.get("all"))
    all_ignored = []
    for key, value in all_.items():
        if key in _CS2_ALL_IGNORED:
            _check_shape(source, f"all.{key}", value, _CS2_ALL_IGNORED[key])
            all_ignored.append(f"all.{key}")
        elif key != "firmware_params":
            raise _unknown(source, f"all.{key}", ("firmware_params", *_CS2_ALL_IGNORED))
    all_params = _flatten(all_.get("firmware_params"), f"{source}: all")

    drones, objects = _drones(source, robots, types, all_params, check_fields)
    for rid in robot_ignored:
        ignored.extend([f"robots.{rid}"] if rid in objects else robot_ignored[rid])
    ignored += type_ignored + all_ignored
    return Fleet(
        source=source,
        drones=tuple(drones),
        safety=_safety(source, data.get("safety")),
        ignored=tuple(ignored),
    )


def parse_fleet(data: dict[str, Any], source: str, *, crazyswarm2: bool = False) -> Fleet:
    """Validate a fleet given as a dict: our form (strict), or with ``crazyswarm2`` the form of
    Crazyswarm2's ``crazyflies.yaml`` (see the module's docstring).

    Raises:
        FleetError: naming ``source``, the dotted key and what it held.
    """
    if crazyswarm2:
        return _parse_crazyswarm2(data, source)
    return _parse_ours(data, source)


def load_fleet(path: str | Path) -> Fleet:
    """Load a fleet file: Crazyswarm2's ``crazyflies.yaml`` (``*.yaml``/``*.yml``), else our
    TOML.

    Raises:
        FleetError: the file cannot be read, parsed or validated; names the file and the key.
    """
    data = read_fleet_data(path)
    return parse_fleet(data, str(path), crazyswarm2=Path(path).suffix in (".yaml", ".yml"))
