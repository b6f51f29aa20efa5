"""A recording brought where a lab's tools read it: tidy CSV tables, or a ROS 2 bag.

`coordinator export FLIGHT.mcap --to csv DIR` writes one table per kind of message, one row per
observation, each with its time:

    poses.csv       a row per drone per world state: t_s, log_time_ns, tick, id, x_m ... vz_mps,
                    and the world's flags (collided, reached, alive, tracked)
    plans.csv       a row per step of every plan: t_s, log_time_ns, agent, seq, tick, round,
                    beta, prior, ess, kl_bits, step, t_plan_s (the step's time after the plan's
                    state), x_m, y_m, z_m (the predicted position), ax, ay, az (the action)
    statuses.csv    a row per agent status: its scalar fields; peers and bad-message counts as
                    JSON text
    crazyflies.csv  a row per Crazyflie per bridge status (phase, action, battery, link, ...)
    commands.csv    a row per operator command the recording holds (kind, target, the values)

``t_s`` is seconds since the recording's first message; ``log_time_ns`` is the recorder's
receive time (Unix ns), the same as the MCAP's, so a row finds its message. pandas reads each
with `pandas.read_csv`.

`--to rosbag2 DIR` writes a ROS 2 bag (rosbag2, sqlite3 storage, CDR) with the `rosbags`
library, in standard types that `ros2 bag info`, rviz and PlotJuggler read without our messages:

    /ibr/<id>/pose    geometry_msgs/msg/PoseStamped, per world state (frame ``world``)
    /ibr/<id>/plan    nav_msgs/msg/Path, per plan: its predicted positions, each stamped with
                      its step's time
    /ibr/obstacles    visualization_msgs/msg/MarkerArray, once: the spheres, the boxes and the
                      bounds of the world map

Stamps are the recorder's receive times. Messages that do not decode are skipped and counted.
"""

from __future__ import annotations

import csv
import json
import logging
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from bus_schemas.messages import (
    AgentStatus,
    Command,
    DeployStatus,
    Plan,
    SchemaError,
    WorldMap,
    WorldState,
    decode,
)
from coordinator.record import RecordingError, json_message_type

log = logging.getLogger("coordinator.export")

FORMATS = ("csv", "rosbag2")
FRAME = "world"


class ExportError(ValueError):
    """Raised when an export cannot be written (the output exists, or an extra is missing)."""


@dataclass
class Exported:
    """What an export wrote: rows (CSV) or messages (bag) per table or topic, and the
    recorded messages it could not decode, by topic."""

    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    skipped: Counter = field(default_factory=Counter)


@dataclass(frozen=True)
class _Message:
    topic: str
    log_time_ns: int
    msg: Any


def read_messages(path: Path, skipped: Counter) -> Iterator[_Message]:
    """The recording's bus messages in log-time order, decoded; what does not decode is
    counted in ``skipped`` by topic (the JSON and scene channels are derived, and left out).

    Raises:
        RecordingError: the file cannot be read or is not MCAP.
    """
    try:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
                kind = json_message_type(channel.topic)  # the recorder's own table
                if kind is None or channel.message_encoding != "msgpack":
                    continue
                try:
                    msg = decode(message.data, kind, key=channel.topic)
                except SchemaError:
                    skipped[channel.topic] += 1
                    continue
                yield _Message(channel.topic, message.log_time, msg)
    except OSError as e:
        raise RecordingError(f"{path}: cannot read ({e.strerror})") from None
    except RecordingError:
        raise
    except Exception as e:  # the mcap reader's own errors have no common base class
        raise RecordingError(f"{path}: not an MCAP recording ({type(e).__name__}: {e})") from None


def _plan_arrays(p: Plan) -> tuple[np.ndarray, np.ndarray]:
    h = p.positions.shape[0]
    return p.positions.to_numpy("positions", (h, 3)), p.actions.to_numpy("actions", (h, 3))


# --- CSV ----------------------------------------------------------------------------------------

POSE_COLUMNS = [
    "t_s",
    "log_time_ns",
    "tick",
    "id",
    "x_m",
    "y_m",
    "z_m",
    "vx_mps",
    "vy_mps",
    "vz_mps",
    "collided",
    "reached",
    "alive",
    "tracked",
]
PLAN_COLUMNS = [
    "t_s",
    "log_time_ns",
    "agent",
    "seq",
    "tick",
    "round",
    "beta",
    "prior",
    "ess",
    "kl_bits",
    "step",
    "t_plan_s",
    "x_m",
    "y_m",
    "z_m",
    "ax",
    "ay",
    "az",
]
STATUS_COLUMNS = [
    "t_s",
    "log_time_ns",
    "agent",
    "seq",
    "state",
    "tick",
    "beta",
    "prior_id",
    "prior_kind",
    "kl_budget_bits",
    "kl_bits",
    "ess",
    "plan_seq",
    "plan_rate_hz",
    "plan_rate_cap_hz",
    "peer_plans_received",
    "peer_plans_per_s",
    "goal_x_m",
    "goal_y_m",
    "goal_z_m",
    "x_m",
    "y_m",
    "z_m",
    "peers_alive",
    "bad_messages",
]
CRAZYFLIE_COLUMNS = [
    "t_s",
    "log_time_ns",
    "id",
    "phase",
    "action",
    "reason",
    "battery_v",
    "link_rssi",
    "supervisor",
    "rejected_poses",
]
COMMAND_COLUMNS = [
    "t_s",
    "log_time_ns",
    "cmd_id",
    "kind",
    "target",
    "prior",
    "beta",
    "budget_bits",
    "goal_x_m",
    "goal_y_m",
    "goal_z_m",
]
TABLES = {
    "poses": POSE_COLUMNS,
    "plans": PLAN_COLUMNS,
    "statuses": STATUS_COLUMNS,
    "crazyflies": CRAZYFLIE_COLUMNS,
    "commands": COMMAND_COLUMNS,
}


def _xyz(v: Any) -> list[Any]:
    return ["", "", ""] if v is None else [float(v[0]), float(v[1]), float(v[2])]


def _pose_rows(msg: WorldState) -> Iterator[list[Any]]:
    for d in msg.drones:
        yield [msg.tick, d.id, *_xyz(d.position), *_xyz(d.velocity), d.collided, d.reached,
               d.alive, d.tracked]  # fmt: skip


def _plan_rows(msg: Plan) -> Iterator[list[Any]]:
    pos, act = _plan_arrays(msg)
    for k in range(pos.shape[0]):
        yield [msg.agent_id, msg.seq, msg.tick, msg.ibr_round, msg.beta, msg.prior_id, msg.ess,
               msg.kl_bits, k, round((k + 1) * msg.dt_s, 9), *pos[k].tolist(),
               *act[k].tolist()]  # fmt: skip


def _status_rows(msg: AgentStatus) -> Iterator[list[Any]]:
    yield [msg.agent_id, msg.seq, msg.state, msg.tick, msg.beta, msg.prior_id, msg.prior_kind,
           msg.kl_budget_bits, msg.kl_bits, msg.ess, msg.plan_seq, msg.plan_rate_hz,
           msg.plan_rate_cap_hz, msg.peer_plans_received, msg.peer_plans_per_s, *_xyz(msg.goal),
           *_xyz(msg.position), json.dumps(list(msg.peers_alive)),
           json.dumps(dict(msg.bad_messages))]  # fmt: skip


def _crazyflie_rows(msg: DeployStatus) -> Iterator[list[Any]]:
    for d in msg.drones:
        yield [d.id, d.phase, d.action, d.reason, d.battery_v, d.link_rssi, d.supervisor,
               d.rejected_poses]  # fmt: skip


def _command_rows(msg: Command) -> Iterator[list[Any]]:
    yield [msg.cmd_id, msg.kind, msg.target, msg.prior, msg.beta, msg.budget_bits,
           *_xyz(msg.goal)]  # fmt: skip


_ROWS: dict[type, tuple[str, Callable[[Any], Iterator[list[Any]]]]] = {
    WorldState: ("poses", _pose_rows),
    Plan: ("plans", _plan_rows),
    AgentStatus: ("statuses", _status_rows),
    DeployStatus: ("crazyflies", _crazyflie_rows),
    Command: ("commands", _command_rows),
}
"""Each message type's table and its rows (after the time columns)."""


def _rows(m: _Message, t_s: float) -> Iterator[tuple[str, list[Any]]]:
    """The (table, row) pairs one message gives."""
    table, rows = _ROWS.get(type(m.msg), (None, None))
    if rows is None:
        return
    head = [round(t_s, 6), m.log_time_ns]
    for row in rows(m.msg):
        yield table, [*head, *row]


def _fresh_dir(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"{out}: exists and is not an empty folder (nothing was overwritten)")
    if not out.parent.is_dir():
        raise ExportError(f"{out}: folder {str(out.parent)!r} does not exist")


def export_csv(recording: str | Path, out: str | Path) -> Exported:
    """Write the tables of ``recording`` into the new folder ``out`` (see the module doc).

    Raises:
        RecordingError: the recording cannot be read.
        ExportError: ``out`` exists and is not empty, or its parent does not exist.
    """
    recording, out = Path(recording), Path(out)
    _fresh_dir(out)
    result = Exported(out, {name: 0 for name in TABLES})
    tmp = out.with_name(out.name + ".partial")
    tmp.mkdir(exist_ok=True)
    files = {name: open(tmp / f"{name}.csv", "w", newline="") for name in TABLES}
    try:
        writers = {name: csv.writer(f) for name, f in files.items()}
        for name, columns in TABLES.items():
            writers[name].writerow(columns)
        t0: int | None = None
        for m in read_messages(recording, result.skipped):
            t0 = m.log_time_ns if t0 is None else t0
            for table, row in _rows(m, (m.log_time_ns - t0) / 1e9):
                writers[table].writerow(["" if v is None else v for v in row])
                result.counts[table] += 1
    except BaseException:
        for f in files.values():
            f.close()
        for p in tmp.iterdir():
            p.unlink()
        tmp.rmdir()
        raise
    for f in files.values():
        f.close()
    if out.exists():
        out.rmdir()
    tmp.rename(out)
    return result


# --- ROS 2 bag ----------------------------------------------------------------------------------


class _Ros:
    """The ROS 2 message classes of one type store (rosbags' Humble definitions)."""

    def __init__(self) -> None:
        try:  # the `export` extra: rosbags
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise ExportError(
                "--to rosbag2 needs the rosbags library: pip install -e '.[export]'"
            ) from None
        self.store = get_typestore(Stores.ROS2_HUMBLE)
        t = self.store.types
        self.Time = t["builtin_interfaces/msg/Time"]
        self.Duration = t["builtin_interfaces/msg/Duration"]
        self.Header = t["std_msgs/msg/Header"]
        self.ColorRGBA = t["std_msgs/msg/ColorRGBA"]
        self.Point = t["geometry_msgs/msg/Point"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.Pose = t["geometry_msgs/msg/Pose"]
        self.PoseStamped = t["geometry_msgs/msg/PoseStamped"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Path = t["nav_msgs/msg/Path"]
        self.Marker = t["visualization_msgs/msg/Marker"]
        self.MarkerArray = t["visualization_msgs/msg/MarkerArray"]
        self.CompressedImage = t["sensor_msgs/msg/CompressedImage"]
        self.MeshFile = t["visualization_msgs/msg/MeshFile"]

    def header(self, t_ns: int) -> Any:
        stamp = self.Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        return self.Header(stamp=stamp, frame_id=FRAME)

    def pose(self, t_ns: int, xyz: Any) -> Any:
        point = self.Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
        level = self.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        return self.PoseStamped(
            header=self.header(t_ns), pose=self.Pose(position=point, orientation=level)
        )

    def path(self, t_ns: int, p: Plan) -> Any:
        pos, _ = _plan_arrays(p)
        step_ns = round(p.dt_s * 1e9)
        poses = [self.pose(t_ns + (k + 1) * step_ns, pos[k]) for k in range(pos.shape[0])]
        return self.Path(header=self.header(t_ns), poses=poses)

    def marker(self, t_ns: int, mid: int, kind: int, centre: Any, size: Any, rgba: Any) -> Any:
        return self.Marker(
            header=self.header(t_ns),
            ns="obstacles",
            id=mid,
            type=kind,
            action=self.Marker.ADD,
            pose=self.pose(t_ns, centre).pose,
            scale=self.Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
            color=self.ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=self.Duration(sec=0, nanosec=0),  # forever
            frame_locked=False,
            points=[],
            colors=[],
            texture_resource="",
            texture=self.CompressedImage(
                header=self.header(t_ns), format="", data=np.zeros(0, dtype=np.uint8)
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=self.MeshFile(filename="", data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False,
        )

    def obstacles(self, t_ns: int, m: WorldMap) -> Any:
        """The map's spheres (SPHERE, diameter 2r), boxes (CUBE) and bounds (a faint CUBE)."""
        grey, box, bounds = (0.6, 0.6, 0.6, 0.8), (0.5, 0.5, 0.7, 0.8), (0.2, 0.6, 1.0, 0.05)
        markers = []
        for s in np.asarray(m.spheres, dtype=float).reshape(-1, 4):
            d = 2.0 * s[3]
            markers.append(
                self.marker(t_ns, len(markers), self.Marker.SPHERE, s[:3], (d, d, d), grey)
            )
        for b in np.asarray(m.boxes, dtype=float).reshape(-1, 6):
            lo, hi = b[:3], b[3:]
            markers.append(
                self.marker(t_ns, len(markers), self.Marker.CUBE, (lo + hi) / 2, hi - lo, box)
            )
        lo, hi = np.asarray(m.bounds[0::2], dtype=float), np.asarray(m.bounds[1::2], dtype=float)
        markers.append(
            self.marker(t_ns, len(markers), self.Marker.CUBE, (lo + hi) / 2, hi - lo, bounds)
        )
        return self.MarkerArray(markers=markers)


def export_rosbag2(recording: str | Path, out: str | Path) -> Exported:
    """Write ``recording`` as a ROS 2 bag into the new folder ``out`` (see the module doc).

    Raises:
        RecordingError: the recording cannot be read.
        ExportError: ``out`` exists, its parent does not, or rosbags is not installed.
    """
    recording, out = Path(recording), Path(out)
    if out.exists():
        raise ExportError(f"{out}: exists (a bag is a new folder; nothing was overwritten)")
    if not out.parent.is_dir():
        raise ExportError(f"{out}: folder {str(out.parent)!r} does not exist")
    ros = _Ros()
    from rosbags.rosbag2 import Writer  # the `export` extra, checked by _Ros

    result = Exported(out)
    conns: dict[str, Any] = {}

    def write(topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, msgtype, typestore=ros.store)
            result.counts[topic] = 0
        writer.write(conns[topic], t_ns, ros.store.serialize_cdr(msg, msgtype))
        result.counts[topic] += 1

    with Writer(out, version=8) as writer:
        for m in read_messages(recording, result.skipped):
            t, msg = m.log_time_ns, m.msg
            if isinstance(msg, WorldMap) and "/ibr/obstacles" not in conns:
                write(
                    "/ibr/obstacles", "visualization_msgs/msg/MarkerArray", t, ros.obstacles(t, msg)
                )
            elif isinstance(msg, WorldState):
                for d in msg.drones:
                    write(
                        f"/ibr/{d.id}/pose",
                        "geometry_msgs/msg/PoseStamped",
                        t,
                        ros.pose(t, d.position),
                    )
            elif isinstance(msg, Plan):
                write(f"/ibr/{msg.agent_id}/plan", "nav_msgs/msg/Path", t, ros.path(t, msg))
    return result


def export(recording: str | Path, to: str, out: str | Path) -> Exported:
    """`export_csv` or `export_rosbag2`, by ``to`` (one of `FORMATS`)."""
    if to == "csv":
        return export_csv(recording, out)
    if to == "rosbag2":
        return export_rosbag2(recording, out)
    raise ExportError(f"--to must be one of {', '.join(FORMATS)}, got {to!r}")
