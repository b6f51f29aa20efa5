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
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.planner.dynamics import clip_speed
from bus_schemas import keys
from bus_schemas.messages import (
    Command,
    CommandAck,
    DroneState,
    Plan,
    WorldState,
    encode,
)
from bus_schemas.process import (
    BadMessages,
    Receiver,
    answer_command,
    liveliness_change,
    plan_from_sample,
    stop_on_signals,
)
from bus_schemas.session import (
    BusConfig,
    BusConfigError,
    add_bus_arguments,
    bus_from_args,
    open_session,
)
from sim_world.scenario import Scenario, ScenarioError, load_scenario
from sim_world.world import World
from sim_world.worldmap import world_map

log = logging.getLogger("sim-world")


@dataclass(frozen=True)
class WorldConfig:
    """Options of `sim-world`.

    Attributes:
        scenario: shipped name or TOML path. clock: ``free`` or ``lockstep``.
        record: where to write the run record (JSON), or None.
        deadline_s: lockstep: longest wait for the agents' plans of one tick.
        start_timeout_s: longest wait for every agent to come alive before tick 0.
        steps: override of T. bus: how to reach the bus.
    """

    scenario: str
    clock: str = "free"
    record: Path | None = None
    deadline_s: float = 10.0
    start_timeout_s: float = 60.0
    steps: int | None = None
    bus: BusConfig = field(default_factory=BusConfig)
    mode: str = "sim"
    mocap_type: str = "mock"
    mocap_host: str = ""
    tracking_lost_s: float = 0.3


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


def _step_drones(
    x: np.ndarray, plans: dict[str, Plan], ids: list[str], tick: int, scenario: Scenario
) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Apply each drone's latest plan, shifted by its age; hold without a fresh one."""
    H = scenario.episode.horizon_steps
    a = np.zeros_like(x)
    ess = []
    for i, agent in enumerate(ids):
        p = plans.get(agent)
        age = tick - p.tick if p is not None else -1
        if p is not None and 0 <= age < H:
            a[i] = p.actions.to_numpy("actions", (H, 3))[age]
        ess.append(float(p.ess) if p is not None else 0.0)
    a = clip_speed(a, scenario.limits)  # plans are decoded untrusted input: keep them feasible
    return x + scenario.limits.dt_s * a, a, ess


class MocapRelay:
    """Reads rigid bodies through the `motioncapture` library (Vicon, OptiTrack, Qualisys,
    VRPN, ..., and its ``mock`` backend) on its own thread; bodies are named like the drones."""

    def __init__(self, kind: str, host: str) -> None:
        import motioncapture

        try:
            args = {"rigid_bodies": host} if kind == "mock" else {"hostname": host}
            self._mc = motioncapture.connect(kind, args)
        except Exception as e:  # the library raises RuntimeError and others
            raise ScenarioError(f"--mocap-type {kind}: cannot connect to {host!r} ({e})") from None
        self.poses: dict[str, tuple[np.ndarray, float]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop reading and release the library's connection (before the process exits: its
        C++ side aborts if torn down under a waiting thread)."""
        self._stop.set()
        self._thread.join(timeout=5)
        del self._mc

    def _run(self) -> None:
        while not self._stop.is_set():
            self._mc.waitForNextFrame()
            now = time.monotonic()
            bodies = {
                name: np.array(b.position, dtype=np.float64)
                for name, b in self._mc.rigidBodies.items()
            }
            with self._lock:
                for name, p in bodies.items():
                    if np.isfinite(p).all():
                        self.poses[name] = (p, now)

    def snapshot(self) -> dict[str, tuple[np.ndarray, float]]:
        with self._lock:
            return dict(self.poses)


def run_world(cfg: WorldConfig, scenario: Scenario, stop: threading.Event) -> dict:
    """Run the episode on the bus; return the run record."""
    import zenoh

    ids = scenario.ids
    H, T = scenario.episode.horizon_steps, scenario.episode.steps
    n_ibr = scenario.episode.n_ibr
    world = World(scenario.obstacles, scenario.drone_radius_m)
    goals = scenario.goals()
    bad = BadMessages(log)
    plans = _Plans(ids, H, bad)
    alive = _Alive()
    map_bytes = encode(world_map(scenario, cfg.clock))
    lock_block = (
        zenoh.CongestionControl.BLOCK if cfg.clock == "lockstep" else zenoh.CongestionControl.DROP
    )

    def serve_map(query) -> None:
        with query:
            query.reply(keys.WORLD_MAP, map_bytes, encoding="application/msgpack")

    estop = threading.Event()

    def world_command(cmd: Command) -> CommandAck:
        if cmd.kind != "estop":
            return CommandAck(
                cmd_id=cmd.cmd_id,
                agent_id="world",
                ok=False,
                message=f"the world takes estop only, not {cmd.kind}",
            )
        estop.set()
        log.warning("emergency stop: every drone holds and the episode ends")
        return CommandAck(cmd_id=cmd.cmd_id, agent_id="world", ok=True, message="stopped")

    def on_command(query) -> None:
        answer_command(query, keys.WORLD_CMD, "world", bad, world_command)

    record: dict = {
        "scenario": scenario.name,
        "clock": cfg.clock,
        "ids": ids,
        "dt_s": scenario.limits.dt_s,
    }
    with open_session(cfg.bus) as session:
        session.declare_queryable(keys.WORLD_MAP, serve_map)
        session.declare_queryable(keys.WORLD_CMD, on_command)
        ring = session.declare_subscriber(keys.ALL_PLANS, zenoh.handlers.RingChannel(4096))
        receiver = Receiver(ring, plans.on_sample, log, "plans")
        receiver.start()
        session.liveliness().declare_subscriber(keys.ALL_ALIVE, alive.on_sample, history=True)
        pub = session.declare_publisher(
            keys.WORLD_STATE,
            encoding="application/msgpack",
            congestion_control=lock_block,
            express=True,
        )
        t_wait = time.monotonic()
        while not stop.is_set() and not set(ids) <= alive.snapshot():
            if time.monotonic() - t_wait > cfg.start_timeout_s:
                missing = sorted(set(ids) - alive.snapshot())
                log.warning(
                    "starting without %s: not alive after %.0f s", missing, cfg.start_timeout_s
                )
                break
            stop.wait(0.05)
        x = scenario.starts().astype(np.float64)
        mocap = MocapRelay(cfg.mocap_type, cfg.mocap_host) if cfg.mode == "mocap" else None
        tracked = np.ones(len(ids), dtype=bool)
        traj, acts, ess_log = [x.copy()], [], []
        reached = np.full(len(ids), -1)
        collided = np.zeros(len(ids), dtype=bool)
        lost_at: dict[str, int] = {}
        seen_alive = alive.snapshot()
        v = np.zeros_like(x)
        t0 = time.monotonic()
        reason = "stopped"
        tick = 0

        def state(tick: int, done: bool = False, why: str = "") -> bytes:
            live = alive.snapshot()
            drones = [
                DroneState(
                    id=a,
                    position=tuple(x[i].tolist()),
                    velocity=tuple(v[i].tolist()),
                    collided=bool(collided[i]),
                    reached=bool(reached[i] >= 0),
                    alive=a in live,
                    tracked=bool(tracked[i]),
                )
                for i, a in enumerate(ids)
            ]
            return encode(
                WorldState(
                    tick=tick,
                    t_s=tick * scenario.limits.dt_s,
                    stamp_ns=time.time_ns(),
                    clock=cfg.clock,
                    mode=cfg.mode,
                    drones=drones,
                    done=done,
                    reason=why,
                )
            )

        while not stop.is_set() and not estop.is_set():
            pub.put(state(tick))
            if cfg.clock == "lockstep":
                deadline = time.monotonic() + cfg.deadline_s
                last_put = time.monotonic()
                with plans.cond:
                    while not stop.is_set():
                        live = alive.snapshot()
                        waiting = [
                            a
                            for a in ids
                            if a in live
                            and not (
                                a in plans.latest
                                and plans.latest[a].tick == tick
                                and plans.latest[a].ibr_round >= n_ibr
                            )
                        ]
                        if not waiting:
                            break
                        now = time.monotonic()
                        if now > deadline:
                            log.warning(
                                "tick %d: no final plan from %s within %.1f s; they hold",
                                tick,
                                waiting,
                                cfg.deadline_s,
                            )
                            break
                        if now - last_put > 0.5:  # a late subscriber may have missed the state
                            plans.cond.release()
                            try:
                                pub.put(state(tick))
                            finally:
                                plans.cond.acquire()
                            last_put = now
                        plans.cond.wait(0.05)
                    snapshot = dict(plans.latest)
            else:
                stop.wait(max(0.0, t0 + (tick + 1) * scenario.limits.dt_s - time.monotonic()))
                with plans.cond:
                    snapshot = dict(plans.latest)
            if stop.is_set() or estop.is_set():
                break
            live = alive.snapshot()
            for a in ids:
                if a in seen_alive and a not in live and a not in lost_at:
                    lost_at[a] = tick
                    log.warning("agent %s lost at tick %d: its drone holds", a, tick)
            seen_alive |= live
            # A lost agent's plan is not executed, however fresh: its drone holds.
            snapshot = {a: p for a, p in snapshot.items() if a in live}
            if mocap is None:
                x, v, ess = _step_drones(x, snapshot, ids, tick, scenario)
            else:  # the drones fly themselves: the world relays where they are
                poses, now = mocap.snapshot(), time.monotonic()
                x_new = x.copy()
                for i, a in enumerate(ids):
                    p = poses.get(a)
                    tracked[i] = p is not None and now - p[1] <= cfg.tracking_lost_s
                    if p is not None:
                        x_new[i] = p[0]
                v = (x_new - x) / scenario.limits.dt_s
                x = x_new
                ess = [float(snapshot[a].ess) if a in snapshot else 0.0 for a in ids]
            tick += 1
            collided = world.collisions(x)
            at_goal = np.linalg.norm(x - goals, axis=1) <= scenario.episode.goal_tolerance_m
            reached[(reached < 0) & at_goal] = tick
            traj.append(x.copy())
            acts.append(v.copy())
            ess_log.append(ess)
            if scenario.episode.stop_at_goal and at_goal.all():
                reason = "all drones at their goals"
                break
            if tick >= T:
                reason = f"{T} steps"
                break
        if estop.is_set():
            reason = "emergency stop"
        elif stop.is_set():
            reason = "interrupted"
        if mocap is not None:
            mocap.close()
        pub.put(state(tick, done=True, why=reason))
        time.sleep(0.3)  # let the last state and any command reply leave before the session closes
    receiver.join(timeout=2.0)  # the session closed; see agent/node.py
    record.update(
        {
            "steps": len(acts),
            "reason": reason,
            "positions": np.array(traj).tolist(),
            "actions": np.array(acts).reshape(-1, len(ids), 3).tolist(),
            "ess": ess_log,
            "reached_step": reached.tolist(),
            "lost_at_step": lost_at,
            "bad_messages": bad.snapshot(),
            "wall_time_s": time.monotonic() - t0,
        }
    )
    return record


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `sim-world` console script."""
    p = argparse.ArgumentParser(
        prog="sim-world", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--scenario", required=True, help="shipped scenario name or TOML path")
    p.add_argument("--clock", choices=["free", "lockstep"], default="free", help="see above")
    p.add_argument("--record", type=Path, help="write the run record (JSON) here")
    p.add_argument("--deadline-s", type=float, default=10.0, help="lockstep: wait per tick at most")
    p.add_argument(
        "--start-timeout-s", type=float, default=60.0, help="wait for the agents at most"
    )
    p.add_argument("--steps", type=int, help="override T")
    p.add_argument(
        "--world-mode",
        choices=["sim", "mocap"],
        default="sim",
        help="sim: simulate the drones; mocap: relay motion-capture poses",
    )
    p.add_argument(
        "--mocap-type",
        default="mock",
        help="motioncapture backend: mock, vicon, optitrack, qualisys, vrpn, ...",
    )
    p.add_argument(
        "--mocap-host",
        default="",
        help="backend host, or for mock its rigid bodies: 'cf1(x,y,z,qx,qy,qz,qw);...'",
    )
    p.add_argument(
        "--tracking-lost-s", type=float, default=0.3, help="mocap: a pose older than this is lost"
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log more")
    add_bus_arguments(p)
    args = p.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s sim-world %(levelname)s %(message)s",
    )
    try:
        cfg = WorldConfig(
            scenario=args.scenario,
            clock=args.clock,
            record=args.record,
            deadline_s=args.deadline_s,
            start_timeout_s=args.start_timeout_s,
            steps=args.steps,
            bus=bus_from_args(args),
            mode=args.world_mode,
            mocap_type=args.mocap_type,
            mocap_host=args.mocap_host,
            tracking_lost_s=args.tracking_lost_s,
        )
        scenario = load_scenario(cfg.scenario).with_overrides(steps=cfg.steps)
        if cfg.record is not None and not cfg.record.parent.is_dir():
            raise ScenarioError(f"--record: folder {str(cfg.record.parent)!r} does not exist")
        sys.setswitchinterval(0.0001)  # as in the agent: let Zenoh's callbacks in promptly
        with stop_on_signals() as stop:
            record = run_world(cfg, scenario, stop)
    except (ScenarioError, BusConfigError) as e:
        print(f"sim-world: error: {e}", file=sys.stderr)
        return 2
    if cfg.record is not None:
        cfg.record.write_text(json.dumps(record))
    return 130 if record["reason"] == "interrupted" else 0


if __name__ == "__main__":
    sys.exit(main())
