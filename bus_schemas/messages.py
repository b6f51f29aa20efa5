"""Typed, versioned bus messages, encoded as plain msgpack maps (msgspec structs).

Every message carries ``v``, the schema version. Arrays travel as `Array` (dtype, shape and raw
little-endian bytes), so a receiver checks their dtype, shape and finiteness before it uses
them. Decoding untrusted bytes raises only `SchemaError`, whose message names the key the bytes
came on, the field and what arrived::

    Plan on 'ibr/agent/cf3/plan': actions has shape (19, 3), expected (20, 3) for horizon 20

Size caps (`bus_schemas.limits`): `MAX_MESSAGE_BYTES` per message, `MAX_HORIZON` steps,
`MAX_AGENTS` agents, `MAX_OBSTACLES` spheres and boxes, `MAX_MODEL_BYTES` per model.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import msgspec
import numpy as np

from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
from bus_schemas.limits import (
    MAX_AGENTS,
    MAX_HORIZON,
    MAX_MESSAGE_BYTES,
    MAX_MODEL_BYTES,
    MAX_OBSTACLES,
    MAX_TEXT,
)

SCHEMA_VERSION = 2

_DTYPES = {"<f8": np.float64, "<f4": np.float32}


class SchemaError(ValueError):
    """Raised when bytes from the bus are not a valid message; names the key, field and value."""

    def __init__(self, message: str, *, key: str = "", field: str = "", kind: str = "") -> None:
        super().__init__(message)
        self.key = key
        self.field = field
        self.kind = kind


Text = Annotated[str, msgspec.Meta(max_length=MAX_TEXT)]
Vec3 = tuple[float, float, float]


class Array(msgspec.Struct, forbid_unknown_fields=True):
    """A numeric array on the wire: little-endian ``dtype``, ``shape`` and the raw ``data``."""

    dtype: Literal["<f8", "<f4"]
    shape: Annotated[
        list[Annotated[int, msgspec.Meta(ge=0, le=1_000_000)]], msgspec.Meta(max_length=4)
    ]
    data: bytes

    @classmethod
    def of(cls, a: np.ndarray) -> Array:
        a = np.ascontiguousarray(a, dtype="<f8")
        return cls(dtype="<f8", shape=list(a.shape), data=a.tobytes())

    def to_numpy(self, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
        """The array, checked: ``shape`` may hold None for a free axis. Raises ValueError."""
        if len(self.shape) != len(shape) or any(
            want is not None and got != want for got, want in zip(self.shape, shape, strict=True)
        ):
            want = tuple("N" if s is None else s for s in shape)
            raise ValueError(f"{name} has shape {tuple(self.shape)}, expected {want}")
        dt = np.dtype(_DTYPES[self.dtype])
        n = math.prod(self.shape)
        if len(self.data) != n * dt.itemsize:
            raise ValueError(
                f"{name} holds {len(self.data)} bytes, expected {n * dt.itemsize} "
                f"for shape {tuple(self.shape)}"
            )
        a = np.frombuffer(self.data, dtype=dt).reshape(self.shape).astype(np.float64)
        if not np.isfinite(a).all():
            raise ValueError(f"{name} holds non-finite values (NaN or inf)")
        return a


class _Msg(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    v: int = SCHEMA_VERSION


class AgentEntry(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One drone of the world map: its id, start and goal [m], and the scenario's planner view."""

    id: Text
    start: Vec3
    goal: Vec3
    beta: float
    prior: Text
    num_samples: int
    group: Text | None = None
    kl_budget_bits: float | None = None


class WorldMap(_Msg, kw_only=True):
    """The static world and the run's parameters, served by the world process (queryable).

    It is everything an agent needs to plan: the obstacles, the dynamics' limits, the reward
    weights, the episode's rounds and seed, and each drone's start, goal, beta, prior and D.
    ``plan_fresh_ticks``: a plan older than this (world ticks since the state it was planned
    from) is not executed, its drone holds, and its peers treat it as an obstacle: a plan made
    from a state that old no longer starts where the drone is.
    An agent builds itself from it alone; it never reads the scenario file.
    """

    scenario: Text
    bounds: tuple[float, float, float, float, float, float]
    spheres: Annotated[
        list[tuple[float, float, float, float]], msgspec.Meta(max_length=MAX_OBSTACLES)
    ]
    boxes: Annotated[
        list[tuple[float, float, float, float, float, float]],
        msgspec.Meta(max_length=MAX_OBSTACLES),
    ]
    drone_radius_m: float
    dt_s: float
    horizon_steps: Annotated[int, msgspec.Meta(ge=1, le=MAX_HORIZON)]
    speed_min_mps: float
    speed_max_mps: float
    goal_weight: float
    collision_weight: float
    safety_radius_m: float
    separation_m: float
    steps: int
    ibr_rounds: int
    updates_per_round: int
    goal_tolerance_m: float
    clock: Literal["free", "lockstep"]
    seed: Annotated[int, msgspec.Meta(ge=0)] = 0
    plan_fresh_ticks: Annotated[int, msgspec.Meta(ge=0, le=MAX_HORIZON)] = 3
    agents: Annotated[list[AgentEntry], msgspec.Meta(max_length=MAX_AGENTS)]


class DroneState(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One drone in a world state: position and velocity [m, m/s], flags."""

    id: Text
    position: Vec3
    velocity: Vec3
    collided: bool = False
    reached: bool = False
    alive: bool = True
    tracked: bool = True  # mocap mode: a fresh pose arrived for this drone


class WorldState(_Msg, kw_only=True):
    """The world at one tick: published every tick, and in ``mocap`` mode also between ticks at
    the world's state rate (the same tick, fresher poses).

    Attributes:
        epoch: a random number drawn when the world process starts: a new epoch announces a
            restart (its ticks start again at 0). seq: this world's publication counter, which
            only grows within an epoch.
    """

    tick: Annotated[int, msgspec.Meta(ge=0)]
    epoch: Annotated[int, msgspec.Meta(ge=0)] = 0
    seq: Annotated[int, msgspec.Meta(ge=0)] = 0
    t_s: float
    stamp_ns: int
    clock: Literal["free", "lockstep"]
    mode: Literal["sim", "mocap"] = "sim"
    drones: Annotated[list[DroneState], msgspec.Meta(max_length=MAX_AGENTS)]
    done: bool = False
    reason: Text = ""


class Plan(_Msg, kw_only=True):
    """An agent's plan: its mean action sequence and the positions it predicts.

    Attributes:
        agent_id: sender. seq: per-agent counter. tick: the world tick it was planned from.
        dt_s: step of the sequence [s]. actions: (H, 3) velocity commands [m/s], world frame.
        positions: (H, 3) predicted positions after each step [m]. beta, prior_id: the planner's.
        ibr_round: 0 for a warm start, then 1..N_IBR. ess: effective sample size of the update.
        kl_bits: the KL from the prior its weights spent (Eq. 3) [bits].
        goal, kl_budget_bits: the goal [m] and the budget [bits] (None: a fixed beta) it was
            planned with, so that the world's record says what was flown.
        stamp_ns: sender's wall clock at publication (for latency on one host).
        origin: the position it was planned from [m]; ``positions[k]`` is where the drone is
            predicted ``(k + 1) * dt_s`` after ``state_stamp_ns``, the wall-clock stamp of the
            world state that gave ``origin`` (a Crazyflie bridge times its setpoints by it).
    """

    agent_id: Text
    seq: Annotated[int, msgspec.Meta(ge=0)]
    tick: Annotated[int, msgspec.Meta(ge=0)]
    dt_s: float
    actions: Array
    positions: Array
    beta: float
    prior_id: Text
    ibr_round: Annotated[int, msgspec.Meta(ge=0, le=10_000)]
    ess: float = 0.0
    kl_bits: float = 0.0
    stamp_ns: int = 0
    origin: Vec3 | None = None
    state_stamp_ns: int = 0
    goal: Vec3 | None = None
    kl_budget_bits: float | None = None


class AgentStatus(_Msg, kw_only=True):
    """An agent's periodic status."""

    agent_id: Text
    seq: int
    stamp_ns: int
    state: Literal["warming up", "waiting", "planning", "paused", "landing", "stopped"]
    beta: float
    prior_id: Text
    prior_kind: Text
    prior_spread_mps: float | None = None
    model_sha256: Text | None = None
    goal: Vec3
    position: Vec3 | None = None
    tick: int = -1
    plan_seq: int = -1
    plan_rate_hz: float = 0.0  # updates per second, published or not
    plan_rate_cap_hz: float = 0.0  # the rate it allows itself, from the CPU it gets
    ess: float = 0.0
    kl_budget_bits: float | None = None  # the budget in force (None: the fixed beta)
    kl_bits: float = 0.0  # spent by the last update
    peer_latency_p50_ms: float | None = None
    peer_latency_p99_ms: float | None = None
    peers_alive: Annotated[list[Text], msgspec.Meta(max_length=MAX_AGENTS)] = []
    bad_messages: dict[Text, int] = {}


class DroneTelemetry(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One Crazyflie as the bridge sees it: flight phase, safety action and reason, and what
    cflib logging reports (battery [V], radio RSSI [dBm, as the firmware's radio.rssi], the
    supervisor's state bitfield)."""

    id: Text
    phase: Text
    action: Text
    reason: Text = ""
    battery_v: float | None = None
    link_rssi: float | None = None
    supervisor: int | None = None
    rejected_poses: int = 0  # implausible motion-capture poses ignored (`bus_schemas.poses`)


class DeployStatus(_Msg, kw_only=True):
    """The Crazyflie bridge's periodic status: each drone, and the world states it ignored
    (stale by their stamp, out of order within the world's epoch) and the restarts it followed.
    """

    stamp_ns: int
    drones: Annotated[list[DroneTelemetry], msgspec.Meta(max_length=MAX_AGENTS)]
    stale_states: int = 0
    out_of_order_states: int = 0
    world_restarts: int = 0


CommandKind = Literal[
    "status",
    "set-prior",
    "set-beta",
    "set-budget",
    "set-goal",
    "pause",
    "resume",
    "land",
    "estop",
]


class Command(_Msg, kw_only=True):
    """An operator's command to one agent (``target`` an id) or all (``*``)."""

    cmd_id: Annotated[int, msgspec.Meta(ge=0)]
    kind: CommandKind
    target: Text
    prior: Text | None = None
    model: Annotated[bytes, msgspec.Meta(max_length=MAX_MODEL_BYTES)] | None = None
    model_sha256: Text | None = None
    beta: float | None = None
    budget_bits: float | None = None
    goal: Vec3 | None = None


class CommandAck(_Msg, kw_only=True):
    """The reply to a `Command`: whether it was applied, and why not if not."""

    cmd_id: int
    agent_id: Text
    ok: bool
    message: Text = ""
    prior_id: Text | None = None


MESSAGE_TYPES: dict[str, type[_Msg]] = {
    t.__name__: t
    for t in (WorldMap, WorldState, Plan, AgentStatus, Command, CommandAck, DeployStatus)
}

_encoder = msgspec.msgpack.Encoder()
_decoders = {t: msgspec.msgpack.Decoder(t) for t in MESSAGE_TYPES.values()}
_version_decoder = msgspec.msgpack.Decoder(dict[str, Any])


def encode(msg: _Msg) -> bytes:
    """Encode a message as msgpack."""
    return _encoder.encode(msg)


def _floats_finite(obj: Any, path: str) -> str | None:
    if isinstance(obj, float):
        return None if math.isfinite(obj) else path
    if isinstance(obj, tuple | list):
        for i, x in enumerate(obj):
            bad = _floats_finite(x, f"{path}[{i}]")
            if bad:
                return bad
    return None


def _check(msg: _Msg, horizon: int | None) -> None:
    """Checks beyond the struct types: finiteness, ids, array shapes."""
    for name in msg.__struct_fields__:  # a tuple on the class (structs.fields() re-reads types)
        value = getattr(msg, name)
        bad = _floats_finite(value, name)
        if bad:
            raise ValueError(f"{bad} is not finite ({value!r})")
    if isinstance(msg, Plan):
        validate_agent_id(msg.agent_id)
        if horizon is not None and msg.actions.shape != [horizon, 3]:
            raise ValueError(
                f"actions has shape {tuple(msg.actions.shape)}, expected ({horizon}, 3) "
                f"for horizon {horizon}"
            )
        acts = msg.actions.to_numpy("actions", (None, 3))
        H = acts.shape[0]
        if not 1 <= H <= MAX_HORIZON:
            raise ValueError(f"actions has {H} steps, expected 1..{MAX_HORIZON}")
        msg.positions.to_numpy("positions", (H, 3))
        if not msg.dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {msg.dt_s}")
    elif isinstance(msg, WorldState):
        for d in msg.drones:
            validate_agent_id(d.id)
            for name in ("position", "velocity"):
                bad = _floats_finite(getattr(d, name), f"drones[{d.id}].{name}")
                if bad:
                    raise ValueError(f"{bad} is not finite")
    elif isinstance(msg, WorldMap):
        for a in msg.agents:
            validate_agent_id(a.id)
            for name in ("start", "goal"):
                if _floats_finite(getattr(a, name), name):
                    raise ValueError(f"agents[{a.id}].{name} is not finite")
        for group, items in (("spheres", msg.spheres), ("boxes", msg.boxes)):
            bad = _floats_finite(list(items), group)
            if bad:
                raise ValueError(f"{bad} is not finite")
    elif isinstance(msg, AgentStatus | CommandAck):
        validate_agent_id(msg.agent_id)
    elif isinstance(msg, Command) and msg.target != "*":
        validate_agent_id(msg.target)


def decode(
    data: bytes | bytearray | memoryview,
    msg_type: type[_Msg],
    *,
    key: str = "?",
    horizon: int | None = None,
) -> Any:
    """Decode and validate untrusted bytes as ``msg_type``.

    ``horizon``, when given, is the H a `Plan` must have.

    Raises:
        SchemaError: and only SchemaError, naming ``key``, the field and what arrived.
    """
    name = msg_type.__name__
    where = f"{name} on '{key}'"
    data = bytes(data)
    if len(data) > MAX_MESSAGE_BYTES:
        raise SchemaError(
            f"{where}: {len(data)} bytes, over the {MAX_MESSAGE_BYTES} byte cap",
            key=key,
            kind="oversize",
        )
    try:
        msg = _decoders[msg_type].decode(data)
    except msgspec.ValidationError as e:
        text = str(e)
        try:  # a message of another schema version fails the struct first: say so instead
            v = _version_decoder.decode(data).get("v")
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError):
            v = SCHEMA_VERSION
        if v != SCHEMA_VERSION:
            raise SchemaError(
                f"{where}: schema version {v!r}, this build reads {SCHEMA_VERSION}",
                key=key,
                field="v",
                kind="version",
            ) from None
        field = text.rsplit(" - at `$.", 1)[-1].rstrip("`") if " - at `$." in text else ""
        raise SchemaError(f"{where}: {text}", key=key, field=field, kind="invalid") from None
    except (msgspec.DecodeError, RecursionError, ValueError, TypeError, OverflowError) as e:
        raise SchemaError(
            f"{where}: not a msgpack {name} ({type(e).__name__}: {e})"[:400],
            key=key,
            kind="malformed",
        ) from None
    if msg.v != SCHEMA_VERSION:
        raise SchemaError(
            f"{where}: schema version {msg.v}, this build reads {SCHEMA_VERSION}",
            key=key,
            field="v",
            kind="version",
        )
    try:
        _check(msg, horizon)
    except InvalidAgentIdError as e:
        raise SchemaError(f"{where}: {e}", key=key, field="id", kind="bad-id") from None
    except ValueError as e:
        kind = "non-finite" if "finite" in str(e) else "bad-shape"
        raise SchemaError(f"{where}: {e}", key=key, kind=kind) from None
    return msg
