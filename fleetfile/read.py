"""A fleet file from disk: its suffix says which form it is in."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from fleetfile.checks import Checker
from fleetfile.crazyswarm2 import NOTE, parse_crazyswarm2
from fleetfile.drones import IdCheck
from fleetfile.model import FleetError, FleetFile
from fleetfile.ours import parse_ours
from fleetfile.yaml12 import load_yaml

YAML_SUFFIXES = (".yaml", ".yml")


def is_crazyswarm2(path: str | Path) -> bool:
    """Whether ``path`` names a Crazyswarm2 ``crazyflies.yaml`` (by its suffix) or our TOML."""
    return Path(path).suffix in YAML_SUFFIXES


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
    if is_crazyswarm2(path):
        import yaml  # the deploy extra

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


def parse_fleet_file(
    data: dict[str, Any], source: str, *, check_id: IdCheck, crazyswarm2: bool = False
) -> FleetFile:
    """Validate a fleet given as a dict: our form (strict), or with ``crazyswarm2`` the form of
    Crazyswarm2's ``crazyflies.yaml`` (see `fleetfile`). ``check_id`` raises a `ValueError` for a
    robot name that is no valid agent id (`bus_schemas.ids.validate_agent_id`). The ``safety``
    section is passed on as it stands.

    Raises:
        FleetError: naming ``source``, the dotted key and what it held.
    """
    check = Checker(source, FleetError, NOTE)
    parse = parse_crazyswarm2 if crazyswarm2 else parse_ours
    return parse(data, check, check_id)


def load_fleet_file(path: str | Path, *, check_id: IdCheck) -> FleetFile:
    """Load a fleet file: Crazyswarm2's ``crazyflies.yaml`` (``*.yaml``/``*.yml``), else our TOML;
    ``check_id`` as `parse_fleet_file`.

    Raises:
        FleetError: the file cannot be read, parsed or validated; names the file and the key.
    """
    data = read_fleet_data(path)
    return parse_fleet_file(data, str(path), check_id=check_id, crazyswarm2=is_crazyswarm2(path))
