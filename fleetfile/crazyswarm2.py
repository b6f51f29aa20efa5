"""Crazyswarm2's ``crazyflies.yaml`` as it is (see `fleetfile`).

The keys Crazyswarm2 defines, from its stock crazyflie/config/crazyflies.yaml (fileversion
absent = 1, 2 and 3) and the code that reads them: crazyflie/launch/launch.py,
crazyflie/src/crazyflie_server.cpp, crazyflie_server_py/.../crazyflie_server.py,
crazyflie/scripts/chooser.py, and docs2 (connection: none objects with an id). ``relative``
(top level) and a robot's ``role`` come from IMRCLab/crazyswarm2 pull request #854, a lab's
branch whose server subscribes to ``poses_relative`` when ``relative`` is true.

Under an ignored key, a dict is the shape of what may appear below it ("*": any name) and None
any value (`Checker.shape`); an ignored key is listed once, however deep its value.
"""

from __future__ import annotations

from typing import Any

from fleetfile.checks import ANY, Checker
from fleetfile.drones import (
    DEFAULT_BATTERY_CRITICAL_V,
    DEFAULT_BATTERY_WARNING_V,
    DroneType,
    IdCheck,
    build_drones,
    check_battery,
    flatten,
)
from fleetfile.model import FleetFile
from ibr_limits import DEFAULT_MAX_ACCEL_MPS2, DEFAULT_MAX_SPEED_MPS

_LOG_TOPIC = {"frequency": None}
_FIRMWARE_LOGGING = {
    "enabled": None,
    "default_topics": {name: _LOG_TOPIC for name in ("pose", "scan", "odom", "status")},
    "custom_topics": {ANY: {"frequency": None, "vars": None}},
}
TOP = ("fileversion", "relative", "robots", "robot_types", "all", "safety")
ROBOT_USED = ("uri", "initial_position", "type", "enabled", "firmware_params")
ROBOT_IGNORED = {
    "firmware_logging": _FIRMWARE_LOGGING,
    "reference_frame": None,
    "id": None,  # the id a connection: none object's pose is broadcast with
    "role": None,  # pull request #854
}
TYPE_USED = ("battery", "firmware_params", "connection", "motion_capture")
TYPE_IGNORED = {
    "big_quad": None,
    "firmware_logging": _FIRMWARE_LOGGING,
    "reference_frame": None,
}
# motion_capture: `enabled` (fileversion 1: track with librigidbodytracker; the C++ server also
# reads it for its rate warnings), `tracking` (2 and later: "vendor" or "librigidbodytracker"),
# and the names of a marker and a dynamics configuration of motion_capture.yaml. Each is listed.
MOTION_CAPTURE = ("enabled", "tracking", "marker", "dynamics")
BATTERY = ("voltage_warning", "voltage_critical")
ALL_IGNORED = {
    "firmware_logging": _FIRMWARE_LOGGING,
    "reference_frame": None,
    "broadcasts": {"num_repeats": None, "delay_between_repeats_ms": None},
}
CONNECTIONS = ("crazyflie", "none")
# What an unknown key's message says before the keys it expected.
NOTE = "neither Crazyswarm2 nor we define it here; "


def _type_keys(check: Checker, where: str, t: dict[str, Any], ignored: list[str]) -> None:
    """Check a robot type's keys, listing the ignored ones in ``ignored``."""
    for key, value in t.items():
        if key in TYPE_IGNORED:
            check.shape(f"{where}.{key}", value, TYPE_IGNORED[key])
            ignored.append(f"{where}.{key}")
        elif key == "motion_capture":
            for sub in check.table(f"{where}.motion_capture", value):
                if sub not in MOTION_CAPTURE:
                    raise check.unknown(f"{where}.motion_capture.{sub}", MOTION_CAPTURE)
                ignored.append(f"{where}.motion_capture.{sub}")
        elif key not in TYPE_USED:
            raise check.unknown(f"{where}.{key}", TYPE_USED + tuple(TYPE_IGNORED))


def _types(check: Checker, types: Any, ignored: list[str]) -> dict[str, DroneType]:
    out = {}
    for tname, t in check.table("robot_types", types).items():
        where = f"robot_types.{tname}"
        t = check.table(where, t)
        _type_keys(check, where, t, ignored)
        battery = check.table(f"{where}.battery", t.get("battery"))
        for key in battery:
            if key not in BATTERY:
                raise check.unknown(f"{where}.battery.{key}", BATTERY)
        bw = battery.get("voltage_warning", DEFAULT_BATTERY_WARNING_V)
        bc = battery.get("voltage_critical", DEFAULT_BATTERY_CRITICAL_V)
        check_battery(check, f"{where}.battery", bw, bc, BATTERY)
        connection = t.get("connection", "crazyflie")
        if connection not in CONNECTIONS:
            raise check.fail(
                f"{where}.connection",
                f"expected one of {', '.join(CONNECTIONS)}, got {connection!r}",
            )
        out[tname] = DroneType(
            bw,
            bc,
            flatten(check, where, t.get("firmware_params")),
            DEFAULT_MAX_SPEED_MPS,
            DEFAULT_MAX_ACCEL_MPS2,
            is_crazyflie=connection == "crazyflie",
        )
    return out


def _all_params(check: Checker, all_: Any, ignored: list[str]) -> dict[str, Any]:
    """The ``all`` section's firmware parameters, listing its ignored keys in ``ignored``."""
    all_ = check.table("all", all_)
    for key, value in all_.items():
        if key in ALL_IGNORED:
            check.shape(f"all.{key}", value, ALL_IGNORED[key])
            ignored.append(f"all.{key}")
        elif key != "firmware_params":
            raise check.unknown(f"all.{key}", ("firmware_params", *ALL_IGNORED))
    return flatten(check, "all", all_.get("firmware_params"))


def parse_crazyswarm2(data: dict[str, Any], check: Checker, check_id: IdCheck) -> FleetFile:
    """Crazyswarm2's form, given as a dict; ``check`` says ``NOTE`` of unknown keys."""
    for key in data:
        if key not in TOP:
            raise check.unknown(key, TOP)
    ignored = [key for key in ("fileversion", "relative") if key in data]
    version = data.get("fileversion", 1)
    if not (isinstance(version, int) and not isinstance(version, bool) and version >= 1):
        raise check.fail("fileversion", f"expected an integer >= 1, got {version!r}")

    robots = check.table("robots", data.get("robots"))
    robot_ignored: dict[str, list[str]] = {}

    def check_fields(rid: str, r: dict[str, Any]) -> None:
        found = robot_ignored.setdefault(rid, [])
        for key, value in r.items():
            if key in ROBOT_IGNORED:
                check.shape(f"robots.{rid}.{key}", value, ROBOT_IGNORED[key])
                found.append(f"robots.{rid}.{key}")
            elif key not in ROBOT_USED:
                raise check.unknown(f"robots.{rid}.{key}", ROBOT_USED + tuple(ROBOT_IGNORED))

    type_ignored: list[str] = []
    types = _types(check, data.get("robot_types"), type_ignored)
    all_ignored: list[str] = []
    all_params = _all_params(check, data.get("all"), all_ignored)

    drones, objects = build_drones(check, robots, types, all_params, check_fields, check_id)
    for rid in robot_ignored:
        ignored.extend([f"robots.{rid}"] if rid in objects else robot_ignored[rid])
    return FleetFile(
        source=check.source,
        drones=tuple(drones),
        safety=data.get("safety"),
        ignored=tuple(ignored + type_ignored + all_ignored),
    )
