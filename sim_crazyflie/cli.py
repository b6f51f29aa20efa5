"""``python -m sim_crazyflie``: serve simulated Crazyflies on loopback UDP until SIGINT/SIGTERM.

Vehicles come from ``--vehicle ID=PORT@X,Y,Z`` (repeatable; ``@X,Y,Z`` optional, metres)
and/or ``--fleet FILE``: a TOML fleet file whose ``[robots.<id>]`` tables give
``uri = "udp://127.0.0.1:PORT"``, ``initial_position = [x, y, z]`` and ``enabled``; other
keys (``type``, ``firmware_params``...) and other tables are ignored. Once every socket is
bound the process prints one line ``sim_crazyflie ready: cf1=udp://127.0.0.1:19850 ...``
(and the mocap port) to stdout; on SIGINT or SIGTERM it closes everything and exits 0.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import tomllib
from urllib.parse import urlparse

from sim_crazyflie.config import VehicleConfig
from sim_crazyflie.mocap import DEFAULT_PORT
from sim_crazyflie.server import SimFleet, VehicleSpec


class FleetFileError(ValueError):
    """A fleet file that cannot be simulated; the message names the robot and key."""


def parse_vehicle(text: str) -> VehicleSpec:
    """Parse ``ID=PORT`` or ``ID=PORT@X,Y,Z`` (position in metres)."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected ID=PORT[@X,Y,Z], got {text!r}")
    vid, rest = text.split("=", 1)
    vid = vid.strip()
    if not vid:
        raise argparse.ArgumentTypeError(f"empty vehicle id in {text!r}")
    port_s, _, pos_s = rest.partition("@")
    try:
        port = int(port_s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad port in {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range in {text!r}")
    pos = (0.0, 0.0, 0.0)
    if pos_s:
        try:
            vals = tuple(float(c) for c in pos_s.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"bad position in {text!r}") from None
        if len(vals) != 3 or not all(math.isfinite(c) for c in vals):
            raise argparse.ArgumentTypeError(f"expected X,Y,Z in {text!r}")
        pos = vals
    return VehicleSpec(vid, port, pos)


def load_fleet_file(path: str) -> list[VehicleSpec]:
    """Read the enabled robots of a TOML fleet file as vehicle specs.

    Raises FleetFileError for a robot whose uri is not ``udp://127.0.0.1:PORT`` (or
    localhost), or whose initial_position is not 3 finite numbers.
    """
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise FleetFileError(f"{path}: {e}") from e
    robots = data.get("robots", {})
    if not isinstance(robots, dict):
        raise FleetFileError(f"{path}: [robots] must be a table")
    specs = []
    for rid, r in robots.items():
        if not isinstance(r, dict):
            raise FleetFileError(f"{path}: robots.{rid} must be a table")
        if r.get("enabled", True) is False:
            continue
        uri = r.get("uri")
        u = urlparse(uri) if isinstance(uri, str) else None
        if (
            u is None
            or u.scheme != "udp"
            or u.hostname not in ("127.0.0.1", "localhost")
            or u.port is None
        ):
            raise FleetFileError(
                f"{path}: robots.{rid}.uri: the simulator serves udp://127.0.0.1:PORT only, "
                f"got {uri!r}"
            )
        pos = r.get("initial_position", [0.0, 0.0, 0.0])
        try:
            pos_t = tuple(float(c) for c in pos)
        except (TypeError, ValueError):
            pos_t = ()
        if len(pos_t) != 3 or not all(math.isfinite(c) for c in pos_t):
            raise FleetFileError(f"{path}: robots.{rid}.initial_position: expected [x, y, z]")
        specs.append(VehicleSpec(str(rid), u.port, pos_t))
    return specs


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sim_crazyflie``."""
    p = argparse.ArgumentParser(
        prog="python -m sim_crazyflie",
        description="Simulated Crazyflies that cflib's udp:// driver talks to.",
    )
    p.add_argument(
        "--vehicle",
        action="append",
        type=parse_vehicle,
        default=[],
        metavar="ID=PORT[@X,Y,Z]",
        help="a vehicle (repeatable); position in m",
    )
    p.add_argument("--fleet", metavar="FILE", help="TOML fleet file ([robots.<id>] tables)")
    p.add_argument(
        "--mocap-port",
        type=int,
        default=DEFAULT_PORT,
        help=f"UDP port for mocap subscribers (default {DEFAULT_PORT}; -1: off)",
    )
    p.add_argument("--mocap-rate", type=float, default=120.0, help="mocap frames per s")
    p.add_argument("--events", metavar="FILE", help="append events as JSON lines to FILE")
    p.add_argument("--rate", type=float, default=200.0, help="step rate [Hz], 100..500")
    p.add_argument("--seed", type=int, default=0, help="random seed (estimate drift, trim)")
    p.add_argument("--max-speed", type=float, default=None, help="speed limit xy [m/s]")
    p.add_argument("--max-speed-z", type=float, default=None, help="speed limit z [m/s]")
    p.add_argument("--max-accel", type=float, default=None, help="accel limit xy [m/s^2]")
    p.add_argument(
        "--battery-drain-scale",
        type=float,
        default=1.0,
        help="battery drains this many times faster than a real one",
    )
    p.add_argument(
        "--require-arming",
        action="store_true",
        help="no auto-arming (CONFIG_MOTORS_REQUIRE_ARMING, e.g. CF2.1 Brushless)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the simulator until SIGINT/SIGTERM; returns the exit status (0 on a clean stop,
    2 on bad arguments or a port already in use)."""
    args = build_parser().parse_args(argv)
    specs: list[VehicleSpec] = list(args.vehicle)
    if args.fleet:
        try:
            specs += load_fleet_file(args.fleet)
        except FleetFileError as e:
            print(f"sim_crazyflie: {e}", file=sys.stderr)
            return 2
    if not specs:
        print("sim_crazyflie: no vehicles (use --vehicle or --fleet)", file=sys.stderr)
        return 2
    cfg = VehicleConfig(
        battery_drain_scale=args.battery_drain_scale, auto_arm=not args.require_arming
    )
    if args.max_speed is not None:
        cfg.max_speed_xy = args.max_speed
    if args.max_speed_z is not None:
        cfg.max_speed_z = args.max_speed_z
    if args.max_accel is not None:
        cfg.max_accel_xy = args.max_accel
    try:
        fleet = SimFleet(
            specs,
            rate_hz=args.rate,
            seed=args.seed,
            config=cfg,
            mocap_port=None if args.mocap_port < 0 else args.mocap_port,
            mocap_rate_hz=args.mocap_rate,
            events_path=args.events,
        )
        fleet.start()
    except (OSError, ValueError) as e:
        print(f"sim_crazyflie: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        uris = " ".join(f"{k}={u}" for k, u in fleet.uris.items())
        mocap = f" mocap=udp://127.0.0.1:{fleet.mocap_port}" if fleet.mocap_port else ""
        print(f"sim_crazyflie ready: {uris}{mocap}", flush=True)
        while not stop.wait(0.5):
            if not fleet.running:
                print(
                    "sim_crazyflie: the simulator thread died:\n" + "\n".join(fleet.errors),
                    file=sys.stderr,
                )
                return 1
    finally:
        fleet.stop()
        for s, h in old.items():
            signal.signal(s, h)
    return 0
