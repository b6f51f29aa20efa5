"""`sim-world`: the world process. It serves the map, steps the simulation every ``dt``, applies
each drone's latest plan and publishes the state every tick.

    sim-world --scenario swap-gap [--clock free|lockstep] [--record run.json] [bus flags]

Clocks:

- ``free`` (default, as in flight): ticks follow the wall clock; each drone executes its latest
  plan shifted by the plan's age (the step ``tick - plan.tick``); a drone without a fresh plan
  holds its position.
- ``lockstep`` (reproducible runs): before stepping, the world waits for every live agent's
  final plan for the current tick (IBR round N_IBR), up to ``--deadline-s``.

The episode ends when every drone is at its goal (if the scenario stops at the goal) or after T
steps. The run record (JSON) holds the trajectory and what happened on the way.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import secrets
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.planner.dynamics import clip_speed
from agent.planner.episode import plan_at_age
from bus_schemas import keys
from bus_schemas.commands import ESTOP
from bus_schemas.messages import (
    Command,
    CommandAck,
    DroneState,
    Plan,
    WorldState,
    encode,
)
from runtime.poses import DEFAULT_MAX_ACCEL_MPS2, DEFAULT_MAX_SPEED_MPS, PoseGate
from runtime.process import (
    BadMessages,
    Receiver,
    answer_command,
    liveliness_change,
    plan_from_sample,
    stop_on_signals,
)
from runtime.session import (
    BusConfig,
    BusConfigError,
    add_bus_arguments,
    bus_from_args,
    open_session,
)
from runtime.supervision import Supervisor
from scenario.files import Scenario, ScenarioError, load_scenario
from scenario.groundtruth import World
from scenario.worldmap import world_map
from sim_world.mocap import MocapError, PoseSource, open_pose_source

log = logging.getLogger("sim-world")


@dataclass(frozen=True)
class WorldConfig:
    """Options of `sim-world`.

    Attributes:
        scenario: shipped name or TOML path. clock: ``free`` or ``lockstep``.
        record: where to write the run record (JSON), or None.
        deadline_s: lockstep: longest wait for the agents' plans of one tick.
        start_timeout_s: longest wait for every agent to come alive before tick 0.
        bus: how to reach the bus. mode: ``sim`` or ``mocap``. mocap_type, mocap_host: the
            motion-capture source, or mocap_config: a Crazyswarm2 ``motion_capture.yaml``.
        tracking_lost_s: a pose older than this is not tracked.
        max_speed_mps, max_accel_mps2: ``mocap`` mode: a pose implying more is a glitch.
        state_rate_hz: free clock: states per second, between and at ticks (None: 100 Hz in
            ``mocap`` mode, where a Crazyflie's estimator wants its pose that often; once per
            tick in ``sim`` mode, where the drones move only at ticks, unless asked for).
    """

    scenario: str
    clock: str = "free"
    record: Path | None = None
    deadline_s: float = 10.0
    start_timeout_s: float = 60.0
    bus: BusConfig = field(default_factory=BusConfig)
    mode: str = "sim"
    mocap_type: str = "mock"
    mocap_host: str = ""
    mocap_config: Path | None = None
    tracking_lost_s: float = 0.3
    state_rate_hz: float | None = None
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS
    max_accel_mps2: float = DEFAULT_MAX_ACCEL_MPS2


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

    def __init__(self, cfg: WorldConfig, scenario: Scenario, stop: threading.Event) -> None:
        self.cfg, self.scenario, self.stop = cfg, scenario, stop
        self.ids = scenario.ids
        self.world = World(scenario.obstacles, scenario.drone_radius_m)
        self.goals = scenario.goals()
        self.bad = BadMessages(log)
        self.plans = _Plans(self.ids, scenario.episode.horizon_steps, self.bad)
        self.alive = _Alive()
        self.estop = threading.Event()
        self.map_bytes = encode(world_map(scenario, cfg.clock))
        n = len(self.ids)
        self.x = scenario.starts().astype(np.float64)
        self.v = np.zeros_like(self.x)
        self.tracked = np.ones(n, dtype=bool)
        self.collided = np.zeros(n, dtype=bool)
        self.reached = np.full(n, -1)
        self.lost_at: dict[str, int] = {}  # the first loss of each agent
        self.presence: list[dict] = []  # every loss and return: agent, tick, "lost" / "back"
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
        self.planner_log: list[list[list[float | None]]] = []  # per tick, per drone: beta, KL
        self.in_force: dict[str, dict] = {}  # per drone: prior, beta, budget, goal
        self.changes: dict[str, list[dict]] = {a: [] for a in self.ids}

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
        import zenoh

        session.declare_queryable(keys.WORLD_MAP, self._serve_map)
        session.declare_queryable(keys.WORLD_CMD, self._on_command)
        ring = session.declare_subscriber(keys.ALL_PLANS, zenoh.handlers.RingChannel(4096))
        self.receiver = Receiver(ring, self.plans.on_sample, log, "plans")
        self.receiver.start()
        session.liveliness().declare_subscriber(keys.ALL_ALIVE, self.alive.on_sample, history=True)
        self.pub = session.declare_publisher(
            keys.WORLD_STATE,
            encoding="application/msgpack",
            congestion_control=zenoh.CongestionControl.BLOCK
            if self.cfg.clock == "lockstep"
            else zenoh.CongestionControl.DROP,
            express=True,
        )

    def _state(self, done: bool = False, why: str = "") -> bytes:
        live = self.alive.snapshot()
        drones = [
            DroneState(
                id=a,
                position=tuple(self.x[i].tolist()),
                velocity=tuple(self.v[i].tolist()),
                collided=bool(self.collided[i]),
                reached=bool(self.reached[i] >= 0),
                alive=a in live,
                tracked=bool(self.tracked[i]),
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
        while not self.stop.is_set() and not set(self.ids) <= self.alive.snapshot():
            missing = sorted(set(self.ids) - self.alive.snapshot())
            now = time.monotonic()
            if now - t_wait > self.cfg.start_timeout_s:
                log.warning(
                    "starting without %s: not alive after %.0f s",
                    ", ".join(missing),
                    self.cfg.start_timeout_s,
                )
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
            self.stop.wait(0.05)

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
            if time.monotonic() - last_put >= 0.2:
                if self.mocap is not None:
                    self._read_poses()
                self.pub.put(self._state())
                last_put = time.monotonic()
            self.stop.wait(0.02)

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
        loses its track if no good one comes within ``tracking_lost_s``.
        """
        assert self.mocap is not None
        poses, now = self.mocap.snapshot(), time.monotonic()
        x_new = self.x.copy()
        for i, a in enumerate(self.ids):
            p = poses.get(a)
            if p is not None and p[1] != self._pose_t.get(a):
                self._pose_t[a] = p[1]
                if self.gates[a].check(p[0], p[1]):
                    x_new[i] = p[0]
            good = self.gates[a].last_t
            self.tracked[i] = good is not None and now - good <= self.cfg.tracking_lost_s
        self.v = (x_new - self.x) / max(now - self._last_read, 1e-3)
        self.x, self._last_read = x_new, now

    def _wait_for_poses(self) -> None:
        """Before the clock starts in ``mocap`` mode: a pose of every drone, so that tick 0 is
        where the drones really are (up to ``start_timeout_s``)."""
        t_end = time.monotonic() + self.cfg.start_timeout_s
        while not self.stop.is_set() and time.monotonic() < t_end:
            missing = set(self.ids) - set(self.mocap.snapshot())
            if not missing:
                break
            self.stop.wait(0.02)
        else:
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
        cfg, ep = self.cfg, self.scenario.episode
        reason = "stopped"
        with open_session(cfg.bus) as session:
            supervisor = Supervisor(session, self.stop, log, who="sim-world")
            supervisor.start()
            self._declare(session)
            t_wait = time.monotonic()
            self._wait_for_agents()
            try:
                if cfg.mode == "mocap":
                    self.mocap = open_pose_source(cfg.mocap_type, cfg.mocap_host, cfg.mocap_config)
                    self._wait_for_poses()
                self._wait_for_first_plans(t_wait)
                traj, acts, ess_log = [self.x.copy()], [], []
                seen_alive = self.alive.snapshot()
                gone: set[str] = set()
                t0 = time.monotonic()
                while not self.stop.is_set() and not self.estop.is_set():
                    self.pub.put(self._state())
                    if cfg.clock == "lockstep":
                        snapshot = self._lockstep_plans()
                    else:
                        snapshot = self._free_plans(t0)
                    if self.stop.is_set() or self.estop.is_set():
                        break
                    live = self.alive.snapshot()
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
                    seen_alive |= live
                    # A lost agent's plan is not executed, however fresh: its drone holds.
                    snapshot = {a: p for a, p in snapshot.items() if a in live}
                    ess_log.append(self._advance(snapshot))
                    traj.append(self.x.copy())
                    acts.append(self.v.copy())
                    if ep.stop_at_goal and self._all_at_goal():
                        reason = "all drones at their goals"
                        break
                    if self.tick >= ep.steps:
                        reason = f"{ep.steps} steps"
                        break
            finally:
                if self.mocap is not None:
                    self.mocap.close()
            supervisor.close()
            if self.estop.is_set():
                reason = "emergency stop"
            elif supervisor.reason:
                reason = f"stopped at tick {self.tick}: {supervisor.reason}"
            elif self.stop.is_set():
                reason = "interrupted"
            self.pub.put(self._state(done=True, why=reason))
            time.sleep(0.3)  # let the last state and any command reply leave before closing
        self.receiver.join(timeout=2.0)  # the session closed; see agent/node.py
        return {
            "scenario": self.scenario.name,
            "clock": cfg.clock,
            "mode": cfg.mode,
            "ids": self.ids,
            "dt_s": self.scenario.limits.dt_s,
            "steps": len(acts),
            "reason": reason,
            "positions": np.array(traj).tolist(),
            "actions": np.array(acts).reshape(-1, len(self.ids), 3).tolist(),
            "ess": ess_log,
            "beta_kl": self.planner_log,
            "in_force": self.in_force,
            "changes": self.changes,
            "goals": self.goals.tolist(),
            "reached_step": self.reached.tolist(),
            "lost_at_step": self.lost_at,
            "presence": self.presence,
            "rejected_poses": {a: g.rejected for a, g in self.gates.items() if g.rejected},
            "bad_messages": self.bad.snapshot(),
            "wall_time_s": time.monotonic() - t0,
        }

    def _all_at_goal(self) -> bool:
        tol = self.scenario.episode.goal_tolerance_m
        return bool((np.linalg.norm(self.x - self.goals, axis=1) <= tol).all())


def run_world(cfg: WorldConfig, scenario: Scenario, stop: threading.Event) -> dict:
    """Run the episode on the bus; return the run record."""
    return WorldRun(cfg, scenario, stop).run()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `sim-world` console script."""
    d = WorldConfig
    p = argparse.ArgumentParser(
        prog="sim-world", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--scenario", required=True, help="shipped scenario name or TOML path")
    p.add_argument("--clock", choices=["free", "lockstep"], default=d.clock, help="see above")
    p.add_argument("--record", type=Path, help="write the run record (JSON) here")
    p.add_argument(
        "--deadline-s", type=float, default=d.deadline_s, help="lockstep: wait per tick at most"
    )
    p.add_argument(
        "--start-timeout-s", type=float, default=d.start_timeout_s, help="wait for the agents"
    )
    p.add_argument("--steps", type=int, help="override T")
    p.add_argument(
        "--stop-at-goal",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="end the episode when every drone is at its goal (default: as the scenario says); "
        "--no-stop-at-goal keeps the drones flying (holding at their goals) for all T steps",
    )
    p.add_argument("--seed", type=int, help="override the run seed")
    p.add_argument("--samples", type=int, metavar="D", help="override D for every agent")
    p.add_argument("--prior", metavar="SPEC", help="override every agent's prior")
    p.add_argument("--beta", type=float, help="override every agent's beta")
    p.add_argument(
        "--kl-budget-bits", type=float, metavar="K", help="give every agent an information budget"
    )
    p.add_argument(
        "--world-mode",
        choices=["sim", "mocap"],
        default=d.mode,
        help="sim: simulate the drones; mocap: relay motion-capture poses",
    )
    p.add_argument(
        "--mocap-type",
        default=d.mocap_type,
        help="motioncapture backend: mock, vicon, optitrack, qualisys, vrpn, ...",
    )
    p.add_argument(
        "--mocap-host",
        default="",
        help="backend host, or for mock its rigid bodies: 'cf1(x,y,z,qx,qy,qz,qw);...'",
    )
    p.add_argument(
        "--mocap-config",
        type=Path,
        metavar="YAML",
        help="mocap: Crazyswarm2's motion_capture.yaml (type, hostname; docs/crazyswarm2.md)",
    )
    p.add_argument(
        "--tracking-lost-s",
        type=float,
        default=d.tracking_lost_s,
        help="mocap: a pose older than this is lost",
    )
    p.add_argument(
        "--state-rate-hz",
        type=float,
        default=d.state_rate_hz,
        help="free clock: publish states this often, whatever the planner's step "
        "(default: 100 in mocap mode, once a tick in sim mode)",
    )
    p.add_argument(
        "--max-speed-mps",
        type=float,
        default=d.max_speed_mps,
        help="mocap: a pose implying a faster drone is dropped as a glitch",
    )
    p.add_argument(
        "--max-accel-mps2",
        type=float,
        default=d.max_accel_mps2,
        help="mocap: likewise for the acceleration",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log more")
    add_bus_arguments(p, identity="world")
    args = p.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s sim-world %(levelname)s %(message)s",
    )
    if args.mocap_config is not None and not args.mocap_config.is_file():
        p.error(f"--mocap-config: {args.mocap_config}: no such file")
    if args.world_mode == "mocap" and args.clock == "lockstep":
        p.error("--clock lockstep waits for plans; real drones do not wait: use --clock free")
    for flag, value in (
        ("--max-speed-mps", args.max_speed_mps),
        ("--max-accel-mps2", args.max_accel_mps2),
    ):
        if not (math.isfinite(value) and value > 0):
            p.error(f"{flag} must be a finite number > 0, got {value}")
    if args.state_rate_hz is not None and not 1.0 <= args.state_rate_hz <= 1000.0:
        p.error(f"--state-rate-hz must be in 1..1000, got {args.state_rate_hz}")
    try:
        cfg = WorldConfig(
            scenario=args.scenario,
            clock=args.clock,
            record=args.record,
            deadline_s=args.deadline_s,
            start_timeout_s=args.start_timeout_s,
            bus=bus_from_args(args, identity="world"),
            mode=args.world_mode,
            mocap_type=args.mocap_type,
            mocap_host=args.mocap_host,
            mocap_config=args.mocap_config,
            tracking_lost_s=args.tracking_lost_s,
            state_rate_hz=args.state_rate_hz,
            max_speed_mps=args.max_speed_mps,
            max_accel_mps2=args.max_accel_mps2,
        )
        scenario = load_scenario(cfg.scenario).with_overrides(
            steps=args.steps,
            stop_at_goal=args.stop_at_goal,
            seed=args.seed,
            num_samples=args.samples,
            prior=args.prior,
            beta=args.beta,
            kl_budget_bits=args.kl_budget_bits,
        )
        if cfg.record is not None and not cfg.record.parent.is_dir():
            raise ScenarioError(f"--record: folder {str(cfg.record.parent)!r} does not exist")
        with stop_on_signals() as stop:
            record = run_world(cfg, scenario, stop)
    except (ScenarioError, BusConfigError, MocapError) as e:
        print(f"sim-world: error: {e}", file=sys.stderr)
        return 2
    if cfg.record is not None:
        cfg.record.write_text(json.dumps(record))
    print(
        f"sim-world: {scenario.name} ended after {record['steps']} steps: {record['reason']}"
        + (
            f"; run record in {cfg.record} (coordinator summary {cfg.record})" if cfg.record else ""
        ),
        file=sys.stderr,
    )
    return 130 if record["reason"] == "interrupted" else 0


if __name__ == "__main__":
    sys.exit(main())
