"""Fleet files: which Crazyflies fly, on which links, with which parameters, read once for the
flight layer (`deploy.fleet`) and the world's motion capture (`sim_world.mocap_config`).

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
``big_quad``, ...) is listed in `FleetFile.ignored`. A key neither Crazyswarm2 nor we define is
an error. See docs/crazyswarm2.md.

Firmware parameters are layered all -> type -> robot (a robot's value wins). Every error names
the file, the drone and the field. A robot's name must be a valid agent id: the caller passes
the bus's rule (``check_id=bus_schemas.ids.validate_agent_id``), so that this package imports
nothing of the project's but `ibr_limits`. PyYAML (the ``deploy`` extra) is imported when a
YAML file is read.
"""

from fleetfile.checks import ANY, Checker, is_finite, is_number
from fleetfile.drones import (
    DEFAULT_BATTERY_CRITICAL_V,
    DEFAULT_BATTERY_WARNING_V,
    DYNAMICS_FIELDS,
    URI_SCHEMES,
    IdCheck,
)
from fleetfile.model import DroneConfig, FleetError, FleetFile
from fleetfile.read import is_crazyswarm2, load_fleet_file, parse_fleet_file, read_fleet_data
from fleetfile.yaml12 import load_yaml

__all__ = [
    "ANY",
    "DEFAULT_BATTERY_CRITICAL_V",
    "DEFAULT_BATTERY_WARNING_V",
    "DYNAMICS_FIELDS",
    "URI_SCHEMES",
    "Checker",
    "DroneConfig",
    "FleetError",
    "FleetFile",
    "IdCheck",
    "is_crazyswarm2",
    "is_finite",
    "is_number",
    "load_fleet_file",
    "load_yaml",
    "parse_fleet_file",
    "read_fleet_data",
]
