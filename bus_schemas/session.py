"""The one helper that opens a Zenoh session from the flags every process shares.

    --mode client|peer|router   --connect ENDPOINT ...   --listen ENDPOINT ...   --config FILE

The default is the embedded bus: a client of ``tcp/127.0.0.1:7447``, where `coordinator
launch` (or `coordinator bus`) runs the router. Multicast scouting is off, shared memory is off
(slower at these sizes and it leaves files in /dev/shm after a kill), and the link lease is 1 s,
so a hung process's liveliness token goes within about a second.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
MODES = ("client", "peer", "router")


class BusConfigError(ValueError):
    """Raised when the bus flags or the Zenoh config file are invalid."""


@dataclass(frozen=True)
class BusConfig:
    """How to reach the bus.

    Attributes:
        mode: Zenoh mode. connect: endpoints to connect to. listen: endpoints to listen on.
        config_file: a Zenoh JSON5 config applied first; the flags override it.
    """

    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    lease_ms: int = 1000
    extra: tuple[tuple[str, str], ...] = field(default=())


def router_config(endpoint: str = DEFAULT_ENDPOINT) -> BusConfig:
    """A router listening on ``endpoint`` (what `coordinator launch` runs)."""
    return BusConfig(mode="router", connect=(), listen=(endpoint,))


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """The shared bus flags."""
    g = parser.add_argument_group("bus (Zenoh)")
    g.add_argument("--mode", choices=MODES, default="client", help="Zenoh mode (default: client)")
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {DEFAULT_ENDPOINT})",
    )
    g.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on, repeatable"
    )
    g.add_argument("--config", type=Path, metavar="FILE", help="Zenoh JSON5 config file")


def bus_from_args(args: argparse.Namespace) -> BusConfig:
    """The `BusConfig` the shared flags describe."""
    connect = tuple(args.connect or ())
    if not connect and args.mode == "client":
        connect = (DEFAULT_ENDPOINT,)
    for ep in (*connect, *(args.listen or ())):
        if "/" not in ep:
            raise BusConfigError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447")
    if args.config is not None and not args.config.is_file():
        raise BusConfigError(f"--config: {args.config}: no such file")
    return BusConfig(
        mode=args.mode, connect=connect, listen=tuple(args.listen or ()), config_file=args.config
    )


def bus_to_args(bus: BusConfig) -> list[str]:
    """Flags that give a child process the same bus."""
    out = ["--mode", bus.mode]
    for ep in bus.connect:
        out += ["--connect", ep]
    for ep in bus.listen:
        out += ["--listen", ep]
    if bus.config_file is not None:
        out += ["--config", str(bus.config_file)]
    return out


def zenoh_config(bus: BusConfig):
    """The `zenoh.Config` for ``bus``."""
    import zenoh

    try:
        cfg = zenoh.Config.from_file(str(bus.config_file)) if bus.config_file else zenoh.Config()
        cfg.insert_json5("mode", json.dumps(bus.mode))
        cfg.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
        cfg.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("transport/shared_memory/enabled", "false")
        cfg.insert_json5("transport/link/tx/lease", str(int(bus.lease_ms)))
        if bus.mode == "peer":
            cfg.insert_json5("scouting/gossip/enabled", "true")
        for key, value in bus.extra:
            cfg.insert_json5(key, value)
    except zenoh.ZError as e:
        raise BusConfigError(f"bad Zenoh config: {e}") from None
    return cfg


def open_session(bus: BusConfig):
    """Open a Zenoh session; use it in a ``with`` block so that it is closed on exit.

    Raises:
        BusConfigError: the config is invalid or the endpoints cannot be used.
    """
    import zenoh

    try:
        return zenoh.open(zenoh_config(bus))
    except zenoh.ZError as e:
        raise BusConfigError(
            f"cannot open the Zenoh session ({bus.mode}, connect "
            f"{list(bus.connect)}, listen {list(bus.listen)}): {e}"
        ) from None
