"""Recording every bus message to MCAP, and reading a recording back.

Each key is an MCAP channel (topic = the key), each message keeps its exact msgpack bytes
(message encoding ``msgpack``, schema named after the message type) and is stamped with its
receive time. The world map is queried once at the start and stored on ``ibr/world/map``.

Recording never slows the agents: the Zenoh callback only puts the bytes into a bounded queue;
a writer thread writes them. When the queue is full, messages are dropped and counted.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import numpy as np

from bus_schemas import keys
from bus_schemas.messages import SchemaError, WorldMap, WorldState, decode

_SCHEMAS = {
    "plan": "ibr.Plan",
    "status": "ibr.AgentStatus",
    "state": "ibr.WorldState",
    "map": "ibr.WorldMap",
    "cmd": "ibr.Command",
}


def _schema_for(key: str) -> str:
    return _SCHEMAS.get(key.rsplit("/", 1)[-1], "ibr.Unknown")


class Recorder:
    """Subscribe to ``ibr/**`` on ``session`` and write an MCAP file until `close`."""

    def __init__(self, session, path: str | Path, *, queue_size: int = 20000) -> None:
        from mcap.writer import Writer

        self.path = Path(path)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="informed-br")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._q: queue.Queue = queue.Queue(maxsize=queue_size)
        self.written = 0
        self.dropped = 0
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
        self._put(str(sample.key_expr), sample.payload.to_bytes())

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            key, data, t = item
            if key == keys.WORLD_STATE and not self._have_map:
                self._fetch_map()  # the world is up: its map belongs in the recording
            self._write(key, data, t)

    def _fetch_map(self) -> None:
        self._have_map = True
        for reply in self._session.get(keys.WORLD_MAP, timeout=1.0):
            if reply.ok is not None:
                self._write(keys.WORLD_MAP, reply.ok.payload.to_bytes(), time.time_ns())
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
    from mcap.reader import make_reader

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
