"""A live 3D view of a run in the rerun viewer, or a recording of it as a ``.rrd`` file.

    coordinator view [--save run.rrd] [--spawn | --no-spawn] [--duration-s S] [bus flags]

`run_view` subscribes to the bus and logs, on a ``tick`` timeline (the world's tick, a
sequence) and a ``wall`` timeline (receive time):

    world/drones/<id>     Points3D: the drone, labelled with its id and what is special about it
    world/goals/<id>      Points3D: its goal (the map's, then the one its status reports)
    world/plans/<id>      LineStrips3D: its current mean plan, from the plan's origin
    world/obstacles/spheres, world/obstacles/boxes   Ellipsoids3D, Boxes3D (static)
    world/bounds          Boxes3D, a wireframe (static)
    events                TextLog: lost and back, state and flight-phase changes, world restarts

Colours: the prior kind of the drone's latest plan (informed green, uniform blue, gaussian
orange, other grey); a lost agent (its liveliness token gone while the episode runs) is dark
grey and labelled LOST (one that leaves after the episode ended is labelled done), a
collided drone red; paused, landing, stopped and waiting agents, a drone the motion capture lost
(untracked) and the Crazyflie's flight phase (from ``ibr/deploy/status``; a stopped Crazyflie is
red) are named in the label, and a stopped agent is drawn faded.

Zenoh callbacks only put the bytes into a bounded queue (full: dropped and counted); the
calling thread decodes them and logs to rerun. A message that does not decode is counted by
reason in `ViewStats.bad` and never stops the view.

Analytics: rerun 0.41's analytics run in the viewer and the ``rerun`` CLI, not in the SDK. They
honour no ``RERUN_ANALYTICS`` variable; the pipeline turns itself off when the user's config says
so (``rerun analytics disable``) or when ``CI`` is set, and ``FORCE_RERUN_ANALYTICS`` forces it
on. The viewer `run_view` spawns gets ``CI=1`` and no ``FORCE_RERUN_ANALYTICS`` (`viewer_env`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from bus_schemas import keys
from bus_schemas.ids import InvalidAgentIdError
from bus_schemas.messages import (
    AgentStatus,
    DeployStatus,
    Plan,
    SchemaError,
    WorldMap,
    WorldState,
    decode,
)
from coordinator.palette import (
    ALERT_PHASES,
    BOUNDS_COLOUR,
    COLLIDED_COLOUR,
    LOST_COLOUR,
    OBSTACLE_COLOUR,
    OTHER_COLOUR,
    PRIOR_COLOURS,
    prior_kind_of,
)
from coordinator.viewer import (
    DEFAULT_VIEWER_PORT,
    ViewError,
    spawn_viewer,
)
from runtime.process import WorldMapUnavailableError, fetch_world_map

log = logging.getLogger("coordinator.view")

APPLICATION_ID = "informed-br"


@dataclass
class ViewStats:
    """What a view saw and logged.

    Attributes:
        world_states, plans, statuses, deploy_statuses: messages decoded and logged. maps: world
        maps fetched. bad: refused messages by reason (SchemaError kinds, ``bad-id``,
        ``wrong-sender``, ``handler-error``). dropped: samples dropped because the queue was
        full. drones: the drone ids seen. lost: agents whose liveliness token went.
    """

    world_states: int = 0
    plans: int = 0
    statuses: int = 0
    deploy_statuses: int = 0
    maps: int = 0
    dropped: int = 0
    bad: Counter[str] = field(default_factory=Counter)
    drones: set[str] = field(default_factory=set)
    lost: set[str] = field(default_factory=set)

    @property
    def bad_total(self) -> int:
        return sum(self.bad.values())


@dataclass
class _Drone:
    id: str
    position: tuple[float, float, float] | None = None
    goal: tuple[float, float, float] | None = None
    prior_kind: str = ""
    state: str = ""  # AgentStatus.state
    alive: bool | None = None  # None: no liveliness news yet
    phase: str = ""  # the Crazyflie's flight phase, if one flies for this agent
    collided: bool = False
    reached: bool = False
    tracked: bool = True  # mocap: the world has a fresh pose of it
    plan_line: np.ndarray | None = None
    finished: bool = False  # its agent left after the episode ended: done, not lost


def drone_colour(d: _Drone) -> tuple[int, ...]:
    """The drone's colour: its prior kind, overridden by lost, collided or an alert phase."""
    if d.alive is False and not d.finished:
        return LOST_COLOUR
    if d.collided or d.phase in ALERT_PHASES:
        return COLLIDED_COLOUR
    rgb = PRIOR_COLOURS.get(d.prior_kind, OTHER_COLOUR)
    return (*rgb, 90) if d.state == "stopped" else rgb


def drone_label(d: _Drone) -> str:
    """``cf1``, ``cf2 LOST``, ``cf1 paused``, ``cf3 landing [cf: landing]``, ``cf4 untracked``."""
    parts = [d.id]
    if d.finished:
        parts.append("done")
    elif d.alive is False:
        parts.append("LOST")
    elif d.state and d.state != "planning":
        parts.append(d.state)
    if d.collided:
        parts.append("collided")
    elif d.reached:
        parts.append("at goal")
    if not d.tracked:
        parts.append("untracked")
    if d.phase:
        parts.append(f"[cf: {d.phase}]")
    return " ".join(parts)


class _View:
    def __init__(self, session, rec, stats: ViewStats, queue_size: int) -> None:
        self.session = session
        self.rec = rec
        self.stats = stats
        self.q: queue.Queue = queue.Queue(maxsize=queue_size)
        self.drones: dict[str, _Drone] = {}
        self.world: WorldMap | None = None
        self.epoch: int | None = None
        self.tick = 0
        self.horizon: int | None = None
        self.next_map_try = 0.0
        self.ended = False

    # Zenoh callbacks: enqueue only.
    def put(self, item: tuple) -> None:
        try:
            self.q.put_nowait(item)
        except queue.Full:
            self.stats.dropped += 1

    def on_sample(self, kind: str):
        def cb(sample) -> None:
            self.put((kind, str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

        return cb

    def on_alive(self, sample) -> None:

        put = sample.kind == zenoh.SampleKind.PUT
        self.put(("alive", str(sample.key_expr), put, time.time_ns()))

    # Logging, on the calling thread.
    def drone(self, agent_id: str) -> _Drone:
        d = self.drones.get(agent_id)
        if d is None:
            d = self.drones[agent_id] = _Drone(agent_id)
            self.stats.drones.add(agent_id)
        return d

    def set_time(self, t_ns: int, tick: int | None = None) -> None:
        self.rec.set_time("tick", sequence=max(0, self.tick if tick is None else tick))
        self.rec.set_time("wall", timestamp=np.datetime64(t_ns, "ns"))

    def event(self, text: str, level: str = "INFO") -> None:
        import rerun as rr

        self.rec.log("events", rr.TextLog(text, level=level))

    def log_drone(self, d: _Drone, *, restyle: bool = True) -> None:
        """Log the drone; ``restyle`` also re-logs its plan, in the drone's new colour."""
        import rerun as rr

        if d.position is None:
            return
        radius = self.world.drone_radius_m if self.world is not None else 0.07
        colour = drone_colour(d)
        self.rec.log(
            f"world/drones/{d.id}",
            rr.Points3D(
                [d.position],
                radii=max(radius, 0.05),
                colors=[colour],
                labels=[drone_label(d)],
                show_labels=True,
            ),
        )
        if restyle and d.plan_line is not None:
            self.log_plan(d)

    def log_plan(self, d: _Drone) -> None:
        import rerun as rr

        colour = drone_colour(d)
        self.rec.log(
            f"world/plans/{d.id}",
            rr.LineStrips3D([d.plan_line], colors=[colour[:3]], radii=0.012),
        )

    def log_goal(self, d: _Drone) -> None:
        import rerun as rr

        if d.goal is None:
            return
        rgb = PRIOR_COLOURS.get(d.prior_kind, OTHER_COLOUR)
        self.rec.log(
            f"world/goals/{d.id}",
            rr.Points3D(
                [d.goal],
                radii=0.05,
                colors=[(*rgb, 140)],
                labels=[f"{d.id} goal"],
                show_labels=False,
            ),
        )

    def log_map(self, m: WorldMap) -> None:
        import rerun as rr

        self.world = m
        self.horizon = m.horizon_steps
        self.stats.maps += 1
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        b = np.array(m.bounds, dtype=float)
        self.rec.log(
            "world/bounds",
            rr.Boxes3D(
                mins=[b[:3]],
                sizes=[b[3:] - b[:3]],
                colors=[BOUNDS_COLOUR],
                fill_mode=rr.components.FillMode.MajorWireframe,
                radii=0.01,
            ),
            static=True,
        )
        spheres = np.array(m.spheres, dtype=float).reshape(-1, 4)
        self.rec.log(
            "world/obstacles/spheres",
            rr.Ellipsoids3D(
                centers=spheres[:, :3],
                half_sizes=np.repeat(spheres[:, 3:4], 3, axis=1),
                colors=[OBSTACLE_COLOUR] * len(spheres),
                fill_mode=rr.components.FillMode.Solid,
            ),
            static=True,
        )
        boxes = np.array(m.boxes, dtype=float).reshape(-1, 6)
        self.rec.log(
            "world/obstacles/boxes",
            rr.Boxes3D(
                mins=boxes[:, :3],
                sizes=boxes[:, 3:] - boxes[:, :3],
                colors=[OBSTACLE_COLOUR] * len(boxes),
                fill_mode=rr.components.FillMode.Solid,
            ),
            static=True,
        )
        for a in m.agents:
            d = self.drone(a.id)
            if d.goal is None:
                d.goal = tuple(a.goal)
            if not d.prior_kind:
                d.prior_kind = prior_kind_of(a.prior)
            if d.position is None:
                d.position = tuple(a.start)
            self.log_goal(d)
            self.log_drone(d)

    def fetch_map(self, timeout_s: float, stop: threading.Event) -> None:
        """Query the map (at most every 2 s: a missing world must not stall the view)."""
        if time.monotonic() < self.next_map_try:
            return
        self.next_map_try = time.monotonic() + 2.0
        try:
            m = fetch_world_map(self.session, timeout_s=timeout_s, stop=stop)
        except WorldMapUnavailableError:
            return
        self.log_map(m)

    def handle(self, item: tuple, stop: threading.Event) -> None:
        kind, key, data, t_ns = item
        if kind == "alive":
            try:
                agent = keys.agent_of(key)
            except InvalidAgentIdError:
                self.stats.bad["bad-id"] += 1
                return
            d = self.drone(agent)
            was = d.alive
            d.alive = bool(data)
            if was is not d.alive:
                self.set_time(t_ns)
                if d.alive:
                    d.finished = False
                    self.stats.lost.discard(agent)
                    if was is False:
                        self.event(f"{agent} is back")
                elif self.ended:
                    d.finished = True
                    self.event(f"{agent} left after the episode ended")
                else:
                    self.stats.lost.add(agent)
                    self.event(f"{agent} lost: its liveliness token is gone", "WARN")
                self.log_drone(d)
            return
        try:
            if kind == "state":
                self.on_state(decode(data, WorldState, key=key), t_ns, stop)
            elif kind == "plan":
                sender = keys.agent_of(key)
                plan = decode(data, Plan, key=key, horizon=self.horizon)
                if plan.agent_id != sender:
                    self.stats.bad["wrong-sender"] += 1
                    return
                self.on_plan(plan, t_ns)
            elif kind == "status":
                sender = keys.agent_of(key)
                st = decode(data, AgentStatus, key=key)
                if st.agent_id != sender:
                    self.stats.bad["wrong-sender"] += 1
                    return
                self.on_status(st, t_ns)
            elif kind == "deploy":
                self.on_deploy(decode(data, DeployStatus, key=key), t_ns)
        except SchemaError as e:
            self.stats.bad[e.kind or "invalid"] += 1
        except InvalidAgentIdError:
            self.stats.bad["bad-id"] += 1

    def on_state(self, st: WorldState, t_ns: int, stop: threading.Event) -> None:
        if self.epoch is not None and st.epoch != self.epoch:
            self.set_time(t_ns, st.tick)
            self.event(f"the world restarted (epoch {st.epoch})", "WARN")
            self.world, self.ended = None, False
        self.epoch = st.epoch
        if self.world is None:
            self.fetch_map(0.5, stop)
        self.tick = st.tick
        self.set_time(t_ns, st.tick)
        self.stats.world_states += 1
        for ds in st.drones:
            d = self.drone(ds.id)
            d.position = tuple(ds.position)
            if ds.collided and not d.collided:
                self.event(f"{ds.id} collided", "ERROR")
            flags = (ds.collided, ds.reached, ds.tracked)
            restyle = flags != (d.collided, d.reached, d.tracked)
            d.collided, d.reached, d.tracked = flags
            self.log_drone(d, restyle=restyle)
        if st.done and not self.ended:
            self.ended = True
            self.event(f"the episode ended: {st.reason or 'done'}")

    def on_plan(self, plan: Plan, t_ns: int) -> None:
        pos = plan.positions.to_numpy("positions", (None, 3))
        if plan.origin is not None:
            pos = np.vstack([np.asarray(plan.origin, dtype=float)[None, :], pos])
        d = self.drone(plan.agent_id)
        kind = prior_kind_of(plan.prior_id)
        changed = kind != d.prior_kind
        d.prior_kind, d.plan_line = kind, pos
        self.set_time(t_ns, plan.tick)
        self.stats.plans += 1
        self.log_plan(d)
        if changed:
            self.event(f"{d.id} flies the {kind} prior")
            self.log_goal(d)
            self.log_drone(d)

    def on_status(self, st: AgentStatus, t_ns: int) -> None:
        d = self.drone(st.agent_id)
        self.stats.statuses += 1
        goal = tuple(st.goal)
        changed = st.state != d.state or goal != d.goal
        if st.state != d.state and d.state:
            self.set_time(t_ns)
            self.event(f"{d.id}: {d.state} -> {st.state}")
        d.state, d.goal = st.state, goal
        if st.prior_kind and not d.prior_kind:
            d.prior_kind = st.prior_kind
        if changed:
            self.set_time(t_ns)
            self.log_goal(d)
            self.log_drone(d)

    def on_deploy(self, st: DeployStatus, t_ns: int) -> None:
        self.stats.deploy_statuses += 1
        for t in st.drones:
            d = self.drone(t.id)
            if t.phase != d.phase:
                self.set_time(t_ns)
                why = f" ({t.reason})" if t.reason else ""
                level = "WARN" if t.phase in ALERT_PHASES else "INFO"
                self.event(f"{t.id} crazyflie: {d.phase or '-'} -> {t.phase}{why}", level)
                d.phase = t.phase
                self.log_drone(d)


def _blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="world"),
            rrb.TextLogView(origin="events", name="events"),
            column_shares=[4, 1],
        ),
        collapse_panels=True,
    )


def run_view(
    session,
    *,
    save: Path | None,
    spawn: bool,
    stop: threading.Event,
    duration_s: float | None,
    port: int = DEFAULT_VIEWER_PORT,
    queue_size: int = 20000,
    ready: threading.Event | None = None,
) -> ViewStats:
    """Log the run on ``session`` to rerun until ``stop`` is set or ``duration_s`` has passed.

    ``save`` writes a ``.rrd`` file, ``spawn`` opens (or reuses) a viewer on 127.0.0.1:``port``;
    both may be given. The world map is fetched when the world is up (and again after a world
    restart); agents' liveliness is followed with history, so those already up count as alive.
    ``ready``, if given, is set once the subscribers are declared.

    Raises:
        ViewError: neither ``save`` nor ``spawn``, or the viewer does not come up.
    """
    import rerun as rr

    if save is None and not spawn:
        raise ViewError("nothing to show: give a file to save to or spawn a viewer")
    stats = ViewStats()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    sinks: list[Any] = []
    if save is not None:
        sinks.append(rr.FileSink(str(save)))
    if spawn:
        sinks.append(rr.GrpcSink(spawn_viewer(port)))
    rec.set_sinks(*sinks, default_blueprint=_blueprint())
    view = _View(session, rec, stats, queue_size)
    subs = [
        session.declare_subscriber(keys.WORLD_STATE, view.on_sample("state")),
        session.declare_subscriber(keys.ALL_PLANS, view.on_sample("plan")),
        session.declare_subscriber(keys.ALL_STATUS, view.on_sample("status")),
        session.declare_subscriber(keys.DEPLOY_STATUS, view.on_sample("deploy")),
        session.liveliness().declare_subscriber(keys.ALL_ALIVE, view.on_alive, history=True),
    ]
    if ready is not None:
        ready.set()
    t_end = None if duration_s is None else time.monotonic() + duration_s
    try:
        view.set_time(time.time_ns(), 0)
        view.fetch_map(1.0 if duration_s is None else min(1.0, duration_s), stop)
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            try:
                item = view.q.get(timeout=0.1)
            except queue.Empty:
                if view.world is None:
                    view.fetch_map(0.3, stop)
                continue
            try:
                view.handle(item, stop)
            except Exception:  # a bug or an odd message must not end the view
                stats.bad["handler-error"] += 1
                log.exception("view: handling a %s message failed", item[0])
    finally:
        for s in subs:
            try:
                s.undeclare()
            except Exception:  # the session may be closing
                pass
        rec.flush(timeout_sec=10.0)
        rec.disconnect()
    return stats


class ViewThread:
    """`run_view` on its own thread, for `coordinator launch --view`: it is subscribed when the
    constructor returns (the viewer is spawned here, so a `ViewError` is raised here), and
    `close` stops it.

    ``session`` may be the launcher's router session, as for the `Recorder`.
    """

    def __init__(
        self,
        session,
        *,
        save: Path | None = None,
        spawn: bool = True,
        port: int = DEFAULT_VIEWER_PORT,
    ) -> None:
        if save is None and not spawn:
            raise ViewError("nothing to show: give a file to save to or spawn a viewer")
        if spawn:
            spawn_viewer(port)  # run_view then finds it listening and connects
        self.stats: ViewStats | None = None
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(session, save, spawn, port), name="view", daemon=True
        )
        self._thread.start()
        self._ready.wait(timeout=15.0)  # subscribed: what the bus carries from now on is seen
        if self.error is not None:
            raise ViewError(f"the view did not start: {self.error}")

    def _run(self, session, save: Path | None, spawn: bool, port: int) -> None:
        try:
            self.stats = run_view(
                session,
                save=save,
                spawn=spawn,
                stop=self._stop,
                duration_s=None,
                port=port,
                ready=self._ready,
            )
        except BaseException as e:  # reported by close()
            self.error = e
            log.exception("the view failed")
        finally:
            self._ready.set()

    def close(self, timeout_s: float = 15.0) -> ViewStats | None:
        """Stop the view, flush its file, and return what it saw (None if it failed)."""
        self._stop.set()
        self._thread.join(timeout=timeout_s)
        return self.stats
