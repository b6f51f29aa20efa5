"""Simulated Crazyflies that the unchanged cflib stack talks to over ``udp://127.0.0.1:PORT``.

* `sim_crazyflie.vehicle` — one vehicle, socket-free: the firmware's modules, each in a file
  named after its firmware counterpart (`commander`, `crtp_commander_high_level` with
  `pptraj`, `supervisor` with `supervisor_state_machine`, `estimator`, `controller`, `pm`),
  around the simulated body (`physics`), stepped in the stabilizer loop's order.
* `sim_crazyflie.crtp` — the CRTP endpoint: each port served by the module named after the
  firmware's service (`crtpservice`, `platformservice`, `param_logic`, `log`, `crtp_mem`,
  `crtp_commander` with `crtp_commander_generic`, `crtp_commander_high_level`,
  `crtp_localization_service`, `crtp_supervisor`).
* `sim_crazyflie.server` — `SimFleet`: N vehicles on one background thread.
* `sim_crazyflie.mocap` — true poses out over UDP and `SitlMocapClient` to read them.
* ``python -m sim_crazyflie`` — the same as a process (`sim_crazyflie.cli.main`).
"""

from sim_crazyflie.config import VehicleConfig
from sim_crazyflie.mocap import SitlMocapClient
from sim_crazyflie.server import SimFleet, VehicleSpec
from sim_crazyflie.setpoint import Setpoint
from sim_crazyflie.vehicle import Vehicle

__all__ = ["Setpoint", "SimFleet", "SitlMocapClient", "Vehicle", "VehicleConfig", "VehicleSpec"]
