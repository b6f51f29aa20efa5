"""Fleet configuration: which Crazyflies fly, on which links, with which parameters.

TOML, following Crazyswarm2's ``crazyflies.yaml`` conventions (which `load_fleet` also reads)::

    [all]
    firmware_params = { stabilizer = { estimator = 2 } }

    [types.cf21]
    battery_warning_v = 3.8
    battery_critical_v = 3.7
    firmware_params = { commander = { enHighLevel = 1 } }

    [robots.cf1]
    uri = "radio://0/80/2M/E7E7E7E701"
    initial_position = [1.5, 3.0, 0.0]
    type = "cf21"
    enabled = true
    firmware_params = { kalman = { pNAcc_xy = 0.5 } }

    [safety]            # every threshold of deploy/safety.py, all optional

Firmware parameters are layered all -> type -> robot (a robot's value wins). Every error names
the file, the drone and the field.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
from deploy.safety import SafetyConfig

URI_SCHEMES = ("radio://", "udp://", "usb://", "debug://")


class FleetError(ValueError):
    """Raised when a fleet file cannot be read or fails validation."""


@dataclass(frozen=True)
class DroneConfig:
    """One drone: id (= its agent's id), cflib URI, initial position [m], type, enabled flag,
    battery thresholds [V] from its type, and its layered firmware parameters ``group.name``."""

    id: str
    uri: str
    initial_position: tuple[float, float, float]
    type: str
    enabled: bool
    battery_warning_v: float
    battery_critical_v: float
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Fleet:
    source: str
    drones: tuple[DroneConfig, ...]
    safety: SafetyConfig

    @property
    def enabled(self) -> list[DroneConfig]:
        return [d for d in self.drones if d.enabled]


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
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise FleetError(
                    f"{where}: firmware_params.{group}.{name} must be a number, got {value!r}"
                )
            out[f"{group}.{name}"] = value
    return out


def parse_fleet(data: dict[str, Any], source: str) -> Fleet:
    """Validate a fleet given as a dict (from TOML or Crazyswarm2 YAML)."""

    def fail(where: str, what: str) -> FleetError:
        return FleetError(f"{source}: {where}: {what}")

    known = {"all", "types", "robots", "safety", "robot_types", "fileversion"}
    for key in data:
        if key not in known:
            raise fail(
                key,
                "unknown section (expected "
                + ", ".join(sorted(known - {"robot_types", "fileversion"}))
                + ")",
            )
    types = data.get("types", data.get("robot_types", {})) or {}
    all_params = _flatten((data.get("all") or {}).get("firmware_params"), f"{source}: all")
    robots = data.get("robots") or {}
    if not isinstance(robots, dict) or not robots:
        raise fail("robots", "needs at least one drone")
    drones = []
    uris: dict[str, str] = {}
    for rid, r in robots.items():
        where = f"robots.{rid}"
        try:
            validate_agent_id(rid)
        except InvalidAgentIdError as e:
            raise fail(where, str(e)) from None
        if not isinstance(r, dict):
            raise fail(where, f"must be a table, got {r!r}")
        unknown = set(r) - {"uri", "initial_position", "type", "enabled", "firmware_params"}
        if unknown:
            raise fail(f"{where}.{sorted(unknown)[0]}", "unknown field")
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
            and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in pos
            )
        ):
            raise fail(f"{where}.initial_position", f"expected 3 finite numbers [m], got {pos!r}")
        tname = r.get("type")
        if tname not in types:
            raise fail(
                f"{where}.type", f"unknown type {tname!r} (types: {', '.join(types) or 'none'})"
            )
        t = types[tname] or {}
        enabled = r.get("enabled", True)
        if not isinstance(enabled, bool):
            raise fail(f"{where}.enabled", f"expected true or false, got {enabled!r}")
        bw = t.get("battery_warning_v", (t.get("battery") or {}).get("voltage_warning", 3.8))
        bc = t.get("battery_critical_v", (t.get("battery") or {}).get("voltage_critical", 3.7))
        if not (
            isinstance(bw, int | float) and isinstance(bc, int | float) and 3.0 <= bc < bw <= 4.3
        ):
            raise fail(
                f"types.{tname}",
                f"need 3.0 <= battery_critical_v < battery_warning_v <= 4.3, got {bc!r}, {bw!r}",
            )
        params = {
            **all_params,
            **_flatten(t.get("firmware_params"), f"{source}: types.{tname}"),
            **_flatten(r.get("firmware_params"), f"{source}: {where}"),
        }
        drones.append(
            DroneConfig(
                id=rid,
                uri=uri,
                initial_position=tuple(float(x) for x in pos),
                type=tname,
                enabled=enabled,
                battery_warning_v=float(bw),
                battery_critical_v=float(bc),
                params=params,
            )
        )
    try:
        safety = SafetyConfig(**(data.get("safety") or {}))
    except (TypeError, ValueError) as e:
        raise fail("safety", str(e)) from None
    return Fleet(source=source, drones=tuple(drones), safety=safety)


def load_fleet(path: str | Path) -> Fleet:
    """Load a fleet file: TOML, or Crazyswarm2's ``crazyflies.yaml``."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise FleetError(f"{path}: cannot read fleet file ({e.strerror})") from None
    if path.suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as e:
            raise FleetError(f"{path}: not valid YAML: {e}") from None
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise FleetError(f"{path}: not valid TOML: {e}") from None
    if not isinstance(data, dict):
        raise FleetError(f"{path}: expected a table at the top level")
    return parse_fleet(data, str(path))
