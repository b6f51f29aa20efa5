"""Our TOML fleet file, strict: every key is ours and a typo is an error (see `fleetfile`)."""

from __future__ import annotations

from typing import Any

from fleetfile.checks import Checker
from fleetfile.drones import (
    DEFAULT_BATTERY_CRITICAL_V,
    DEFAULT_BATTERY_WARNING_V,
    DroneType,
    IdCheck,
    build_drones,
    check_battery,
    dynamics,
    flatten,
)
from fleetfile.model import FleetFile

SECTIONS = ("all", "robots", "safety", "types")
ROBOT_FIELDS = ("uri", "initial_position", "type", "enabled", "firmware_params")
TYPE_FIELDS = ("battery_warning_v", "battery_critical_v", "firmware_params", "dynamics")


def _types(check: Checker, types: Any) -> dict[str, DroneType]:
    out = {}
    for tname, t in check.table("types", types).items():
        where = f"types.{tname}"
        t = check.table(where, t)
        for key in t:
            if key not in TYPE_FIELDS:
                raise check.fail(f"{where}.{key}", "unknown field")
        bw = t.get("battery_warning_v", DEFAULT_BATTERY_WARNING_V)
        bc = t.get("battery_critical_v", DEFAULT_BATTERY_CRITICAL_V)
        check_battery(check, where, bw, bc, ("battery_warning_v", "battery_critical_v"))
        speed, accel = dynamics(check, f"{where}.dynamics", t.get("dynamics"))
        out[tname] = DroneType(
            bw, bc, flatten(check, where, t.get("firmware_params")), speed, accel
        )
    return out


def parse_ours(data: dict[str, Any], check: Checker, check_id: IdCheck) -> FleetFile:
    """Our TOML form, given as a dict."""
    for key in data:
        if key not in SECTIONS:
            raise check.fail(key, "unknown section (expected " + ", ".join(SECTIONS) + ")")
    all_ = check.table("all", data.get("all"))
    for key in all_:
        if key != "firmware_params":
            raise check.fail(f"all.{key}", "unknown field (expected firmware_params)")
    types = _types(check, data.get("types"))

    def check_fields(rid: str, r: dict[str, Any]) -> None:
        unknown = set(r) - set(ROBOT_FIELDS)
        if unknown:
            raise check.fail(f"robots.{rid}.{sorted(unknown)[0]}", "unknown field")

    all_params = flatten(check, "all", all_.get("firmware_params"))
    drones, _ = build_drones(
        check, data.get("robots") or {}, types, all_params, check_fields, check_id
    )
    return FleetFile(source=check.source, drones=tuple(drones), safety=data.get("safety"))
