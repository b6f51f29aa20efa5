"""One episode of the world on the bus (`WorldRun`): serve the map, wait for the agents, step
the clock, apply each drone's latest plan, publish the state every tick, and return the run
record. `sim_world.process` is its command line; docs of the clocks are there."""

from __future__ import annotations

import logging
import secrets
import sys
import threading
import time

import numpy as np
import zenoh

from agent.planner.dynamics import clip_speed
from agent.planner.episode import plan_at_age
from bus_schemas import keys
from bus_schemas.commands import ESTOP
from bus_schemas.messages import Command, CommandAck, DroneState, Plan, WorldState, encode
from runtime.poses import PoseGate
from runtime.process import (
    BadMessages,
    Receiver,
    answer_command,
    liveliness_change,
    plan_from_sample,
)
from runtime.session import PROCESS_BUS_WAIT_S, BusConfig, open_session
from runtime.supervision import Supervisor
from scenario.files import Scenario
from scenario.groundtruth import World
from scenario.worldmap import world_map
from sim_world.config import WorldConfig
from sim_world.links_lost import LinksLost
from sim_world.mocap import PoseSource, open_pose_source, orientations
from sim_world.trace import Rows

log = logging.getLogger("sim-world")


class _Plans:
    """The latest valid plan of each drone, filled from Zenoh's callback thread."""

    def __init__(self, ids: list[str], horizon: int, bad: BadMessages) -> None:
        self.ids = set(ids)
        self.horizon = horizon
        self.bad = bad
        self.latest: dict[str, Plan] = {}
        self.cond = threading.Condition()

    def on_sample(self, sample) -> None:
        plan = plan_from_sample(sample, self.horizon, self.bad)
        if plan is None:
            return
        sender = plan.agent_id
        if sender not in self.ids:
            self.bad.add("unknown-agent", sender, f"plan from {sender!r}, not in the scenario")
            return
        with self.cond:
            self.latest[sender] = plan  # the newest to arrive
            self.cond.notify_all()


class _Alive:
    """Agents holding a liveliness token, and when each was lost."""

    def __init__(self) -> None:
        self.ids: set[str] = set()
        self.lost: dict[str, float] = {}
        self.lock = threading.Lock()

    def on_sample(self, sample) -> None:
        change = liveliness_change(sample)
        if change is None:
            return
        agent, is_alive = change
        with self.lock:
            if is_alive:
                self.ids.add(agent)
            else:
                self.ids.discard(agent)
                self.lost[agent] = time.monotonic()

    def snapshot(self) -> set[str]:
        with self.lock:
            return set(self.ids)


def step_drones(
    x: np.ndarray, plans: dict[str, Plan], ids: list[str], tick: int, scenario: Scenario
) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Apply each drone's latest plan, shifted by its age; hold without a fresh one (a plan
    older than ``plan_fresh_ticks`` no longer starts where its drone is).

    Returns:
        ``(x, v, ess)``: (N, 3) new positions [m], (N, 3) the commands applied [m/s], and each
        plan's effective sample size.
    """
    H = scenario.episode.horizon_steps
    a = np.zeros_like(x)
    ess = []
    for i, agent in enumerate(ids):
        p = plans.get(agent)
        age = tick - p.tick if p is not None else -1
        if p is not None and 0 <= age <= min(scenario.episode.plan_fresh_ticks, H - 1):
            a[i] = plan_at_age(p.actions.to_numpy("actions", (H, 3)), age)[0]
        ess.append(float(p.ess) if p is not None else 0.0)
    a = clip_speed(a, scenario.limits)  # plans are decoded untrusted input: keep them feasible
    return x + scenario.limits.dt_s * a, a, ess


class WorldRun:
    """One episode on the bus: serve the map, wait for the agents, step the clock, publish the
    state every tick, and return the run record."""

    def __init__(
        self,
        cfg: WorldConfig,
        scenario: Scenario,
        stop: threading.Event,
        bus: BusConfig | None = None,
    ) -> None:
        self.cfg, self.scenario, self.stop = cfg, scenario, stop
        self.bus = cfg.bus.to_bus(identity="world") if bus is None else bus
        self.ids = scenario.ids
        self.world = World(scenario.obstacles, scenario.drone_radius_m)
        self.goals = scenario.goals()
        self.bad = BadMessages(log)
        self.plans = _Plans(self.ids, scenario.episode.horizon_steps, self.bad)
        self.alive = _Alive()
        self.links_lost = LinksLost(self.bad)
        self.estop = threading.Event()
        self.map_bytes = encode(world_map(scenario, cfg.clock))
        n = len(self.ids)
        self.x = scenario.starts().astype(np.float64)
        self.v = np.zeros_like(self.x)
        self.tracked = np.ones(n, dtype=bool)
        self.collided = np.zeros(n, dtype=bool)
        self.reached = np.full(n, -1)
        self.lost_at: dict[str, int] = {}  # the first loss of each agent
        # Every loss and return: agent, tick, "lost" / "back" (or "never joined" at the start).
        self.presence: list[dict] = []
        self.tick = 0
        self.epoch = secrets.randbits(63)  # a new one announces a restart to every receiver
        self.seq = 0
        self.mocap: PoseSource | None = None
        self._last_read = time.monotonic()
        self.gates = {
            a: PoseGate(cfg.max_speed_mps, cfg.max_accel_mps2, cfg.tracking_lost_s)
            for a in self.ids
        }
        self._pose_t: dict[str, float] = {}
        # Per drone, when its pose in the state was captured (wall clock [ns]; 0: none yet):
        # a receiver takes a pose as fresh only if this moved on (a frozen pose is no new pose).
        self.pose_stamp_ns = np.zeros(n, dtype=np.int64)
        self.planner_log = Rows((n, 2))  # per tick, per drone: beta, KL (NaN: no plan)
        self.in_force: dict[str, dict] = {}  # per drone: prior, beta, budget, goal
        self.changes: dict[str, list[dict]] = {a: [] for a in self.ids}
        self.traj = Rows((n, 3))  # the positions at every tick [m]
        self.flying: list[list[bool] | None] = []  # per row of traj: who the bridge says flies
        self.acts = Rows((n, 3))  # the commands applied at every tick [m/s]
        self.ess_log = Rows((n,))  # each executed plan's ESS
        self.t0 = time.monotonic()  # when the clock started

    # --- the bus -------------------------------------------------------------------------------
    def _serve_map(self, query) -> None:
        with query:
            query.reply(keys.WORLD_MAP, self.map_bytes, encoding="application/msgpack")

    def _command(self, cmd: Command) -> CommandAck:
        if cmd.kind != ESTOP:
            return CommandAck(
                cmd_id=cmd.cmd_id,
                agent_id="world",
                ok=False,
                message=f"the world takes estop only, not {cmd.kind}",
            )
        self.estop.set()
        log.warning("emergency stop: every drone holds and the episode ends")
        return CommandAck(cmd_id=cmd.cmd_id, agent_id="world", ok=True, message="stopped")

    def _on_command(self, query) -> None:
        answer_command(query, keys.WORLD_CMD, "world", self.bad, self._command)

    def _declare(self, session) -> None:
        session.declare_queryable(keys.WORLD_MAP, self._serve_map)
        session.declare_queryable(keys.WORLD_CMD, self._on_command)
        ring = session.declare_subscriber(keys.ALL_PLANS, zenoh.handlers.RingChannel(4096))
        self.receiver = Receiver(ring, self.plans.on_sample, log, "plans")
        self.receiver.start()
        session.liveliness().declare_subscriber(keys.ALL_ALIVE, self.alive.on_sample, history=True)
        session.declare_subscriber(keys.DEPLOY_STATUS, self.links_lost.on_sample)
        self.pub = session.declare_publisher(
            keys.WORLD_STATE,
            encoding="application/msgpack",
            congestion_control=zenoh.CongestionControl.BLOCK
            if self.cfg.clock == "lockstep"
            else zenoh.CongestionControl.DROP,
            express=True,
        )

    def _state(self, done: bool = False, why: str = "") -> bytes:
        live = self.alive.snapshot() - self.links_lost.snapshot()
        quats = orientations(self.mocap) if self.mocap is not None else {}
        drones = [
            DroneState(
                id=a,
                position=tuple(self.x[i].tolist()),
                velocity=tuple(self.v[i].tolist()),
                collided=bool(self.collided[i]),
                reached=bool(self.reached[i] >= 0),
                alive=a in live,
                tracked=bool(self.tracked[i]),
                quaternion=quats.get(a),
                pose_stamp_ns=int(self.pose_stamp_ns[i]),
            )
            for i, a in enumerate(self.ids)
        ]
        self.seq += 1
        return encode(
            WorldState(
                tick=self.tick,
                epoch=self.epoch,
                seq=self.seq,
                t_s=self.tick * self.scenario.limits.dt_s,
                stamp_ns=time.time_ns(),
                clock=self.cfg.clock,
                mode=self.cfg.mode,
                drones=drones,
                done=done,
                reason=why,
            )
        )

    # --- the clock -----------------------------------------------------------------------------
    def _wait_for_agents(self) -> None:
        """Until every agent of the scenario holds its token (up to ``start_timeout_s``),
        saying every 5 s which are missing."""
        t_wait = time.monotonic()
        t_note = t_wait + 2.0
        last_put = 0.0
        while not self.stop.is_set() and not set(self.ids) <= self.alive.snapshot():
            if self.mocap is not None:
                last_put = self._warm_up_state(last_put)
            missing = sorted(set(self.ids) - self.alive.snapshot())
            now = time.monotonic()
            if now - t_wait > self.cfg.start_timeout_s:
                log.warning(
                    "starting without %s: not alive after %.0f s",
                    ", ".join(missing),
                    self.cfg.start_timeout_s,
                )
                # The run's record (and so its summary) names who never came.
                self.presence += [{"agent": a, "tick": 0, "event": "never joined"} for a in missing]
                return
            if now >= t_note:
                print(
                    f"sim-world: waiting for {', '.join(missing)} "
                    f"({now - t_wait:.0f} of {self.cfg.start_timeout_s:.0f} s); start them with "
                    f"agent --id ID",
                    file=sys.stderr,
                    flush=True,
                )
                t_note = now + 5.0
            self.stop.wait(0.01)

    def _wait_for_first_plans(self, t_wait: float) -> None:
        """Free clock: the clock starts once every live agent has planned from tick 0 (the
        state of tick 0 is published meanwhile, for them to plan from), so no drone stands
        while the others fly."""
        if self.cfg.clock != "free":
            return  # lockstep waits for every plan of every tick anyway
        last_put = 0.0
        while not self.stop.is_set():
            live = self.alive.snapshot()
            with self.plans.cond:
                ready = set(self.plans.latest)
            waiting = sorted(live - ready)
            if not waiting or time.monotonic() - t_wait > self.cfg.start_timeout_s:
                if waiting:
                    log.warning("starting without a first plan from %s", ", ".join(waiting))
                return
            last_put = self._warm_up_state(last_put)
            self.stop.wait(0.01)

    def _warm_up_state(self, last_put: float) -> float:
        """Tick 0's state again if its period passed since ``last_put`` (returned: when it
        last went out). ``mocap`` mode: the poses at the state rate (a bridge's pre-flight
        waits on the estimates they feed; at 5 Hz thirty did not settle); else every 0.2 s."""
        rate = self.cfg.state_rate_hz or 100.0
        period = 1.0 / rate if self.mocap is not None else 0.2
        now = time.monotonic()
        if now - last_put < period:
            return last_put
        if self.mocap is not None:
            self._read_poses()
        self.pub.put(self._state())
        return now

    def _lockstep_plans(self) -> dict[str, Plan]:
        """Wait for every live agent's final plan (round N_IBR) of this tick, up to the
        deadline, republishing the state now and then for late subscribers."""
        n_ibr = self.scenario.episode.n_ibr
        deadline = time.monotonic() + self.cfg.deadline_s
        last_put = time.monotonic()
        plans = self.plans
        with plans.cond:
            while not self.stop.is_set():
                live = self.alive.snapshot()
                waiting = [
                    a
                    for a in self.ids
                    if a in live
                    and not (
                        a in plans.latest
                        and plans.latest[a].tick == self.tick
                        and plans.latest[a].ibr_round >= n_ibr
                    )
                ]
                if not waiting:
                    break
                now = time.monotonic()
                if now > deadline:
                    log.warning(
                        "tick %d: no final plan from %s within %.1f s; they hold",
                        self.tick,
                        waiting,
                        self.cfg.deadline_s,
                    )
                    break
                if now - last_put > 0.5:  # a late subscriber may have missed the state
                    plans.cond.release()
                    try:
                        self.pub.put(self._state())
                    finally:
                        plans.cond.acquire()
                    last_put = now
                plans.cond.wait(0.05)
            return dict(plans.latest)

    def _free_plans(self, t0: float) -> dict[str, Plan]:
        """Wait until this tick's end on the wall clock; the latest plans then.

        Meanwhile the world publishes states at ``state_rate_hz``: in ``mocap`` mode the poses
        as they come (a Crazyflie's estimator wants its external position at 100 Hz or more,
        whatever the planner's step); in ``sim`` mode the drones part of the way along their
        current commands.
        """
        dt = self.scenario.limits.dt_s
        t_start, t_end = t0 + self.tick * dt, t0 + (self.tick + 1) * dt
        rate = self.cfg.state_rate_hz or (100.0 if self.mocap is not None else 0.0)
        period = 1.0 / rate if rate > 0 else dt
        x_tick = self.x.copy()
        while not self.stop.is_set():
            remaining = t_end - time.monotonic()
            if remaining <= 0:
                break
            self.stop.wait(min(remaining, period))
            now = time.monotonic()
            if rate <= 0 or now >= t_end:
                continue
            if self.mocap is not None:
                self._read_poses()
            else:
                with self.plans.cond:
                    plans = dict(self.plans.latest)
                _, a, _ = step_drones(x_tick, plans, self.ids, self.tick, self.scenario)
                self.x, self.v = x_tick + (now - t_start) * a, a
            self.pub.put(self._state())
        if self.mocap is None:
            self.x = x_tick  # the tick's step starts from where the tick did
        with self.plans.cond:
            return dict(self.plans.latest)

    def _read_poses(self) -> None:
        """The drones' positions, velocities and tracking, from the motion-capture source.

        Each new pose passes its drone's `PoseGate` first: a marker swap or a jump is dropped
        (and counted) before any agent plans on it; the drone keeps its last good pose and
        loses its track if no good one comes within ``tracking_lost_s``, and is tracked again
        once its poses agree again (a fresh track, logged). A pose taken again without a new
        frame (the source's time did not move) is not a new pose: the drone's
        ``pose_stamp_ns`` stays at its last accepted pose's capture time.
        """
        assert self.mocap is not None
        poses, now = self.mocap.snapshot(), time.monotonic()
        now_ns = time.time_ns()
        x_new = self.x.copy()
        gates = list(self.gates.values())
        for i, a in enumerate(self.ids):
            p = poses.get(a)
            gate = self.gates[a]
            if p is not None and p[1] != self._pose_t.get(a):
                self._pose_t[a] = p[1]
                reacquired = gate.reacquired
                if gate.check(p[0], p[1], gates):
                    x_new[i] = p[0]
                    self.pose_stamp_ns[i] = now_ns - int(max(now - p[1], 0.0) * 1e9)
                    if gate.reacquired > reacquired:
                        log.warning("%s: tracking %s", a, gate.reason)
            good = gate.last_t
            self.tracked[i] = good is not None and now - good <= self.cfg.tracking_lost_s
        self.v = (x_new - self.x) / max(now - self._last_read, 1e-3)
        self.x, self._last_read = x_new, now

    def _wait_for_poses(self) -> None:
        """Before the clock starts in ``mocap`` mode: a pose of every drone, so that tick 0 is
        where the drones really are (up to ``start_timeout_s``)."""
        t_end = time.monotonic() + self.cfg.start_timeout_s
        missing = set(self.ids)  # a stop before the first look leaves every pose missing
        while not self.stop.is_set() and time.monotonic() < t_end:
            missing = set(self.ids) - set(self.mocap.snapshot())
            if not missing:
                break
            self.stop.wait(0.02)
        else:
            if not self.stop.is_set():
                log.warning("starting without a pose of %s", sorted(missing))
        self._read_poses()
        self.v[:] = 0.0

    def _advance(self, snapshot: dict[str, Plan]) -> list[float]:
        """One tick: move the drones (or read where they are), then judge them. Returns each
        executed plan's ESS; its beta and KL spent go to ``self.planner_log``."""
        self.planner_log.append(
            [
                [float(snapshot[a].beta), float(snapshot[a].kl_bits)]
                if a in snapshot
                else [None, None]
                for a in self.ids
            ]
        )
        self._note_changes(snapshot)
        if self.mocap is None:
            self.x, self.v, ess = step_drones(self.x, snapshot, self.ids, self.tick, self.scenario)
        else:  # the drones fly themselves: the world relays where they are
            self._read_poses()
            ess = [float(snapshot[a].ess) if a in snapshot else 0.0 for a in self.ids]
        self.tick += 1
        self.collided = self.world.collisions(self.x)
        tol = self.scenario.episode.goal_tolerance_m
        at_goal = np.linalg.norm(self.x - self.goals, axis=1) <= tol
        self.reached[(self.reached < 0) & at_goal] = self.tick
        return ess

    def _note_changes(self, snapshot: dict[str, Plan]) -> None:
        """What each agent flies with, from its executed plan: its prior, beta or budget, and
        goal; a change (an operator's set-prior, set-beta, set-budget, set-goal) is logged
        with its tick, and the goal in force is the one the drone is judged against."""
        for i, a in enumerate(self.ids):
            p = snapshot.get(a)
            if p is None:
                continue
            now = {
                "prior": p.prior_id,
                "beta": None if p.kl_budget_bits is not None else round(float(p.beta), 12),
                "kl_budget_bits": p.kl_budget_bits,
                "goal": None if p.goal is None else [float(g) for g in p.goal],
            }
            was = self.in_force.get(a)
            if was is not None:
                for k, v in now.items():
                    if v != was[k]:
                        self.changes[a].append(
                            {"tick": self.tick, "what": k, "from": was[k], "to": v}
                        )
            self.in_force[a] = now
            if p.goal is not None:
                self.goals[i] = p.goal

    def run(self) -> dict:
        """Run the episode on the bus; return the run record."""
        cfg = self.cfg
        with open_session(
            self.bus, wait_s=PROCESS_BUS_WAIT_S, log=log, stop=self.stop
        ) as session:
            supervisor = Supervisor(session, self.stop, log, who="sim-world")
            supervisor.start()
            self._declare(session)
            t_wait = time.monotonic()
            try:
                # Motion capture relayed from the start: pre-flights wait on it (`_warm_up_state`)
                if cfg.mode == "mocap":
                    self.mocap = open_pose_source(cfg.mocap_type, cfg.mocap_host, cfg.mocap_config)
                self._wait_for_agents()
                if self.mocap is not None:
                    self._wait_for_poses()
                self._wait_for_first_plans(t_wait)
                reason = self._loop()
                if self.estop.is_set():
                    reason = "emergency stop"
                elif supervisor.reason:
                    reason = f"stopped at tick {self.tick}: {supervisor.reason}"
                elif self.stop.is_set():
                    reason = "interrupted"
                # The end at once, blocking rather than dropped: a bridge that hears the states
                # stop without it lands for lost tracking (thirty did, ending crossing-30 --sitl)
                session.put(keys.WORLD_STATE, self._state(done=True, why=reason),
                            encoding="application/msgpack", express=True,
                            congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
            finally:
                if self.mocap is not None:
                    self.mocap.close()
            supervisor.close()
            time.sleep(0.3)  # let the last state and any command reply leave before closing
        self.receiver.join(timeout=2.0)  # the session closed; see agent/node.py
        return self._record(reason)

    def _loop(self) -> str:
        """Tick until the episode ends (or is stopped); return why it ended."""
        ep = self.scenario.episode
        self._append_row()
        seen_alive = self.alive.snapshot()
        gone: set[str] = set()
        self.t0 = t0 = time.monotonic()
        while not self.stop.is_set() and not self.estop.is_set():
            self.pub.put(self._state())
            if self.cfg.clock == "lockstep":
                snapshot = self._lockstep_plans()
            else:
                snapshot = self._free_plans(t0)
            if self.stop.is_set() or self.estop.is_set():
                break
            live = self.alive.snapshot()
            self._note_presence(live, seen_alive, gone)
            seen_alive |= live
            # A lost agent's plan is not executed, however fresh: its drone holds.
            snapshot = {a: p for a, p in snapshot.items() if a in live}
            self.ess_log.append(self._advance(snapshot))
            self._append_row()
            self.acts.append(self.v)
            if ep.stop_at_goal and self._all_at_goal():
                return "all drones at their goals"
            if self.tick >= ep.steps:
                return f"{ep.steps} steps"
        return "stopped"

    def _note_presence(self, live: set[str], seen_alive: set[str], gone: set[str]) -> None:
        """Log every agent lost (it held a token, and now does not) and every one back."""
        for a in self.ids:
            if a in seen_alive and a not in live and a not in gone:
                gone.add(a)
                self.lost_at.setdefault(a, self.tick)
                self.presence.append({"agent": a, "tick": self.tick, "event": "lost"})
                log.warning("agent %s lost at tick %d: its drone holds", a, self.tick)
            elif a in gone and a in live:
                gone.discard(a)
                self.presence.append({"agent": a, "tick": self.tick, "event": "back"})
                log.warning("agent %s is back at tick %d", a, self.tick)

    def _append_row(self) -> None:
        """The drones' positions now, a row of the trajectory, and (relaying motion capture)
        which of them the bridge says fly."""
        self.traj.append(self.x)
        self.flying.append(self.links_lost.flying(self.ids) if self.mocap is not None else None)

    def _airborne(self) -> list[list[bool]] | None:
        """Per row, whether each drone flew (`LinksLost.flying`), rows before the bridge's
        first status on the ground; None when no bridge was heard (the drones' own simulation,
        or a bridge that publishes no status): then every row counts."""
        if all(row is None for row in self.flying):
            return None
        grounded = [False] * len(self.ids)
        return [grounded if row is None else row for row in self.flying]

    def _record(self, reason: str) -> dict:
        """The run record (JSON-ready) of the episode flown."""
        return {
            "scenario": self.scenario.name,
            "clock": self.cfg.clock,
            "mode": self.cfg.mode,
            "ids": self.ids,
            "dt_s": self.scenario.limits.dt_s,
            "steps": len(self.acts),
            "reason": reason,
            "positions": self.traj.tolist(),
            "airborne": self._airborne(),
            "actions": self.acts.tolist(),
            "ess": self.ess_log.tolist(),
            "beta_kl": self.planner_log.tolist(),
            "in_force": self.in_force,
            "changes": self.changes,
            "goals": self.goals.tolist(),
            "reached_step": self.reached.tolist(),
            "lost_at_step": self.lost_at,
            "presence": self.presence,
            "rejected_poses": {a: g.rejected for a, g in self.gates.items() if g.rejected},
            "reacquired_tracks": {a: g.reacquired for a, g in self.gates.items() if g.reacquired},
            "bad_messages": self.bad.snapshot(),
            "wall_time_s": time.monotonic() - self.t0,
        }

    def _all_at_goal(self) -> bool:
        """Every drone at its goal, but those whose link is lost (`LinksLost`)."""
        tol = self.scenario.episode.goal_tolerance_m
        lost = self.links_lost.snapshot()
        flown = np.array([a not in lost for a in self.ids])
        at = np.linalg.norm(self.x - self.goals, axis=1) <= tol
        return bool(flown.any() and at[flown].all())
