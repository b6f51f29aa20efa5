"""Simulated Crazyflies that the unchanged cflib stack talks to over ``udp://127.0.0.1:PORT``.

* `sim_crazyflie.vehicle` — one vehicle, socket-free: dynamics, estimator, commander
  priorities and watchdogs, supervisor, high-level commander, battery.
* `sim_crazyflie.crtp` — CRTP decoding and the firmware's answers (link, platform, log and
  param TOCs, logging, commanders, localization, supervisor).
* `sim_crazyflie.server` — `SimFleet`: N vehicles on one background thread.
* `sim_crazyflie.mocap` — true poses out over UDP and `SitlMocapClient` to read them.
* ``python -m sim_crazyflie`` — the same as a process (`sim_crazyflie.cli.main`).
"""

from sim_crazyflie.mocap import SitlMocapClient
from sim_crazyflie.server import SimFleet, VehicleSpec
from sim_crazyflie.vehicle import Setpoint, Vehicle, VehicleConfig

__all__ = ["Setpoint", "SimFleet", "SitlMocapClient", "Vehicle", "VehicleConfig", "VehicleSpec"]
