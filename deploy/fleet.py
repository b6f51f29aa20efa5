"""The flight layer's fleet: a fleet file's drones (`fleetfile`, which reads both forms, our
TOML and Crazyswarm2's ``crazyflies.yaml``) with the safety thresholds of its ``safety`` section
(`deploy.safety.SafetyConfig`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bus_schemas.ids import validate_agent_id
from deploy.safety import SafetyConfig
from fleetfile import (
    DroneConfig,
    FleetError,
    FleetFile,
    load_fleet_file,
    load_yaml,
    parse_fleet_file,
    read_fleet_data,
)
from ibr_limits import DEFAULT_MAX_ACCEL_MPS2, DEFAULT_MAX_SPEED_MPS

__all__ = [
    "DEFAULT_MAX_ACCEL_MPS2",
    "DEFAULT_MAX_SPEED_MPS",
    "DroneConfig",
    "Fleet",
    "FleetError",
    "load_fleet",
    "load_yaml",
    "parse_fleet",
    "read_fleet_data",
]


@dataclass(frozen=True)
class Fleet:
    """A validated fleet. ``ignored``: the dotted paths of the keys of a Crazyswarm2 file that
    Crazyswarm2 defines and we do not use (`fleetfile.FleetFile.ignored`; empty for our TOML)."""

    source: str
    drones: tuple[DroneConfig, ...]
    safety: SafetyConfig
    ignored: tuple[str, ...] = ()

    @property
    def enabled(self) -> list[DroneConfig]:
        return [d for d in self.drones if d.enabled]


def _safety(source: str, s: Any) -> SafetyConfig:
    if s is not None and not isinstance(s, dict):
        raise FleetError(f"{source}: safety: expected a table of thresholds, got {s!r}")
    try:
        return SafetyConfig(**(s or {}))
    except (TypeError, ValueError) as e:
        raise FleetError(f"{source}: safety: {e}") from None


def _fleet(file: FleetFile) -> Fleet:
    return Fleet(file.source, file.drones, _safety(file.source, file.safety), file.ignored)


def parse_fleet(data: dict[str, Any], source: str, *, crazyswarm2: bool = False) -> Fleet:
    """Validate a fleet given as a dict: our form (strict), or with ``crazyswarm2`` the form of
    Crazyswarm2's ``crazyflies.yaml`` (`fleetfile`).

    Raises:
        FleetError: naming ``source``, the dotted key and what it held.
    """
    return _fleet(
        parse_fleet_file(data, source, check_id=validate_agent_id, crazyswarm2=crazyswarm2)
    )


def load_fleet(path: str | Path) -> Fleet:
    """Load a fleet file: Crazyswarm2's ``crazyflies.yaml`` (``*.yaml``/``*.yml``), else our
    TOML.

    Raises:
        FleetError: the file cannot be read, parsed or validated; names the file and the key.
    """
    return _fleet(load_fleet_file(path, check_id=validate_agent_id))
