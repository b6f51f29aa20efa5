"""The bridge between plans on the bus and Crazyflies: `Bridge` runs the flight over the links
`deploy.link` opened. It runs each drone's pre-flight (`deploy.preflight`: a refused drone stays
on the ground), takes off with the high-level commander, streams position setpoints
interpolated from each drone's latest plan, and lands, hovers or stops as `deploy.safety`
decides.

Failing safe: each drone's control step is its own failure domain. An exception in one drone's
step lands that drone (or, if landing raises too, stops its motors) and the others fly on. The
bridge is a context manager: leaving it for any reason (an exception, a signal, the end) lands
every drone still in the air, keeps feeding the firmware's watchdog until they are down, and
only then closes the links (closing a link cuts the motors).

Plans that cannot be flown are refused or dropped and counted, and every setpoint is clamped
(`deploy.plans`). Every streamed link call goes out from its radio's sender thread, the most
urgent first (`deploy.radio_sender`), never under the bridge's lock; the e-stop watchdog is fed
on a timer of its own per radio (`deploy.keepalive`). A link cflib reports lost
(``connection_lost``, ``disconnected``) puts its drone out at once (phase ``lost``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from deploy.drone import DONE, FLYING, LANDED_SETTLE_S, FlownDrone, end_level, land_time_s
from deploy.failsafe import FailSafe
from deploy.fleet import Fleet
from deploy.keepalive import Heartbeat, senders
from deploy.link import DroneLink, close_links
from deploy.plans import PlanRefusedError, check_plan, clamp_setpoint, limits
from deploy.preflight import PreflightConfig, Preflights, run_preflight
from deploy.radio_sender import Kind, RadioSenders
from deploy.safety import Action, DroneView, decide
from deploy.takeoff import SupervisorInfo, confirm_estops
from runtime.poses import PoseGate

log = logging.getLogger("deploy")


class Bridge(FailSafe):
    """Flies the linked drones from their plans; every method takes the clock reading ``now``.

    Thread-safe: poses, plans, liveliness and commands arrive on Zenoh's threads; `step` runs on
    the flight loop; link losses come on cflib's. Failures are answered by `FailSafe`. Use it
    as a context manager (see the module docstring).
    """

    def __init__(
        self,
        fleet: Fleet,
        links: dict[str, DroneLink],
        bounds: tuple[float, ...],
        clock: Callable[[], float] = time.monotonic,
        *,
        preflight: Callable[..., None] | None = run_preflight,
        plan_dt_s: float | None = None,
        on_bad: Callable[[str, str, str], None] | None = None,
        mocap_hz: float = 100.0,
    ) -> None:
        """``preflight(link, pose)`` is each drone's check before it arms (`deploy.preflight`:
        raise to keep it on the ground); None skips it (the parameters are then only written).
        ``plan_dt_s``: the world's step, which every plan's must be near (`deploy.plans`);
        ``on_bad(reason, sender, detail)`` counts a refused or dropped plan (the flight's bad
        messages, `runtime.process.BadMessages.add`); ``mocap_hz``: the poses' rate per drone,
        for the external positions' (`deploy.budget`)."""
        self.fleet, self.bounds, self.safety = fleet, bounds, fleet.safety
        # In the fleet file's order, whatever order the links opened in.
        self.drones = {
            d.id: FlownDrone(
                link=links[d.id],
                gate=PoseGate(d.max_speed_mps, d.max_accel_mps2, fleet.safety.tracking_lost_s),
            )
            for d in fleet.drones
            if d.id in links
        }
        self.clock = clock
        self.on_bad = on_bad
        # Per drone: (what its plans must satisfy, the clamp of its setpoints).
        self.limits = {
            k: limits(self.safety, d.link.cfg, bounds, plan_dt_s) for k, d in self.drones.items()
        }
        self.heartbeat = Heartbeat()  # the flight loop's, beaten by every step
        links = {k: d.link for k, d in self.drones.items()}
        self.radios = RadioSenders.for_links(links, mocap_hz, self.safety, self._send_failed)
        self.keepalives = senders(self.radios, links, self._feeds, self.heartbeat, self.safety)
        self.lock = threading.RLock()
        self.closing = False  # the links are being closed: a disconnect is no loss
        for d in self.drones.values():
            d.link.watch(self.on_link_lost)
        self.radios.start()
        self.world_done = ""  # the world's end reason, once it has ended
        self.tick = 0  # the world's latest tick (for the flight record)
        self._preflight = preflight
        self.preflights = Preflights(self._preflight_one)
        self.preflight_config = PreflightConfig()

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- inputs ------------------------------------------------------------------------------
    def on_pose(
        self,
        drone: str,
        p: np.ndarray,
        now: float,
        quaternion: tuple[float, float, float, float] | None = None,
    ) -> bool:
        """A new motion-capture pose [m], taken at ``now`` (this clock), with its attitude
        (qx, qy, qz, qw) when the source has one: if plausible (`PoseGate`, or a fresh track
        once the poses agree again), it becomes the drone's position and goes to it as its
        external position (pose, with the attitude). Only new, accepted poses are sent: while
        tracking is lost the firmware hears no external position and dead-reckons, rather than
        being pinned to a stale one (the safety rules land the drone meanwhile). Returns
        whether it was taken."""
        d = self.drones.get(drone)
        if d is None:
            return False
        with self.lock:
            if d.phase in DONE:  # down: its poses fly nothing, and start no track
                return False
            reacquired = d.gate.reacquired
            others = [o.gate for o in self.drones.values()]  # a swapped body starts no track
            if not d.gate.check(p, now, others):
                if d.gate.rejected <= 3 or d.gate.rejected % 100 == 0:
                    log.warning(
                        "%s: implausible pose #%d ignored: %s",
                        drone,
                        d.gate.rejected,
                        d.gate.reason,
                    )
                return False
            d.position, d.last_pose = np.asarray(p, dtype=np.float64), now
            d.quaternion = quaternion
            if d.gate.reacquired > reacquired:
                log.warning("%s: tracking %s", drone, d.gate.reason)
            position = d.position
        if not d.link.params_read():
            # cflib reads every parameter's value once after the link opens, one request at a
            # time; poses streamed meanwhile take the link's slots from those reads (ten drones
            # on one radio never finished them). Nothing needs them yet: the pre-flight resets
            # the estimator to motion capture only after the reads (`deploy.preflight`).
            return True
        if quaternion is None:
            self.radios.of(drone).put(Kind.EXTPOS, drone, lambda: d.link.extpos(position))
        else:
            send = lambda: d.link.extpose(position, quaternion)  # noqa: E731
            self.radios.of(drone).put(Kind.EXTPOS, drone, send)
        return True

    def on_plan(
        self,
        drone: str,
        positions: np.ndarray,
        dt_s: float,
        now: float,
        *,
        origin: np.ndarray | None = None,
        start: float | None = None,
    ) -> bool:
        """A new plan: ``positions`` (H, 3) [m], step ``dt_s``, arrived at ``now``.

        ``origin`` is where it was planned from and ``start`` (on this clock) when the drone was
        there: ``positions[k]`` is its target ``(k + 1) * dt_s`` after ``start``. Without them
        the plan starts from the drone's last pose, now. A plan that cannot be flown
        (`deploy.plans.check_plan`: its step, timing or positions) is refused and counted, and
        the drone flies on its last good plan. Returns whether it was taken.
        """
        d = self.drones.get(drone)
        if d is None:
            return False
        with self.lock:
            if origin is None and d.position is None:
                return False  # too early: nothing to start it from yet (not a bad plan)
            try:
                plan, t0 = check_plan(
                    positions,
                    dt_s,
                    now,
                    self.limits[drone][0],
                    origin=origin,
                    start=start,
                    pose=d.position,
                    pose_t=d.last_pose,
                )
            except PlanRefusedError as e:
                d.refused_plans += 1
                self._bad_plan(drone, d.refused_plans, e.kind, str(e))
                return False
            d.take_plan(plan, dt_s, now, t0)
        return True

    def refuse_plan(self, drone: str, kind: str, detail: str) -> None:
        """Count a plan refused before it reached `on_plan` (by the bus side: its stamps)."""
        d = self.drones.get(drone)
        if d is not None:
            with self.lock:
                d.refused_plans += 1
                n = d.refused_plans
            self._bad_plan(drone, n, kind, detail)

    def _bad_plan(self, drone: str, n: int, kind: str, detail: str) -> None:
        """A refused or dropped plan: to the flight's bad messages (which log it, rate-limited),
        or logged here the same way without them."""
        if self.on_bad is not None:
            self.on_bad(kind, drone, detail)
        elif n <= 3 or n % 100 == 0:
            log.warning("%s: plan #%d refused (%s): %s", drone, n, kind, detail)

    def on_alive(self, drone: str, alive: bool, now: float) -> None:
        d = self.drones.get(drone)
        if d is not None:
            with self.lock:
                d.alive = alive
                d.lost_since = None if alive else now

    def on_estop(self, target: str = "*") -> list[str]:
        """Cut the motors of ``target`` (a drone id, or ``*`` for all) at once, from the calling
        thread: each radio's sender takes it first, and this waits (0.5 s at most) until every
        radio has sent its drones' (in parallel). Returns the drones hit."""
        hit = [k for k in self.drones if target in ("*", k)]
        for k in hit:
            d = self.drones[k]
            with self.lock:
                d.estop = True
                if d.phase in DONE:
                    continue
            self._estop(k, d, "emergency stop commanded")
        self.radios.wait_estops(hit, 0.5)
        return hit

    def on_land(self, target: str = "*") -> list[str]:
        """Land ``target`` (a drone id, or ``*``) from the calling thread. Returns the drones
        that were flying. `_land` takes the lock the flight loop's setpoints take, so no
        setpoint of a step racing this one follows the land."""
        now = self.clock()
        hit = []
        for k, d in self.drones.items():
            with self.lock:
                flying = target in ("*", k) and d.phase in ("takeoff", "flying")
                if target in ("*", k) and d.taking_off:  # landed once its take-off is confirmed
                    d.land_requested = True
                    hit.append(k)
            if flying:
                land = lambda k=k, d=d: self._land(k, d, now, "landing commanded")  # noqa: E731
                self._guarded(k, d, land, now)
                hit.append(k)
        return hit

    def estop_acknowledged(self, drones: list[str], timeout_s: float = 0.5) -> dict[str, bool]:
        """Per drone: whether its own supervisor confirmed the e-stop (`confirm_estops`)."""
        return confirm_estops({k: self.drones[k].link.supervisor_info for k in drones}, timeout_s)

    def on_tick(self, tick: int) -> None:  # the world's tick (the flight summary's clock)
        self.tick = tick

    def on_world_done(self, reason: str) -> None:
        """The world ended its episode: every drone lands."""
        if not self.world_done:
            log.log(end_level(reason), "the world ended (%s): landing every drone", reason)
        self.world_done = reason or "ended"

    def _world_end(self) -> str:
        """The reason a drone lands at the world's end."""
        return f"the world ended ({self.world_done})"

    def on_telemetry(self, drone: str, data: dict) -> None:
        d = self.drones.get(drone)
        if d is not None:
            with self.lock:
                d.take_telemetry(data)  # its supervisor.info is read by step (`_supervisor_out`)

    def status(self) -> list[dict]:
        """Each drone's phase, last safety decision and telemetry (for `DeployStatus`)."""
        with self.lock:
            return [d.status_row(k) for k, d in self.drones.items()]

    def summary(self) -> dict[str, dict]:
        """Per drone, what it did (`FlownDrone.summary_row`) and what its radio sent for it
        (`RadioSenders.counts`: its radio, its extpos rate)."""
        with self.lock:
            return {k: d.summary_row() | self.radios.counts(k) for k, d in self.drones.items()}

    # --- flight --------------------------------------------------------------------------------
    def missing_inputs(self) -> list[str]:
        """Drones without a pose or a plan yet: taking off without them would land at once."""
        with self.lock:
            return [k for k, d in self.drones.items() if d.position is None or d.plan is None]

    def all_done(self) -> bool:
        """True once every drone has landed or stopped (or never took off)."""
        with self.lock:
            return all(d.phase in (*DONE, "ground") for d in self.drones.values())

    def start_preflight(self) -> None:
        """Start every drone's telemetry and pre-flight (`deploy.preflight`), each on a thread
        of its own (non-blocking): call it once the links are open, so that the parameters are
        set while the flight waits for poses and plans; `takeoff` waits for them all."""
        self.preflights.start(list(self.drones))

    def _preflight_one(self, name: str) -> None:
        d = self.drones[name]
        d.link.start_telemetry(self.on_telemetry)
        if self._preflight is None:
            d.link.apply_params()
        else:
            max_age = self.safety.tracking_lost_s
            pose = lambda: d.pose(self.lock, self.clock(), max_age)  # noqa: E731
            self._preflight(d.link, pose, self.preflight_config)

    def takeoff(self, now: float) -> None:
        """Finish every drone's pre-flight, then take off those that passed, each on a thread
        of its own (a take-off blocks until its firmware confirmed it, `DroneLink.takeoff`:
        one retrying EBUSY must not hold the others down). A drone refused stays on the
        ground with the reason (``refused``, `_refused`). Keep-alives start first; each drone
        is fed from its confirmation on (`_feeds`); a land commanded meanwhile lands it then.
        """
        t0 = self.clock()
        refused = self.preflights.join(list(self.drones))
        now += self.clock() - t0  # the take-off starts once the pre-flights are over
        threads: list[threading.Thread] = []
        for k, d in self.drones.items():
            if k in refused:
                with self.lock:
                    d.refused, d.reason = refused[k], f"refused: {refused[k]}"
                continue

            d.taking_off = True
            threads.append(
                threading.Thread(
                    target=self._takeoff_one, args=(k, d, now), name=f"takeoff-{k}", daemon=True
                )
            )
        # Keep-alives from before the take-offs: each drone is fed from its confirmation on
        # (`_feeds`), while the others may still be retrying EBUSY; this thread's beats while
        # it waits are the flight loop's proof of life until the loop starts.
        self.heartbeat.beat()
        for sender in self.keepalives:
            sender.start()
        for t in threads:
            t.start()
        while threads:
            threads[0].join(0.1)
            self.heartbeat.beat()
            threads = [t for t in threads if t.is_alive()]

    def _takeoff_one(self, name: str, d: FlownDrone, now: float) -> None:
        """Arm and take off one drone, confirmed by its firmware (`deploy.takeoff`)."""

        def go() -> None:
            d.link.arm(True)
            d.link.takeoff(self.safety.takeoff_height_m, self.safety.takeoff_duration_s)

        t0 = self.clock()
        ok = self._guarded(name, d, go, now)
        with self.lock:
            d.taking_off = False
            if not ok or d.phase != "ground":  # refused, or e-stopped while it took off
                return
            # Since its confirmation: it blocks while the firmware answers.
            d.phase, d.phase_since, d.took_off = "takeoff", now + self.clock() - t0, True
            land = d.land_requested
        if land:  # `coordinator land` came while the take-off was being confirmed
            self._guarded(name, d, lambda: self._land(name, d, now, "landing commanded"), now)

    def _feeds(self, name: str) -> bool:
        """Whether ``name``'s e-stop watchdog is fed now (`FlownDrone.fed`; no lock, on
        purpose: the keep-alives must never wait on a lock a slow callback holds)."""
        return self.drones[name].fed

    def _targets(self, name: str, d: FlownDrone, now: float) -> tuple:
        """`FlownDrone.targets`, the setpoint leading by ``setpoint_lead_s``: a position
        controller lags a moving setpoint by about speed / gain. A dropped plan is counted."""

        def dropped(why: str) -> None:
            self._bad_plan(name, d.dropped_plans, "plan-dropped", f"at the control step: {why}")

        return d.targets(now, self.safety.setpoint_lead_s, dropped)

    def step(self, now: float) -> dict[str, tuple[Action, str]]:
        """One control step for every drone: decide, then command. Returns the decisions.

        Each drone is its own failure domain: an exception lands that drone (`_fail_safe`).
        """
        self.heartbeat.beat()  # the keep-alive senders' proof that this loop runs
        out = {}
        for name, d in list(self.drones.items()):
            # A landed one is fed by the keep-alive sender; one its supervisor put out is not flown.
            if d.phase in (*DONE, "ground") or self._supervisor_out(name, d):
                continue
            try:
                decision = self._step_one(name, d, now)
            except Exception as e:  # any error in one drone's step: that drone lands
                self._fail_safe(name, d, now, e)
                continue
            if decision is not None:
                out[name] = decision
        return out

    def _step_one(self, name: str, d: FlownDrone, now: float) -> tuple[Action, str] | None:
        with self.lock:  # one consistent reading of what the callbacks wrote
            view = DroneView(
                position=None if d.position is None else tuple(d.position.tolist()),
                last_pose_s=d.last_pose,
                last_plan_s=d.plan_t,
                agent_alive=d.alive,
                agent_lost_since_s=d.lost_since,
                battery_v=d.battery_v,
                battery_critical_v=d.link.cfg.battery_critical_v,
            )
            estop = d.estop
            target, planned = self._targets(name, d, now)
            position = None if d.position is None else d.position.copy()
        action, why = decide(view, now, self.bounds, self.safety, estop=estop)
        if action == Action.FLY and target is None:
            action, why = Action.HOVER, "no plan that can be flown"
        if self.world_done and action < Action.LAND:
            action, why = Action.LAND, self._world_end()
        if action == Action.ESTOP:
            self._estop(name, d, why)
            return action, why
        if d.phase == "landing":  # one way: nothing but an e-stop interrupts a landing
            if now - d.phase_since >= d.land_s:
                with self.lock:
                    d.phase, d.landed_at = "landed", now
                log.info("%s: landed", name)
            return Action.LAND, d.reason
        if d.phase == "takeoff":
            if action >= Action.LAND:
                pass  # fall through: a take-off in trouble lands
            elif now - d.phase_since < self.safety.takeoff_duration_s:
                return Action.HOVER, "taking off"
            else:
                with self.lock:
                    d.phase, d.phase_since = "flying", now
                    d.airborne_ticks = [self.tick, None]
        with self.lock:
            if d.phase not in ("takeoff", "flying"):  # a land or e-stop from another thread won
                return Action.LAND if d.phase == "landing" else Action.ESTOP, d.reason
            d.action, d.reason = action.name.lower(), why
        if action == Action.LAND:
            self._land(name, d, now, why)
        elif action == Action.HOVER:
            if d.hover_at is None and position is not None:
                d.hover_at = position
                log.warning("%s: hovering: %s", name, why)
            if d.hover_at is not None:
                self._setpoint(d, d.hover_at, now)
        else:
            d.hover_at = None
            self._setpoint(d, target, now)
            if position is not None:  # how far the drone is from where its plan has it now
                error = float(np.linalg.norm(planned - position))
                d.max_tracking_error_m = max(d.max_tracking_error_m, error)
        return action, why

    def _setpoint(self, d: FlownDrone, target: np.ndarray, now: float) -> None:
        """Send ``target`` clamped (`deploy.plans.clamp_setpoint`): inside the world, within
        the drone's speed of the previous setpoint and within reach of its pose."""
        previous = d.last_setpoint if d.last_step is not None else None
        since = now - d.last_step if d.last_step is not None else 0.0
        p = clamp_setpoint(target, previous, since, d.position, self.limits[d.link.cfg.id][1])
        if p is None:
            return
        name = d.link.cfg.id
        with self.lock:  # the lock `_land` queues under: a land, once queued, has the last word
            if d.phase not in ("takeoff", "flying"):
                return  # landed, landing or stopped since this step began: never a setpoint
            self.radios.of(name).put(Kind.SETPOINT, name, lambda: d.link.setpoint(p))
        d.last_setpoint = p
        d.setpoints += 1
        if d.last_step is not None:
            d.flying_s += min(now - d.last_step, 1.0)
        d.last_step = now

    def _land(self, name: str, d: FlownDrone, now: float, why: str) -> None:
        """Land (once), and enter the landing phase, under the setpoints' lock (commander.c): the
        radio's sender sends no setpoint of this drone after the land (`RadioSender.land`)."""
        with self.lock:
            if d.phase in ("landing", *DONE):
                return
            d.land_s = land_s = land_time_s(d.position, self.safety.land_duration_s)
            self.radios.of(name).land(name, lambda: d.link.land(land_s))
            d.phase, d.phase_since = "landing", now
            d.action, d.reason = "land", why
            d.grounded(self.tick)
        d.last_step = None
        ended = self.world_done and why == self._world_end()
        level = end_level(self.world_done) if ended else logging.WARNING  # a normal end: INFO
        log.log(level, "%s: landing: %s", name, why)

    def _supervisor_out(self, name: str, d: FlownDrone) -> bool:
        """True (and the drone is out: stopped, no more setpoints) once its supervisor reports
        it locked, crashed or tumbled while flying: its motors are off, nothing flies it."""
        with self.lock:
            out = SupervisorInfo(d.supervisor).out_reason() if d.supervisor is not None else ""
            if not out or d.phase not in FLYING:
                return False
            d.phase, d.action, d.reason = "stopped", "out", out
            d.grounded(self.tick)
        log.error("%s: out of the flight: %s", name, out)
        return True

    def land_all(self, now: float) -> None:
        for k, d in self.drones.items():
            if d.phase in ("takeoff", "flying"):
                self._guarded(k, d, lambda k=k, d=d: self._land(k, d, now, "landing all"), now)

    def run(self, stop: threading.Event) -> None:
        """Step at ``setpoint_rate_hz`` until ``stop`` or until every drone is down, then land
        whoever still flies and step on until they are down."""
        period = 1.0 / self.safety.setpoint_rate_hz
        t_next = self.clock()
        while not stop.is_set() and not self.all_done():
            self.step(self.clock())
            t_next += period
            stop.wait(max(0.0, t_next - self.clock()))
        self.finish()

    def finish(self, timeout_s: float | None = None) -> None:
        """Land every drone in the air; step until all are down or ``timeout_s`` (default: the
        longest landing plus 2 s)."""
        now = self.clock()
        self.land_all(now)
        longest = max((d.land_s for d in self.drones.values()), default=0.0)
        t_end = now + (longest + 2.0 if timeout_s is None else timeout_s)
        period = 1.0 / self.safety.setpoint_rate_hz
        while not self.all_done() and self.clock() < t_end:
            self.step(self.clock())
            time.sleep(period)
        for k, d in self.drones.items():
            if d.phase == "landing":  # out of time: it is on the high-level commander's landing
                log.warning("%s: still landing when the bridge closes", k)

    def close(self) -> None:
        """Land every drone still flying, then close every link (see the module docstring).

        A link is closed no sooner than `LANDED_SETTLE_S` after its drone landed: closing sends
        a zero setpoint, and a firmware that still counts the drone as flying (its 2 s
        hysteresis) then levels out and locks the drone until it is rebooted.
        """
        try:
            if any(d.phase in FLYING for d in self.drones.values()):
                self.finish()
            landed = [d.landed_at for d in self.drones.values() if d.landed_at is not None]
            period = 1.0 / self.safety.setpoint_rate_hz
            while landed and self.clock() < max(landed) + LANDED_SETTLE_S:
                self.step(self.clock())  # keep-alives for the landed
                time.sleep(period)
            for k, d in self.drones.items():
                if d.phase == "landed":
                    self.radios.of(k).command(k, lambda d=d: d.link.arm(False))
        finally:
            for sender in self.keepalives:  # nothing is sent on a closed link
                sender.stop()
            self.radios.flush()  # the disarms, and whatever else waits
            self.radios.stop()
            self.closing = True
            close_links(d.link for d in self.drones.values())
