"""`deploy`: bind agents to Crazyflies.

    deploy check fleet.toml                 # validate, show the plan, try each link briefly
    deploy fly fleet.toml                   # fly the enabled drones from their agents' plans

`fly` waits for the world (``--map-timeout-s``, saying what it waits for), takes the drones'
poses from the world state on the bus (a `sim-world` relaying motion capture, or simulating),
forwards each pose to its drone as an external position, streams setpoints from the plans, and
answers ``estop`` and ``land`` for one drone or all on ``ibr/deploy/cmd`` (where `coordinator
estop` sends first). It ends by itself once every drone has landed or stopped (the world's end
lands them all), prints a per-drone summary (``--summary FILE``: the same as JSON), and on any
error or signal lands every drone before it closes the links. At start every drone is asked at
once for its radio, firmware, battery and link (`deploy.startup`): one that does not answer is
left out with a line saying why and the rest fly; `--require-all` flies none unless all answer.
SIGUSR1, SIGQUIT (Ctrl-\\) or the key e (on a terminal) e-stops every drone through its link,
with no bus (`deploy.estop_local`). Exit codes: 0 the flight ran (read the summary), 1 the
world, the links or the bus failed or no drone took off, 2 bad input.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro
import zenoh

from bus_schemas import keys
from bus_schemas.commands import ESTOP, LAND
from bus_schemas.messages import (
    Command,
    CommandAck,
    DeployStatus,
    DroneTelemetry,
    SchemaError,
    WorldState,
    decode,
    encode,
)
from deploy.bridge import Bridge
from deploy.estop_local import LocalEstop, estop_links
from deploy.fleet import Fleet, FleetError, load_fleet
from deploy.link import LinkError, LinkFactory, cflib_factory, close_links
from deploy.preflight import ESTIMATORS, KALMAN, run_preflight
from deploy.startup import MOCAP_HZ, LinkPings, Startup, budget_report, start_fleet
from runtime.poses import FreshPoses, StateOrder
from runtime.process import (
    BadMessages,
    Receiver,
    WorldMapUnavailableError,
    answer_command,
    fetch_world_map,
    guarded,
    liveliness_change,
    plan_from_sample,
    stop_on_signals,
)
from runtime.session import PROCESS_BUS_WAIT_S, BusConfigError, BusFlags, BusFlagsArg, open_session
from runtime.supervision import Supervisor

log = logging.getLogger("deploy")
EXIT_INTERRUPTED = 130  # stopped by a signal, every drone landed
START_WAIT_S = 60.0  # for every drone's first pose and plan before take-off (the world's wait)
MAP_WAIT_S = 60.0  # for the world, which a team started together may bring up after us


def check(fleet: Fleet, timeout_s: float, mocap_hz: float = MOCAP_HZ) -> int:
    """Print what `fly` would do, ask every enabled drone at once for its answers (radio,
    firmware, battery, link: `deploy.startup`) and each radio's packet budget against its
    drones' need; 0 if every enabled drone answered."""
    print(f"{fleet.source}: {len(fleet.drones)} drones, {len(fleet.enabled)} enabled")
    if fleet.ignored:
        print(f"  ignored (Crazyswarm2 only): {', '.join(fleet.ignored)}")
    s = fleet.safety
    print(
        f"  take off to {s.takeoff_height_m} m in {s.takeoff_duration_s} s; "
        f"setpoints at {s.setpoint_rate_hz} Hz;"
        f" hover after {s.plan_stale_hover_s} s without a plan, land after {s.plan_stale_land_s} s;"
        f" land {s.tracking_lost_s} s after losing tracking; "
        f"e-stop {s.geofence_margin_m} m outside the bounds"
    )
    started = start_fleet(fleet, cflib_factory, require_all=False, link_timeout_s=timeout_s)
    try:
        for d in fleet.drones:
            if not d.enabled:
                print(f"  {d.id:<8} {d.uri:<32} disabled")
                continue
            line = started.answers[d.id].describe()
            if d.id in started.links:
                line += f"; {len(d.params)} parameters to set; "
                line += _estimator_note(started.links[d.id])
            print(line)
    finally:
        close_links(started.links.values())
    lines, warnings = budget_report(fleet.enabled, mocap_hz, s.setpoint_rate_hz)
    print(f"  radios (motion capture at {mocap_hz:g} Hz, setpoints at {s.setpoint_rate_hz:g} Hz):")
    print("\n".join(lines))
    for w in warnings:
        print(f"  WARNING: {w}")
    return 1 if started.left_out else 0


def _estimator_note(link) -> str:
    """The estimator the drone runs, and what `fly`'s pre-flight will say of it."""
    try:
        got = int(float(link.cf.param.get_value("stabilizer.estimator", timeout=1.0)))
    except Exception as e:  # an old firmware, a table without it: say so, check goes on
        return f"stabilizer.estimator unknown ({e})"
    note = f"stabilizer.estimator {got} ({ESTIMATORS.get(got, 'unknown')})"
    if got != KALMAN and link.cfg.params.get("stabilizer.estimator") != KALMAN:
        note += ": fly refuses it, set stabilizer.estimator = 2 in the fleet file"
    return note


class FlightBus:
    """The bridge's side of the bus: poses, plans and liveliness in, commands answered, the
    deploy status out. Every callback is guarded: a bad message is counted, an error logged, and
    Zenoh's threads never see an exception."""

    def __init__(
        self,
        session,
        bridge: Bridge,
        horizon: int,
        bad: BadMessages,
        *,
        left_out: list[dict] | None = None,
    ) -> None:
        """``left_out``: status rows of the drones left out at start (`Startup.status_rows`),
        published beside the flown ones."""
        self.bridge, self.horizon, self.bad = bridge, horizon, bad
        self.left_out = [DroneTelemetry(**row) for row in left_out or []]
        self.order = StateOrder(max_age_s=bridge.safety.tracking_lost_s)
        self.poses = FreshPoses(max_age_s=bridge.safety.tracking_lost_s)
        # The newest world state only (a ring of one, drained by a thread of its own): a
        # callback's queue grows whenever this process is busier than the world's 100 Hz (twenty
        # links' cflib threads share its interpreter), and every pose then arrives hundreds of
        # milliseconds old, is refused as stale and the drones land for lost tracking.
        ring = session.declare_subscriber(keys.WORLD_STATE, zenoh.handlers.RingChannel(1))
        self.states = Receiver(ring, self.on_state, log, "deploy-states")
        self.states.start()
        self._subs = [
            ring,
            session.declare_subscriber(
                keys.ALL_PLANS, guarded(self.on_plan, log, "deploy on_plan")
            ),
            session.liveliness().declare_subscriber(
                keys.ALL_ALIVE, guarded(self.on_alive, log, "deploy on_alive"), history=True
            ),
            session.declare_queryable(keys.DEPLOY_CMD, guarded(self.on_cmd, log, "deploy on_cmd")),
        ]
        self.status_pub = session.declare_publisher(
            keys.DEPLOY_STATUS, congestion_control=zenoh.CongestionControl.DROP
        )
        self.token = session.liveliness().declare_token(keys.DEPLOY_ALIVE)
        self._done = threading.Event()
        self._answering = threading.Lock()
        self._status = threading.Thread(target=self._publish_status, name="deploy-status")
        self._status.start()

    def on_state(self, sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), WorldState, key=keys.WORLD_STATE)
        except SchemaError as e:
            self.bad.add(e.kind, "world", str(e))
            return
        why = self.order.check(st.epoch, st.seq, st.stamp_ns, time.time_ns())
        if why:  # counted in the deploy status; a restart (a new epoch) is followed
            return
        now, now_ns = time.monotonic(), time.time_ns()
        self.bridge.on_tick(st.tick)
        for dr in st.drones:
            if not dr.tracked:  # a lost track is no pose: the safety supervisor lands the drone
                continue
            # A pose's capture time (in sim mode, where there is none, the state's): a pose
            # whose stamp did not move on is one the bridge has, not a fresh one.
            stamp_ns = dr.pose_stamp_ns if st.mode == "mocap" else st.stamp_ns
            taken = self.poses.fresh(dr.id, stamp_ns, now, now_ns)
            if taken is not None and self.bridge.on_pose(
                dr.id, np.array(dr.position), taken, dr.quaternion
            ):
                self.poses.take(dr.id, stamp_ns)
        if st.done:
            self.bridge.on_world_done(st.reason)

    def on_plan(self, sample) -> None:
        """A plan: decoded (a bad one counted), its timing put on this process's clock, then
        checked and taken by the bridge (`Bridge.on_plan`, which refuses and counts a plan
        that cannot be flown). The sender's clock is not trusted: a plan published or planned
        in the future beyond ``plan_future_s`` is refused here or there, and counted."""
        plan = plan_from_sample(sample, self.horizon, self.bad)
        if plan is None:
            return
        now, wall_ns = time.monotonic(), time.time_ns()
        ahead_s = (plan.stamp_ns - wall_ns) / 1e9 if plan.stamp_ns else 0.0
        if ahead_s > self.bridge.safety.plan_future_s:
            self.bridge.refuse_plan(
                plan.agent_id, "plan-future", f"published {ahead_s:.3g} s in the future"
            )
            return
        # The plan starts where and when its world state was: its wall-clock stamp, on this
        # process's monotonic clock (one host, or hosts whose clocks agree); the bridge bounds
        # it (`deploy.plans.plan_start`).
        start = now - (wall_ns - plan.state_stamp_ns) / 1e9 if plan.state_stamp_ns else None
        self.bridge.on_plan(
            plan.agent_id,
            plan.positions.to_numpy("positions", (self.horizon, 3)),
            plan.dt_s,
            now,
            origin=None if plan.origin is None else np.array(plan.origin),
            start=start,
        )

    def on_alive(self, sample) -> None:
        change = liveliness_change(sample)
        if change is not None:
            self.bridge.on_alive(change[0], change[1], time.monotonic())

    def on_cmd(self, query) -> None:
        with self._answering:  # `close` waits for an ack under way (an e-stop's read-back)
            answer_command(query, keys.DEPLOY_CMD, "deploy", self.bad, self.command)

    def command(self, cmd: Command) -> CommandAck:
        if cmd.kind == ESTOP:
            hit = self.bridge.on_estop(cmd.target)
            return CommandAck(
                cmd_id=cmd.cmd_id,
                agent_id="deploy",
                ok=True,
                message=self._estop_message(hit, cmd.target),
            )
        elif cmd.kind == LAND:
            hit = self.bridge.on_land(cmd.target)
            what = "landing"
        else:
            return CommandAck(
                cmd_id=cmd.cmd_id,
                agent_id="deploy",
                ok=False,
                message=f"deploy takes estop and land, not {cmd.kind}",
            )
        message = f"{what}: {', '.join(hit)}" if hit else f"no drone {cmd.target!r} is flying"
        return CommandAck(cmd_id=cmd.cmd_id, agent_id="deploy", ok=True, message=message)

    def _estop_message(self, hit: list[str], target: str) -> str:
        """The e-stop's answer: "motors off" only for the drones whose own supervisor says so
        (locked, read back within half a second), "sent" for the others."""
        if not hit:
            return f"no drone {target!r} is flying"
        confirmed = self.bridge.estop_acknowledged(hit)
        off = [k for k in hit if confirmed[k]]
        sent = [k for k in hit if not confirmed[k]]
        parts = [f"motors off: {', '.join(off)} (its supervisor says locked)"] if off else []
        if sent:
            parts.append(f"e-stop sent: {', '.join(sent)} (not confirmed by the drone)")
        return "; ".join(parts)

    def _publish_status(self) -> None:
        while not self._done.wait(0.5):
            drones = [DroneTelemetry(**d) for d in self.bridge.status()] + self.left_out
            msg = DeployStatus(
                stamp_ns=time.time_ns(),
                drones=drones,
                stale_states=self.order.stale,
                out_of_order_states=self.order.out_of_order + self.order.foreign,
                world_restarts=self.order.restarts,
            )
            self.status_pub.put(encode(msg))

    def close(self) -> None:
        """Stop publishing and give up the token (before the session closes)."""
        self._done.set()
        self._status.join(timeout=2.0)
        if self._answering.acquire(timeout=2.0):  # an e-stop that ended the flight is answered
            self._answering.release()
        self.token.undeclare()


def format_flight(summary: dict[str, dict]) -> str:
    """The per-drone flight summary as a table for people."""
    lines = [
        f"{'drone':<8} {'took off':>8} {'final':<8} {'rate':>7} {'max err':>8}  reason",
    ]
    for k, f in summary.items():
        lines.append(
            f"{k:<8} {'yes' if f['took_off'] else 'no':>8} {f['final_phase']:<8} "
            f"{f['setpoint_rate_hz']:>5.1f}Hz {f['max_tracking_error_m']:>7.2f}m  "
            f"{f['error'] or f['reason']}"
        )
    return "\n".join(lines)


def fly(
    fleet: Fleet,
    bus,
    require_all: bool,
    stop: threading.Event,
    factory: LinkFactory = cflib_factory,
    *,
    map_timeout_s: float = MAP_WAIT_S,
    summary_path: Path | None = None,
    preflight: Callable[..., None] | None = run_preflight,
    start_timeout_s: float = START_WAIT_S,
    mocap_hz: float = MOCAP_HZ,
) -> int:
    """Wait for the world, connect and ask every drone for its answers (`deploy.startup`: the
    drones that do not answer are left out, or with ``require_all`` none flies), run each
    drone's ``preflight`` (`deploy.preflight`; None only writes the parameters), take off, fly
    from the plans until every drone is down (or ``stop``), land, close the links; print the
    per-drone summary (the drones left out with why). The local e-stop (`deploy.estop_local`)
    is armed throughout.

    Returns:
        0 when the flight ran (read the summary for each drone), 1 when the world never came,
        no drone (or, with ``require_all``, not every drone) answered, or the drones never got
        a pose and a plan to take off with.
    """
    bad = BadMessages(log)
    target = _EstopTarget(stop)
    flight_bus: FlightBus | None = None
    with (
        _JoinStates(lambda: flight_bus),
        LocalEstop(target.trigger),
        open_session(bus, wait_s=PROCESS_BUS_WAIT_S, log=log, stop=stop) as session,
    ):
        supervisor = Supervisor(session, stop, log, who="deploy")  # a lost bus lands the drones
        supervisor.start()
        try:
            try:
                world = fetch_world_map(
                    session, timeout_s=map_timeout_s, stop=stop, bad=bad, log=log, who="deploy"
                )
            except WorldMapUnavailableError as e:
                if stop.is_set():
                    return 0
                print(f"deploy: error: {e}", file=sys.stderr)
                return 1
            started = start_fleet(fleet, factory, require_all=require_all)
            _say_startup(fleet, started, mocap_hz)
            if not started.links:
                print("deploy: error: no drone answered: nothing flies", file=sys.stderr)
                return 1
            with (
                LinkPings(started.links.values()),  # before and after the bridge's links
                Bridge(  # lands, then closes, on any exit
                    fleet,
                    started.links,
                    world.bounds,
                    preflight=preflight,
                    plan_dt_s=world.dt_s,
                    on_bad=bad.add,
                    mocap_hz=mocap_hz,
                ) as bridge,
            ):
                _wait_for_team(bridge, start_timeout_s)
                target.bridge = bridge
                flight_bus = FlightBus(
                    session, bridge, world.horizon_steps, bad, left_out=started.status_rows()
                )
                try:
                    code = _flight(bridge, stop, start_timeout_s)
                finally:
                    bridge.finish()
                    flight_bus.close()
        finally:
            supervisor.close()
        summary = _in_fleet_order(fleet, {**bridge.summary(), **started.left_out_rows()})
    print(format_flight(summary))
    if summary_path is not None:
        _write_summary(summary_path, summary, flight_bus.order, bad)
    return code


def _wait_for_team(bridge: Bridge, start_timeout_s: float) -> None:
    """A drone's first pose in its pre-flight may wait for the whole team's warm-up, as the
    flight does (``--start-timeout-s``)."""
    cfg = bridge.preflight_config
    bridge.preflight_config = replace(cfg, pose_timeout_s=max(cfg.pose_timeout_s, start_timeout_s))


class _JoinStates:
    """Joins the flight bus's state receiver once the session has closed (which ends it): a
    thread still in a Zenoh ``recv`` when the interpreter exits aborts the process."""

    def __init__(self, flight_bus: Callable[[], FlightBus | None]) -> None:
        self._flight_bus = flight_bus

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        fb = self._flight_bus()
        if fb is not None:
            fb.states.join(timeout=2.0)


class _EstopTarget:
    """What the local e-stop stops: every linked drone once the bridge flies them (each link's
    e-stop at once, `estop_links`, then the bridge marks them stopped); before that, the
    start-up itself (nothing takes off)."""

    def __init__(self, stop: threading.Event) -> None:
        self.stop = stop
        self.bridge: Bridge | None = None

    def trigger(self, why: str) -> None:
        bridge = self.bridge
        if bridge is None:
            log.error("%s before any drone flies: the start-up ends, nothing takes off", why)
            self.stop.set()
            return
        failed = estop_links({k: d.link.estop for k, d in bridge.drones.items()})
        for k, e in failed.items():
            log.error("%s: local e-stop not sent: %s (the firmware's watchdog remains)", k, e)
        with bridge.lock:
            for d in bridge.drones.values():
                d.estop = True  # no more keep-alives: the watchdog backs the e-stop up
        hit = bridge.on_estop("*")
        with bridge.lock:  # the summary and the status say which e-stop it was
            for k in hit:
                if bridge.drones[k].action == "estop":
                    bridge.drones[k].reason = why


def _say_startup(fleet: Fleet, started: Startup, mocap_hz: float) -> None:
    """Each drone's answer at start on stdout, and a warning for each radio whose drones need
    more packets than it carries."""
    for a in started.answers.values():
        print(a.describe())
    flown = [d for d in fleet.enabled if d.id in started.links]
    _, warnings = budget_report(flown, mocap_hz, fleet.safety.setpoint_rate_hz)
    for w in warnings:
        log.warning("%s", w)


def _in_fleet_order(fleet: Fleet, rows: dict[str, dict]) -> dict[str, dict]:
    return {d.id: rows[d.id] for d in fleet.drones if d.id in rows}


def _write_summary(path: Path, summary: dict, order: StateOrder, bad: BadMessages) -> None:
    states = {
        "stale": order.stale,
        "out_of_order": order.out_of_order,
        "foreign": order.foreign,
        "world_restarts": order.restarts,
    }
    path.write_text(
        json.dumps({"drones": summary, "states": states, "bad_messages": bad.snapshot()})
    )


def _flight(bridge: Bridge, stop: threading.Event, start_timeout_s: float) -> int:
    bridge.start_preflight()  # meanwhile: parameters, estimator, then settling on the poses
    t_end = time.monotonic() + start_timeout_s
    t_note = time.monotonic() + 5.0
    while bridge.missing_inputs() and time.monotonic() < t_end and not stop.is_set():
        if time.monotonic() >= t_note:
            log.warning("waiting for a pose and a plan for %s", ", ".join(bridge.missing_inputs()))
            t_note += 5.0
        stop.wait(0.05)
    if stop.is_set():
        return 0
    missing = [k for k in bridge.missing_inputs() if k not in bridge.preflights.refused]
    if missing:
        log.error("no pose or plan for %s after %.0f s: not taking off", missing, start_timeout_s)
        return 1
    bridge.takeoff(time.monotonic())
    if not any(f["took_off"] for f in bridge.summary().values()):
        log.error("no drone took off (each one's reason is in the summary)")
        return 1
    bridge.run(stop)
    return 0


@dataclass(frozen=True)
class CheckConfig:
    """Validate a fleet file, show what `fly` would do, ask every drone at once for its answers
    (radio, firmware, battery, link) and set each radio's packet budget against its drones'
    need."""

    fleet: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="FLEET")]
    """fleet TOML or Crazyswarm2 crazyflies.yaml"""
    timeout_s: float = 2.0
    """per-link timeout [s] (grown by 0.5 s per link opened alongside: deploy.link)"""
    mocap_hz: float = MOCAP_HZ
    """the motion capture's pose rate the budget is set for (sim-world --state-rate-hz) [Hz]"""


@dataclass(frozen=True)
class FlyConfig:
    """Fly the fleet from the agents' plans."""

    fleet: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="FLEET")]
    """fleet TOML or Crazyswarm2 crazyflies.yaml"""
    require_all: bool = False
    """fly only if every enabled drone answers at start (else exit 1, nothing flies); without
    it the drones that do not answer are left out, named with why, and the rest fly"""
    map_timeout_s: float = MAP_WAIT_S
    """wait this long for the world (started before or after deploy)"""
    start_timeout_s: float = START_WAIT_S
    """wait this long for every drone's first pose and plan (agents warming up) before take-off"""
    summary: Annotated[Path | None, tyro.conf.arg(metavar="JSON")] = None
    """write the flight summary here"""
    mocap_hz: float = MOCAP_HZ
    """the motion capture's pose rate, for the radios' budget warning (sim-world
    --state-rate-hz) [Hz]"""
    verbose: Annotated[bool, tyro.conf.arg(aliases=("-v",))] = False
    """log more"""
    bus: BusFlagsArg = field(default_factory=BusFlags)


DeployCommand = (
    Annotated[CheckConfig, tyro.conf.subcommand("check")]
    | Annotated[FlyConfig, tyro.conf.subcommand("fly")]
)


def parse(argv: Sequence[str] | None = None) -> CheckConfig | FlyConfig:
    """The command line of the `deploy` console script (exits 2 on a bad flag)."""
    return tyro.cli(
        DeployCommand,  # type: ignore[arg-type]
        args=argv,
        prog="deploy",
        description=__doc__,
        config=(tyro.conf.FlagCreatePairsOff,),
    )


def run(cfg: CheckConfig | FlyConfig) -> int:
    """Run one `deploy` command; returns its exit code (see the module docstring)."""
    fleet = load_fleet(cfg.fleet)
    if isinstance(cfg, CheckConfig):
        return check(fleet, cfg.timeout_s, cfg.mocap_hz)
    if cfg.summary is not None and not cfg.summary.parent.is_dir():
        raise FleetError(f"--summary: folder {str(cfg.summary.parent)!r} does not exist")
    if cfg.verbose:
        logging.getLogger().setLevel(logging.INFO)
    bus = cfg.bus.to_bus(identity="deploy")
    with stop_on_signals() as stop:
        code = fly(
            fleet,
            bus,
            cfg.require_all,
            stop,
            map_timeout_s=cfg.map_timeout_s,
            start_timeout_s=cfg.start_timeout_s,
            mocap_hz=cfg.mocap_hz,
            summary_path=cfg.summary,
        )
    # Landed after Ctrl-C or SIGTERM: 130, as `coordinator launch` (a failure keeps its code).
    return EXIT_INTERRUPTED if code == 0 and stop.signum is not None else code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `deploy` console script."""
    cfg = parse(argv)
    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    logging.getLogger("cflib").setLevel(logging.CRITICAL)  # its errors reach us as exceptions
    try:
        return run(cfg)
    except (FleetError, BusConfigError) as e:
        print(f"deploy: error: {e}", file=sys.stderr)
        return 2
    except LinkError as e:
        print(f"deploy: error: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # every drone has landed (or stopped) before this is reached
        log.exception("deploy: unexpected error")
        print(f"deploy: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
