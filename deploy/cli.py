"""`deploy`: bind agents to Crazyflies.

    deploy check fleet.toml                 # validate, show the plan, try each link briefly
    deploy fly fleet.toml --scenario S      # fly the enabled drones from their agents' plans

`fly` takes the drones' poses from the world state on the bus (a `sim-world` relaying motion
capture, or simulating), forwards each pose to its drone as an external position, streams
setpoints from the plans, and answers e-stops on ``ibr/deploy/cmd`` (which `coordinator estop
--all` reaches). `--allow-partial` flies without drones that fail to connect; without it a
failure aborts and closes every opened link. Exit codes: 0 done, 1 a link or the bus failed,
2 bad input.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections.abc import Sequence

import numpy as np

from bus_schemas import keys
from bus_schemas.process import (
    BadMessages,
    WorldMapUnavailableError,
    answer_command,
    fetch_world_map,
    liveliness_change,
    plan_from_sample,
    stop_on_signals,
)
from bus_schemas.session import BusConfigError, add_bus_arguments, bus_from_args, open_session
from deploy.bridge import Bridge, LinkError, LinkFactory, cflib_factory, connect_fleet
from deploy.fleet import Fleet, FleetError, load_fleet

log = logging.getLogger("deploy")
START_WAIT_S = 15.0  # for every drone's first pose and plan before take-off


def check(fleet: Fleet, timeout_s: float) -> int:
    """Print what `fly` would do and try each enabled link; 0 if every link answered."""
    print(f"{fleet.source}: {len(fleet.drones)} drones, {len(fleet.enabled)} enabled")
    s = fleet.safety
    print(
        f"  take off to {s.takeoff_height_m} m in {s.takeoff_duration_s} s; "
        f"setpoints at {s.setpoint_rate_hz} Hz;"
        f" hover after {s.plan_stale_hover_s} s without a plan, land after {s.plan_stale_land_s} s;"
        f" land {s.tracking_lost_s} s after losing tracking; "
        f"e-stop {s.geofence_margin_m} m outside the bounds"
    )
    failed = 0
    for d in fleet.drones:
        if not d.enabled:
            print(f"  {d.id:<8} {d.uri:<32} disabled")
            continue
        t0 = time.monotonic()
        try:
            link = cflib_factory(d, timeout_s)
        except Exception as e:  # every failure is reported per drone
            failed += 1
            print(f"  {d.id:<8} {d.uri:<32} FAILED after {time.monotonic() - t0:.1f} s: {e}")
            continue
        link.close()
        print(
            f"  {d.id:<8} {d.uri:<32} ok ({time.monotonic() - t0:.1f} s), "
            f"{len(d.params)} parameters to set"
        )
    return 1 if failed else 0


def fly(
    fleet: Fleet,
    bus,
    allow_partial: bool,
    stop: threading.Event,
    factory: LinkFactory = cflib_factory,
) -> int:
    """Connect, take off, fly from the plans until ``stop``, land, close the links."""
    links, _ = connect_fleet(fleet, factory, allow_partial=allow_partial)
    bad = BadMessages(log)
    with open_session(bus) as session:
        try:
            world = fetch_world_map(session, timeout_s=5.0, bad=bad, log=log, who="deploy")
        except WorldMapUnavailableError as e:
            for link in links.values():
                link.close()
            print(f"deploy: error: {e}", file=sys.stderr)
            return 1
        bridge = Bridge(fleet, links, world.bounds)

        def on_state(sample) -> None:
            from bus_schemas.messages import SchemaError, WorldState, decode

            try:
                st = decode(sample.payload.to_bytes(), WorldState, key=keys.WORLD_STATE)
            except SchemaError as e:
                bad.add(e.kind, "world", str(e))
                return
            now = time.monotonic()
            for dr in st.drones:
                if dr.tracked:  # a lost track is no pose: the safety supervisor lands the drone
                    bridge.on_pose(dr.id, np.array(dr.position), now)

        def on_plan(sample) -> None:
            plan = plan_from_sample(sample, world.horizon_steps, bad)
            if plan is not None:
                bridge.on_plan(
                    plan.agent_id,
                    plan.positions.to_numpy("positions", (world.horizon_steps, 3)),
                    plan.dt_s,
                    time.monotonic(),
                )

        def on_alive(sample) -> None:
            change = liveliness_change(sample)
            if change is not None:
                bridge.on_alive(change[0], change[1], time.monotonic())

        def deploy_command(cmd):
            from bus_schemas.messages import CommandAck

            if cmd.kind == "estop":
                bridge.on_estop()
            elif cmd.kind == "land":
                bridge.land_all(time.monotonic())
            else:
                return CommandAck(
                    cmd_id=cmd.cmd_id,
                    agent_id="deploy",
                    ok=False,
                    message=f"deploy takes estop and land, not {cmd.kind}",
                )
            return CommandAck(cmd_id=cmd.cmd_id, agent_id="deploy", ok=True, message="done")

        def on_cmd(query) -> None:
            answer_command(query, keys.DEPLOY_CMD, "deploy", bad, deploy_command)

        session.declare_subscriber(keys.WORLD_STATE, on_state)
        session.declare_subscriber(keys.ALL_PLANS, on_plan)
        session.liveliness().declare_subscriber(keys.ALL_ALIVE, on_alive, history=True)
        session.declare_queryable(keys.DEPLOY_CMD, on_cmd)
        status_pub = session.declare_publisher(keys.DEPLOY_STATUS)
        token = session.liveliness().declare_token(keys.DEPLOY_ALIVE)  # tells status to wait for us

        def publish_status() -> None:
            from bus_schemas.messages import DeployStatus, DroneTelemetry, encode

            while not stop.wait(0.5):
                drones = [DroneTelemetry(**d) for d in bridge.status()]
                status_pub.put(encode(DeployStatus(stamp_ns=time.time_ns(), drones=drones)))

        threading.Thread(target=publish_status, name="deploy-status", daemon=True).start()
        t_end = time.monotonic() + START_WAIT_S
        while bridge.missing_inputs() and time.monotonic() < t_end and not stop.is_set():
            stop.wait(0.05)
        missing = bridge.missing_inputs()
        if missing:
            log.error("no pose or plan for %s after %.0f s: not taking off", missing, START_WAIT_S)
            for link in links.values():
                link.close()
            token.undeclare()
            return 1
        bridge.takeoff(time.monotonic())
        bridge.run(stop)
        token.undeclare()
        time.sleep(fleet.safety.land_duration_s)
        for link in links.values():
            link.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `deploy` console script."""
    p = argparse.ArgumentParser(
        prog="deploy", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("check", help="validate a fleet file and try each link")
    c.add_argument("fleet", help="fleet TOML or Crazyswarm2 crazyflies.yaml")
    c.add_argument("--timeout-s", type=float, default=2.0, help="per-link timeout")
    f = sub.add_parser("fly", help="fly the fleet from the agents' plans")
    f.add_argument("fleet")
    f.add_argument(
        "--allow-partial", action="store_true", help="fly without drones that fail to connect"
    )
    add_bus_arguments(f)
    args = p.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    logging.getLogger("cflib").setLevel(logging.CRITICAL)  # its errors reach us as exceptions
    try:
        fleet = load_fleet(args.fleet)
        if args.command == "check":
            return check(fleet, args.timeout_s)
        with stop_on_signals() as stop:
            return fly(fleet, bus_from_args(args), args.allow_partial, stop)
    except (FleetError, BusConfigError) as e:
        print(f"deploy: error: {e}", file=sys.stderr)
        return 2
    except LinkError as e:
        print(f"deploy: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
