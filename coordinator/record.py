"""Recording every bus message to MCAP, and reading a recording back.

Each key is an MCAP channel (topic = the key), each message keeps its exact msgpack bytes
(message encoding ``msgpack``, schema named after the message type) and is stamped with its
receive time. The world map is queried once at the start and stored on ``ibr/world/map``.

Beside them, for Foxglove (which lists msgpack channels but cannot decode them):

    /json/<key>   each message that decodes, as JSON (message encoding ``json``), with a JSON
                  schema per message type (schema encoding ``jsonschema``, `json_schema`)
    /scene        a ``foxglove.SceneUpdate`` (protobuf, the foxglove-sdk's well-known schema) per
                  world state: an entity ``drone/<id>`` per drone (a sphere at its position, its
                  latest plan as a line, its goal as a small cube, a label) and ``world`` (the
                  obstacles and the bounds), so that a seek shows the whole scene

In the JSON, an `Array` (dtype, shape, bytes) is a plain nested list of numbers, bytes are
base64 and a field whose value is None is left out. A message that does not decode still gets
its msgpack channel, and is counted in ``json_skipped``.

Recording never slows the agents: the Zenoh callback only puts the bytes into a bounded queue;
a writer thread writes them (and derives the JSON and the scene). When the queue is full,
messages are dropped and counted.
"""

from __future__ import annotations

import base64
import copy
import logging
import queue
import threading
import time
from pathlib import Path
from typing import Any

import foxglove.messages as fm
import msgspec
import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from bus_schemas import keys
from bus_schemas.messages import (
    AgentStatus,
    Array,
    Command,
    DeployStatus,
    Plan,
    SchemaError,
    WorldMap,
    WorldState,
    decode,
)
from coordinator.palette import (
    BOUNDS_COLOUR,
    COLLIDED_COLOUR,
    OBSTACLE_COLOUR,
    OTHER_COLOUR,
    PRIOR_COLOURS,
    prior_kind_of,
)

log = logging.getLogger("coordinator.record")

JSON_PREFIX = "/json"
SCENE_TOPIC = "/scene"
SCENE_FRAME = "world"

_SCHEMAS = {
    "plan": "ibr.Plan",
    "status": "ibr.AgentStatus",
    "state": "ibr.WorldState",
    "map": "ibr.WorldMap",
    "cmd": "ibr.Command",
}


def _schema_for(key: str) -> str:
    return _SCHEMAS.get(keys.canonical(key).rsplit("/", 1)[-1], "ibr.Unknown")


def json_message_type(key: str) -> type | None:
    """The message type the JSON channel of ``key`` carries, or None (no JSON channel)."""
    if key == keys.WORLD_STATE:
        return WorldState
    if key == keys.WORLD_MAP:
        return WorldMap
    if key == keys.DEPLOY_STATUS:
        return DeployStatus
    if key == keys.COMMAND_LOG:
        return Command
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == keys.PREFIX and parts[1] == "agent":
        return {"plan": Plan, "status": AgentStatus}.get(parts[3])
    return None


def json_topic(key: str) -> str:
    """``/json/<key>``."""
    return f"{JSON_PREFIX}/{key}"


# The JSON schemas: msgspec's, rewritten into the subset Foxglove's JSON-schema reader types
# (its parseJsonSchema): no $ref at the root, one "type" per field, arrays of scalars or of
# objects. The rewrite keeps what a validator checks:
#   - $refs are inlined; X | None becomes X (None values are left out of the JSON, and such a
#     field is not required); an enum gets its type; a tuple becomes an array of its one item
#     type with minItems = maxItems; an object without "properties" gets an empty one;
#   - an `Array` becomes a nested list of numbers. Foxglove cannot type arrays of arrays (nested
#     lists, a list of tuples): such a field moves from "properties" to an "allOf" branch, which
#     a validator applies and Foxglove skips, and "additionalProperties": false becomes the
#     equivalent "propertyNames" enum.
_NUMBER_ARRAY = "NumberArray"
_NUMBER_ARRAY_DEF = {
    "type": "array",
    "description": "an array as nested lists of numbers (row-major, as its shape)",
    "items": {"anyOf": [{"type": "number"}, {"$ref": f"#/$defs/{_NUMBER_ARRAY}"}]},
}


def _enum_type(values: list) -> str | None:
    if all(isinstance(v, str) for v in values):
        return "string"
    if all(isinstance(v, bool) for v in values):
        return "boolean"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "integer"
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return "number"
    return None


def _foxglove_typable(s: dict) -> bool:
    t = s.get("type")
    if t in ("boolean", "string", "number", "integer", "object"):
        return True
    if t == "array":
        return s.get("items", {}).get("type") in (
            "boolean",
            "string",
            "number",
            "integer",
            "object",
        )
    return False


def _rewrite(s: dict, defs: dict) -> tuple[dict, bool]:
    """The schema ``s`` rewritten, and whether it allowed null (now dropped)."""
    if "$ref" in s:
        name = s["$ref"].rsplit("/", 1)[-1]
        if name == "Array":
            return {"$ref": f"#/$defs/{_NUMBER_ARRAY}"}, False
        return _rewrite(copy.deepcopy(defs[name]), defs)
    s = dict(s)
    nullable = False
    if "anyOf" in s:
        alts = [a for a in s["anyOf"] if a.get("type") != "null"]
        nullable = len(alts) < len(s["anyOf"])
        if len(alts) == 1:
            rest = {k: v for k, v in s.items() if k not in ("anyOf", "default")}
            inner, _ = _rewrite(alts[0], defs)
            s = {**inner, **rest}
        else:
            s["anyOf"] = [_rewrite(a, defs)[0] for a in alts]
    if s.get("default", 0) is None:
        del s["default"]
    if "enum" in s and "type" not in s:
        t = _enum_type(s["enum"])
        if t:
            s["type"] = t
    if s.get("type") == "array":
        if "prefixItems" in s:
            items = [_rewrite(i, defs)[0] for i in s.pop("prefixItems")]
            if all(i == items[0] for i in items):
                s["items"] = items[0]
                s.setdefault("minItems", len(items))
                s.setdefault("maxItems", len(items))
            else:
                s["prefixItems"] = items
                s.pop("items", None)
        elif isinstance(s.get("items"), dict):
            s["items"] = _rewrite(s["items"], defs)[0]
    if s.get("type") == "object":
        props = {}
        late = {}
        required = list(s.get("required", []))
        for name, ps in s.get("properties", {}).items():
            rs, null = _rewrite(ps, defs)
            if null and name in required:
                required.remove(name)
            (props if _foxglove_typable(rs) else late)[name] = rs
        s["properties"] = props
        if required:
            s["required"] = required
        else:
            s.pop("required", None)
        if late:
            s["allOf"] = [{"properties": late}]
            if s.get("additionalProperties") is False:
                del s["additionalProperties"]
                s["propertyNames"] = {"enum": [*props, *late]}
        if isinstance(s.get("additionalProperties"), dict):
            s["additionalProperties"] = _rewrite(s["additionalProperties"], defs)[0]
    return s, nullable


def json_schema(msg_type: type) -> dict[str, Any]:
    """The JSON schema of ``msg_type``'s JSON form (`to_json`), from ``msgspec.json.schema``
    rewritten as above: Foxglove reads it and ``jsonschema`` validates against it."""
    raw = msgspec.json.schema(msg_type)
    defs = raw.get("$defs", {})
    root, _ = _rewrite(raw, defs)
    root = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"ibr.{msg_type.__name__}",
        **root,
    }
    if _NUMBER_ARRAY in msgspec.json.encode(root).decode():
        root["$defs"] = {_NUMBER_ARRAY: _NUMBER_ARRAY_DEF}
    return root


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Array):
        return obj.to_numpy("array", (None,) * len(obj.shape)).tolist()
    if isinstance(obj, msgspec.Struct):
        out = {}
        for name in obj.__struct_fields__:
            v = getattr(obj, name)
            if v is not None:
                out[name] = _jsonable(v)
        return out
    if isinstance(obj, list | tuple):
        return [_jsonable(x) for x in obj]
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, bytes):
        return base64.b64encode(obj).decode("ascii")
    return obj


def to_json(msg: msgspec.Struct) -> dict[str, Any]:
    """A decoded message as the JSON-ready dict of its JSON channel (see the module doc)."""
    return _jsonable(msg)


class _Scene:
    """Builds the ``foxglove.SceneUpdate`` of each world state from the latest map, plans and
    statuses (on the writer thread)."""

    def __init__(self) -> None:
        self.fm = fm
        self.schema = fm.SceneUpdate.get_schema()
        self.world_entity = None
        self.drone_radius = 0.07
        self.lines: dict[str, Any] = {}
        self.kinds: dict[str, str] = {}
        self.states: dict[str, str] = {}
        self.goals: dict[str, tuple[float, float, float]] = {}

    def _colour(self, rgb, a: float = 1.0):
        return self.fm.Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=a)

    def _pose(self, x: float, y: float, z: float):
        fm = self.fm
        return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(w=1.0))

    def on_map(self, m: WorldMap) -> None:
        fm = self.fm
        self.drone_radius = m.drone_radius_m
        grey = self._colour(OBSTACLE_COLOUR, 0.5)
        cubes = [
            fm.CubePrimitive(
                pose=self._pose((b[0] + b[3]) / 2, (b[1] + b[4]) / 2, (b[2] + b[5]) / 2),
                size=fm.Vector3(x=b[3] - b[0], y=b[4] - b[1], z=b[5] - b[2]),
                color=grey,
            )
            for b in m.boxes
        ]
        spheres = [
            fm.SpherePrimitive(
                pose=self._pose(c[0], c[1], c[2]),
                size=fm.Vector3(x=2 * c[3], y=2 * c[3], z=2 * c[3]),
                color=grey,
            )
            for c in m.spheres
        ]
        lo, hi = m.bounds[:3], m.bounds[3:]
        corners = [
            (x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])
        ]
        edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
        bounds = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineList,
            pose=self._pose(0, 0, 0),
            thickness=0.01,
            scale_invariant=False,
            points=[
                fm.Point3(x=p[0], y=p[1], z=p[2])
                for e in edges
                for p in (corners[e[0]], corners[e[1]])
            ],
            color=self._colour(BOUNDS_COLOUR),
        )
        self.world_entity = fm.SceneEntity(
            frame_id=SCENE_FRAME,
            id="world",
            cubes=cubes,
            spheres=spheres,
            lines=[bounds],
            metadata=[fm.KeyValuePair(key="scenario", value=m.scenario)],
        )
        for a in m.agents:
            self.goals.setdefault(a.id, tuple(a.goal))
            self.kinds.setdefault(a.id, prior_kind_of(a.prior))

    def on_plan(self, p: Plan) -> None:
        fm = self.fm
        pos = p.positions.to_numpy("positions", (None, 3))
        if p.origin is not None:
            pos = np.vstack([np.asarray(p.origin, dtype=float)[None, :], pos])
        self.kinds[p.agent_id] = prior_kind_of(p.prior_id)
        self.lines[p.agent_id] = [fm.Point3(x=x, y=y, z=z) for x, y, z in pos.tolist()]

    def on_status(self, st: AgentStatus) -> None:
        self.states[st.agent_id] = st.state
        self.goals[st.agent_id] = tuple(st.goal)
        self.kinds.setdefault(st.agent_id, st.prior_kind)

    def update(self, st: WorldState, t_ns: int) -> bytes:
        fm = self.fm
        stamp = fm.Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        entities = [] if self.world_entity is None else [self.world_entity]
        r = self.drone_radius
        for d in st.drones:
            rgb = PRIOR_COLOURS.get(self.kinds.get(d.id, ""), OTHER_COLOUR)
            colour = self._colour(COLLIDED_COLOUR if d.collided else rgb)
            x, y, z = d.position
            state = self.states.get(d.id, "")
            label = " ".join(
                [d.id]
                + ([state] if state and state != "planning" else [])
                + (["collided"] if d.collided else ["at goal"] if d.reached else [])
            )
            lines = []
            if d.id in self.lines:
                lines.append(
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        pose=self._pose(0, 0, 0),
                        thickness=0.02,
                        scale_invariant=False,
                        points=self.lines[d.id],
                        color=self._colour(rgb, 0.8),
                    )
                )
            cubes = []
            if d.id in self.goals:
                g = self.goals[d.id]
                cubes.append(
                    fm.CubePrimitive(
                        pose=self._pose(*g),
                        size=fm.Vector3(x=0.1, y=0.1, z=0.1),
                        color=self._colour(rgb, 0.4),
                    )
                )
            entities.append(
                fm.SceneEntity(
                    timestamp=stamp,
                    frame_id=SCENE_FRAME,
                    id=f"drone/{d.id}",
                    spheres=[
                        fm.SpherePrimitive(
                            pose=self._pose(x, y, z),
                            size=fm.Vector3(x=2 * r, y=2 * r, z=2 * r),
                            color=colour,
                        )
                    ],
                    lines=lines,
                    cubes=cubes,
                    texts=[
                        fm.TextPrimitive(
                            pose=self._pose(x, y, z + 2 * r + 0.05),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=fm.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                            text=label,
                        )
                    ],
                    metadata=[
                        fm.KeyValuePair(key="prior", value=self.kinds.get(d.id, "")),
                        fm.KeyValuePair(key="state", value=state),
                        fm.KeyValuePair(key="tick", value=str(st.tick)),
                    ],
                )
            )
        return fm.SceneUpdate(entities=entities).encode()


class Recorder:
    """Subscribe to ``ibr/**`` on ``session`` and write an MCAP file until `close`.

    ``foxglove`` (default on) adds the JSON channels and the foxglove-sdk scene.
    Counters: ``written`` (msgpack messages), ``dropped`` (queue full), ``json_written``,
    ``json_skipped`` (did not decode: msgpack only), ``scene_written``.
    """

    def __init__(
        self, session, path: str | Path, *, queue_size: int = 20000, foxglove: bool = True
    ) -> None:
        self.path = Path(path)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="informed-br")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._q: queue.Queue = queue.Queue(maxsize=queue_size)
        self.written = 0
        self.dropped = 0
        self.json_written = 0
        self.json_skipped = 0
        self.scene_written = 0
        self._foxglove = foxglove
        self._json_schemas: dict[type, int] = {}
        self._json_channels: dict[str, int] = {}
        self._json_encoder = msgspec.json.Encoder()
        self._scene: _Scene | None = None
        self._scene_channel: int | None = None
        if foxglove:
            self._scene = _Scene()
        self._session = session
        self._have_map = False
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        self._sub = session.declare_subscriber(f"{keys.PREFIX}/**", self._on_sample)

    def _put(self, key: str, data: bytes) -> None:
        try:
            self._q.put_nowait((key, data, time.time_ns()))
        except queue.Full:
            self.dropped += 1

    def _on_sample(self, sample) -> None:
        # A plan's cell is where it was published, not what it is: one channel per agent.
        self._put(keys.canonical(str(sample.key_expr)), sample.payload.to_bytes())

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            key, data, t = item
            if key == keys.WORLD_STATE and not self._have_map:
                self._fetch_map()  # the world is up: its map belongs in the recording
            self._write(key, data, t)
            self._derive(key, data, t)

    def _fetch_map(self) -> None:
        self._have_map = True
        for reply in self._session.get(keys.WORLD_MAP, timeout=1.0):
            if reply.ok is not None:
                data, t = reply.ok.payload.to_bytes(), time.time_ns()
                self._write(keys.WORLD_MAP, data, t)
                self._derive(keys.WORLD_MAP, data, t)
                return

    def _write(self, key: str, data: bytes, t: int) -> None:
        ch = self._channels.get(key)
        if ch is None:
            name = _schema_for(key)
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._schemas[name] = self._writer.register_schema(
                    name=name, encoding="", data=b""
                )
            ch = self._channels[key] = self._writer.register_channel(
                topic=key, message_encoding="msgpack", schema_id=sid
            )
        self._writer.add_message(channel_id=ch, log_time=t, data=data, publish_time=t)
        self.written += 1

    def _derive(self, key: str, data: bytes, t: int) -> None:
        """The JSON and scene messages of one bus message (writer thread)."""
        if not self._foxglove:
            return
        msg_type = json_message_type(key)
        if msg_type is None:
            return
        try:
            msg = decode(data, msg_type, key=key)
        except SchemaError:
            self.json_skipped += 1
            return
        try:
            self._write_json(key, msg, t)
            if self._scene is not None:
                self._write_scene(msg, t)
        except Exception:  # a bug here must not cost the msgpack recording
            self.json_skipped += 1
            log.exception("recorder: the JSON or scene message of %s failed", key)

    def _write_json(self, key: str, msg: msgspec.Struct, t: int) -> None:
        ch = self._json_channels.get(key)
        if ch is None:
            msg_type = type(msg)
            sid = self._json_schemas.get(msg_type)
            if sid is None:
                sid = self._json_schemas[msg_type] = self._writer.register_schema(
                    name=f"ibr.{msg_type.__name__}",
                    encoding="jsonschema",
                    data=msgspec.json.encode(json_schema(msg_type)),
                )
            ch = self._json_channels[key] = self._writer.register_channel(
                topic=json_topic(key), message_encoding="json", schema_id=sid
            )
        data = self._json_encoder.encode(to_json(msg))
        self._writer.add_message(channel_id=ch, log_time=t, data=data, publish_time=t)
        self.json_written += 1

    def _write_scene(self, msg: msgspec.Struct, t: int) -> None:
        scene = self._scene
        if isinstance(msg, WorldMap):
            scene.on_map(msg)
        elif isinstance(msg, Plan):
            scene.on_plan(msg)
        elif isinstance(msg, AgentStatus):
            scene.on_status(msg)
        elif isinstance(msg, WorldState):
            if self._scene_channel is None:
                sid = self._writer.register_schema(
                    name=scene.schema.name, encoding=scene.schema.encoding, data=scene.schema.data
                )
                self._scene_channel = self._writer.register_channel(
                    topic=SCENE_TOPIC, message_encoding="protobuf", schema_id=sid
                )
            data = scene.update(msg, t)
            self._writer.add_message(
                channel_id=self._scene_channel, log_time=t, data=data, publish_time=t
            )
            self.scene_written += 1

    def close(self) -> None:
        """Stop recording, flush and close the file."""
        self._sub.undeclare()
        self._q.put(None)
        self._thread.join(timeout=30)
        self._writer.finish()
        self._file.close()


class RecordingError(ValueError):
    """Raised when a file is not a readable recording; names the file."""


def read_trajectories(path: str | Path) -> tuple[WorldMap | None, list[str], np.ndarray]:
    """The world map (if recorded), the drone ids and their positions (ticks, N, 3) from the
    recorded world states, one row per tick."""
    path = Path(path)
    states: dict[int, WorldState] = {}
    world = None
    try:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages():
                try:
                    if channel.topic == keys.WORLD_STATE:
                        st = decode(message.data, WorldState, key=channel.topic)
                        states[st.tick] = st
                    elif channel.topic == keys.WORLD_MAP:
                        world = decode(message.data, WorldMap, key=channel.topic)
                except SchemaError:
                    continue
    except OSError as e:
        raise RecordingError(f"{path}: cannot read ({e.strerror})") from None
    except Exception as e:  # the mcap reader's own errors have no common base class
        raise RecordingError(f"{path}: not an MCAP recording ({type(e).__name__}: {e})") from None
    if not states:
        raise RecordingError(f"{path}: holds no world states on {keys.WORLD_STATE}")
    ticks = sorted(states)
    ids = [d.id for d in states[ticks[0]].drones]
    pos = np.array(
        [[next(d.position for d in states[t].drones if d.id == a) for a in ids] for t in ticks]
    )
    return world, ids, pos
