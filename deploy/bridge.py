"""The bridge between plans on the bus and Crazyflies through cflib.

`DroneLink` wraps the cflib objects one drone needs (high-level commander, commander,
supervisor, extpos, param); `connect_fleet` opens every enabled drone in parallel through an
injected factory (the real one uses cflib's `SyncCrazyflie`; tests pass autospec'd objects), and
`Bridge` runs the flight: take off with the high-level commander, stream position setpoints
interpolated from each drone's latest plan, and land, hover or stop as `deploy.safety` decides.

Units, as cflib has them: the high-level commander's yaw is in radians, the low-level
setpoints' yaw in degrees (all zero here); positions are world-frame metres.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from deploy.fleet import DroneConfig, Fleet
from deploy.safety import Action, DroneView, decide

log = logging.getLogger("deploy")


class LinkError(RuntimeError):
    """Raised when Crazyflie links cannot be opened; names the drones and why."""


class DroneLink:
    """One drone's cflib objects and the calls the bridge makes on them.

    ``cf`` is a `cflib.crazyflie.Crazyflie` (or an object with the same sub-objects); ``close``
    closes its link. Closing a link sends a zero setpoint, which cuts the motors: land first.
    """

    def __init__(self, cfg: DroneConfig, cf, close: Callable[[], None]) -> None:
        self.cfg, self.cf, self._close = cfg, cf, close

    def apply_params(self) -> None:
        for name, value in self.cfg.params.items():
            self.cf.param.set_value(name, str(value))

    def arm(self, on: bool) -> None:
        self.cf.supervisor.send_arming_request(on)

    def takeoff(self, height_m: float, duration_s: float) -> None:
        """Non-blocking: the high-level commander flies it (yaw in radians)."""
        self.cf.high_level_commander.takeoff(height_m, duration_s, yaw=0.0)

    def setpoint(self, p: np.ndarray) -> None:
        """Low-level position setpoint (yaw in degrees); must be streamed at >= 10 Hz."""
        self.cf.commander.send_position_setpoint(float(p[0]), float(p[1]), float(p[2]), 0.0)

    def land(self, duration_s: float) -> None:
        """Hand back from streaming to the high-level commander, then land."""
        self.cf.commander.send_notify_setpoint_stop()
        self.cf.high_level_commander.land(0.0, duration_s, yaw=0.0)

    def estop(self) -> None:
        self.cf.supervisor.send_emergency_stop()

    def keepalive(self) -> None:
        """The firmware's emergency-stop watchdog: sent only while the bridge is healthy."""
        self.cf.supervisor.send_emergency_stop_watchdog()

    def extpos(self, p: np.ndarray) -> None:
        self.cf.extpos.send_extpos(float(p[0]), float(p[1]), float(p[2]))

    def start_telemetry(self, on_data: Callable[[str, dict], None], period_ms: int = 500) -> None:
        """Log battery, radio RSSI and the supervisor's state through cflib logging."""
        from cflib.crazyflie.log import LogConfig

        conf = LogConfig(name="ibr-telemetry", period_in_ms=period_ms)
        for name, kind in (
            ("pm.vbat", "float"),
            ("radio.rssi", "uint8_t"),
            ("supervisor.info", "uint16_t"),
        ):
            conf.add_variable(name, kind)
        conf.data_received_cb.add_callback(lambda _ts, data, _conf: on_data(self.cfg.id, data))
        self.cf.log.add_config(conf)
        self.telemetry = conf
        try:
            conf.start()
        except (AttributeError, KeyError) as e:  # not in this firmware's TOC, or no link
            log.warning("%s: telemetry not started: %s", self.cfg.id, e)

    def close(self) -> None:
        self._close()


LinkFactory = Callable[[DroneConfig, float], DroneLink]


def _short(message: str) -> str:
    """cflib puts whole tracebacks into its error strings: keep the lines before them."""
    lines = []
    for line in message.splitlines():
        if not line.strip() or line.startswith("Traceback"):
            break
        lines.append(line.strip())
    return " ".join(lines) or message


def cflib_factory(cfg: DroneConfig, timeout_s: float) -> DroneLink:
    """Open one real link with cflib (blocks up to ``timeout_s``)."""
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    scf = SyncCrazyflie(cfg.uri, cf=Crazyflie(rw_cache=None))
    err: list[BaseException] = []

    def open_link() -> None:
        try:
            scf.open_link()
        except Exception as e:  # cflib raises plain Exception for a failed link
            err.append(e)

    t = threading.Thread(target=open_link, daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive() or err or not scf.is_link_open():
        if scf.is_link_open():
            scf.close_link()
        why = _short(str(err[0])) if err else f"no answer within {timeout_s:g} s"
        raise LinkError(f"{cfg.id} ({cfg.uri}): {why}")
    return DroneLink(cfg, scf.cf, scf.close_link)


def connect_fleet(
    fleet: Fleet, factory: LinkFactory, *, allow_partial: bool
) -> tuple[dict[str, DroneLink], dict[str, str]]:
    """Open every enabled drone in parallel.

    Returns ``(links, failures)``. When a drone fails and ``allow_partial`` is False, every link
    opened so far is closed (the drones are on the ground) and `LinkError` names the failures.
    """
    links: dict[str, DroneLink] = {}
    failures: dict[str, str] = {}
    lock = threading.Lock()

    def one(cfg: DroneConfig) -> None:
        try:
            link = factory(cfg, fleet.safety.link_timeout_s)
        except Exception as e:  # any failure of one link is reported by id, never swallowed
            with lock:
                failures[cfg.id] = str(e)
            return
        with lock:
            links[cfg.id] = link

    threads = [threading.Thread(target=one, args=(d,), daemon=True) for d in fleet.enabled]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures and not allow_partial:
        for link in links.values():
            link.close()
        raise LinkError(
            "could not connect " + "; ".join(f"{k}: {v}" for k, v in sorted(failures.items()))
        )
    for d, why in sorted(failures.items()):
        log.warning("flying without %s: %s", d, why)
    return links, failures


@dataclass
class _Drone:
    link: DroneLink
    phase: str = "ground"  # ground, takeoff, flying, landing, landed, stopped
    phase_since: float = 0.0
    position: np.ndarray | None = None
    last_pose: float | None = None
    plan: np.ndarray | None = None  # (H+1, 3): start, then the predicted positions
    plan_dt: float = 0.2
    plan_t: float | None = None
    alive: bool = True
    lost_since: float | None = None
    battery_v: float | None = None
    link_rssi: float | None = None
    supervisor: int | None = None
    action: str = "-"
    reason: str = ""
    hover_at: np.ndarray | None = None


class Bridge:
    """Flies the linked drones from their plans; every method takes the clock reading ``now``."""

    def __init__(
        self, fleet: Fleet, links: dict[str, DroneLink], bounds: tuple[float, ...]
    ) -> None:
        self.fleet, self.bounds, self.safety = fleet, bounds, fleet.safety
        self.drones = {k: _Drone(link=v) for k, v in links.items()}
        self.estop_requested = False
        self.lock = threading.Lock()

    # --- inputs ------------------------------------------------------------------------------
    def on_pose(self, drone: str, p: np.ndarray, now: float) -> None:
        d = self.drones.get(drone)
        if d is None:
            return
        with self.lock:
            d.position, d.last_pose = np.asarray(p, dtype=np.float64), now
        d.link.extpos(d.position)  # the drone's estimator fuses the motion capture pose

    def on_plan(self, drone: str, positions: np.ndarray, dt_s: float, now: float) -> None:
        d = self.drones.get(drone)
        if d is None or d.position is None:
            return
        with self.lock:
            d.plan = np.vstack([d.position, positions])
            d.plan_dt, d.plan_t = dt_s, now

    def on_alive(self, drone: str, alive: bool, now: float) -> None:
        d = self.drones.get(drone)
        if d is not None:
            with self.lock:
                d.alive = alive
                d.lost_since = None if alive else now

    def on_estop(self) -> None:
        self.estop_requested = True

    def on_telemetry(self, drone: str, data: dict) -> None:
        d = self.drones.get(drone)
        if d is None:
            return
        with self.lock:
            if "pm.vbat" in data:
                d.battery_v = float(data["pm.vbat"])
            if "radio.rssi" in data:
                d.link_rssi = float(data["radio.rssi"])
            if "supervisor.info" in data:
                d.supervisor = int(data["supervisor.info"])

    def status(self) -> list[dict]:
        """Each drone's phase, last safety decision and telemetry (for `DeployStatus`)."""
        with self.lock:
            return [
                {
                    "id": k,
                    "phase": d.phase,
                    "action": d.action,
                    "reason": d.reason,
                    "battery_v": d.battery_v,
                    "link_rssi": d.link_rssi,
                    "supervisor": d.supervisor,
                }
                for k, d in self.drones.items()
            ]

    # --- flight --------------------------------------------------------------------------------
    def missing_inputs(self) -> list[str]:
        """Drones without a pose or a plan yet: taking off without them would land at once."""
        with self.lock:
            return [k for k, d in self.drones.items() if d.position is None or d.plan is None]

    def takeoff(self, now: float) -> None:
        for d in self.drones.values():
            d.link.start_telemetry(self.on_telemetry)
            d.link.apply_params()
            d.link.arm(True)
            d.link.takeoff(self.safety.takeoff_height_m, self.safety.takeoff_duration_s)
            d.phase, d.phase_since = "takeoff", now

    def _target(self, d: _Drone, now: float) -> np.ndarray:
        s = (now - d.plan_t) / d.plan_dt  # plan steps since it arrived, interpolated
        k = min(int(s), len(d.plan) - 2)
        f = min(max(s - k, 0.0), 1.0)
        return d.plan[k] + f * (d.plan[k + 1] - d.plan[k])

    def step(self, now: float) -> dict[str, tuple[Action, str]]:
        """One control step for every drone: decide, then command. Returns the decisions."""
        out = {}
        with self.lock:
            items = list(self.drones.items())
        for name, d in items:
            if d.phase in ("landed", "stopped", "ground"):
                continue
            view = DroneView(
                position=None if d.position is None else tuple(d.position.tolist()),
                last_pose_s=d.last_pose,
                last_plan_s=d.plan_t,
                agent_alive=d.alive,
                agent_lost_since_s=d.lost_since,
                battery_v=d.battery_v,
                battery_critical_v=d.link.cfg.battery_critical_v,
            )
            action, why = decide(view, now, self.bounds, self.safety, estop=self.estop_requested)
            if d.phase == "takeoff":
                if action >= Action.LAND:
                    pass  # fall through: a take-off in trouble lands or stops
                elif now - d.phase_since < self.safety.takeoff_duration_s:
                    out[name] = (Action.HOVER, "taking off")
                    continue
                else:
                    d.phase, d.phase_since = "flying", now
            out[name] = (action, why)
            d.action, d.reason = action.name.lower(), why
            if action == Action.ESTOP:
                d.link.estop()
                d.phase = "stopped"
                log.error("%s: emergency stop: %s", name, why)
            elif action == Action.LAND:
                if d.phase != "landing":
                    d.link.land(self.safety.land_duration_s)
                    d.phase, d.phase_since = "landing", now
                    log.warning("%s: landing: %s", name, why)
                elif now - d.phase_since >= self.safety.land_duration_s:
                    d.link.arm(False)
                    d.phase = "landed"
            elif action == Action.HOVER:
                if d.hover_at is None:
                    d.hover_at = d.position.copy() if d.position is not None else None
                    log.warning("%s: hovering: %s", name, why)
                if d.hover_at is not None:
                    d.link.setpoint(d.hover_at)
            else:
                d.hover_at = None
                d.link.setpoint(self._target(d, now))
            if d.phase not in ("stopped", "landed"):
                d.link.keepalive()
        return out

    def land_all(self, now: float) -> None:
        for d in self.drones.values():
            if d.phase in ("takeoff", "flying"):
                d.link.land(self.safety.land_duration_s)
                d.phase, d.phase_since = "landing", now

    def run(self, stop: threading.Event, clock: Callable[[], float] = time.monotonic) -> None:
        """Step at ``setpoint_rate_hz`` until ``stop``, then land whoever still flies."""
        period = 1.0 / self.safety.setpoint_rate_hz
        t_next = clock()
        while not stop.is_set():
            self.step(clock())
            t_next += period
            stop.wait(max(0.0, t_next - clock()))
        self.land_all(clock())
