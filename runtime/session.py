"""The one helper that opens a Zenoh session from the flags every process shares.

    --mode client|peer|router   --connect ENDPOINT ...   --listen ENDPOINT ...   --config FILE
    --keys DIR --identity NAME  (the secured bus: mutual TLS and the router's ACL)

The default is the embedded bus: a client of ``tcp/127.0.0.1:7447``, where `coordinator
launch` (or `coordinator bus`) runs the router. Multicast scouting is off, shared memory is off
(slower at these sizes and it leaves files in /dev/shm after a kill), and the link lease is 1 s,
so a hung process's liveliness token goes within about a second.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated, Literal

import tyro
import zenoh

from runtime.busconfig import DEFAULT_ENDPOINT, DEFAULT_PORT, MODES, BusConfig, BusConfigError
from runtime.security import secure_bus

__all__ = [  # the value types are re-exported: a process needs only this module to get on the bus
    "DEFAULT_ENDPOINT",
    "DEFAULT_PORT",
    "MODES",
    "PROCESS_BUS_WAIT_S",
    "BusConfig",
    "BusConfigError",
    "BusFlags",
    "BusFlagsArg",
    "add_bus_arguments",
    "bus_from_args",
    "bus_to_args",
    "open_session",
    "router_config",
    "zenoh_config",
    "zenoh_reason",
]


def router_config(
    endpoint: str = DEFAULT_ENDPOINT,
    *,
    keys_dir: Path | None = None,
    agent_ids: tuple[str, ...] = (),
) -> BusConfig:
    """A router listening on ``endpoint`` (what `coordinator launch` and `coordinator bus` run);
    with ``keys_dir``, secured: mutual TLS as the ``router`` identity and the ACL for
    ``agent_ids``."""
    bus = BusConfig(mode="router", connect=(), listen=(endpoint,))
    if keys_dir is None:
        return bus
    bus = secure_bus(bus, keys_dir, "router", agent_ids)
    return replace(bus, keys_dir=Path(keys_dir), identity="router")


@dataclass(frozen=True)
class BusFlags:
    """bus (Zenoh): how this process reaches the bus (docs/runtime.md, docs/security.md)."""

    mode: Literal["client", "peer", "router"] | None = None
    """Zenoh mode (default: client)"""
    connect: Annotated[
        tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="ENDPOINT")
    ] = ()
    """endpoint to connect to, repeatable (default: tcp/127.0.0.1:7447)"""
    listen: Annotated[
        tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="ENDPOINT")
    ] = ()
    """endpoint to listen on, repeatable"""
    config: Annotated[Path | None, tyro.conf.arg(metavar="FILE")] = None
    """Zenoh JSON5 config file; the flags may not contradict it (docs/security.md)"""
    keys: Annotated[Path | None, tyro.conf.arg(metavar="DIR")] = None
    """a key set (coordinator keys init): speak mutual TLS to a secured router"""
    identity: Annotated[str | None, tyro.conf.arg(metavar="NAME")] = None
    """this process's identity in --keys (default: the process's own: an agent's id)"""

    def to_bus(self, identity: str | None = None) -> BusConfig:
        """The `BusConfig` these flags describe; ``identity`` is the default for ``--keys``.

        Raises:
            BusConfigError: as `bus_from_args`.
        """
        return bus_from_args(self, identity=identity)


BusFlagsArg = Annotated[BusFlags, tyro.conf.OmitArgPrefixes]
"""A config dataclass's field of bus flags, spelt ``--mode``, ``--connect`` ... (no prefix)."""


def add_bus_arguments(parser: argparse.ArgumentParser, *, identity: str | None = None) -> None:
    """The shared bus flags; ``identity`` names this process's default identity on a secured
    bus (an agent's is its id)."""
    g = parser.add_argument_group("bus (Zenoh)")
    g.add_argument("--mode", choices=MODES, help="Zenoh mode (default: client)")
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {DEFAULT_ENDPOINT})",
    )
    g.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on, repeatable"
    )
    g.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 config file; the flags may not contradict it (docs/security.md)",
    )
    g.add_argument(
        "--keys",
        type=Path,
        metavar="DIR",
        help="a key set (coordinator keys init): speak mutual TLS to a secured router",
    )
    g.add_argument(
        "--identity",
        metavar="NAME",
        help="this process's identity in --keys"
        + (f" (default: {identity})" if identity else " (default: the agent id)"),
    )


def bus_from_args(
    args: argparse.Namespace | BusFlags, *, identity: str | None = None
) -> BusConfig:
    """The `BusConfig` the shared flags describe; ``identity`` is the default for ``--keys``.

    With ``--config FILE`` and no ``--connect`` or ``--listen``, the file's endpoints are used.

    Raises:
        BusConfigError: a bad endpoint, a missing file, or keys without an identity.
    """
    connect = tuple(args.connect or ())
    listen = tuple(args.listen or ())
    mode = args.mode or "client"
    from_file = args.config is not None and not connect and not listen
    if not connect and mode == "client" and not from_file:
        connect = (DEFAULT_ENDPOINT,)
    for ep in (*connect, *listen):
        if "/" not in ep:
            raise BusConfigError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447")
    if args.config is not None and not args.config.is_file():
        raise BusConfigError(f"--config: {args.config}: no such file")
    bus = BusConfig(
        mode=mode,
        connect=connect,
        listen=listen,
        config_file=args.config,
        endpoints_from_file=from_file,
    )
    keys = getattr(args, "keys", None)
    if keys is None:
        return bus
    name = getattr(args, "identity", None) or identity
    if not name:
        raise BusConfigError("--keys needs --identity NAME")
    if from_file:
        raise BusConfigError("--keys needs --connect (the router's tls/ endpoint)")
    return replace(secure_bus(bus, keys, name), keys_dir=keys, identity=name)


def bus_to_args(bus: BusConfig, identity: str | None = None) -> list[str]:
    """Flags that give a child process the same bus (with ``identity`` on a secured bus)."""
    out = ["--mode", bus.mode]
    for ep in bus.connect:
        out += ["--connect", ep]
    for ep in bus.listen:
        out += ["--listen", ep]
    if bus.config_file is not None:
        out += ["--config", str(bus.config_file)]
    if bus.keys_dir is not None:
        out += ["--keys", str(bus.keys_dir), "--identity", identity or bus.identity or ""]
    return out


def zenoh_config(bus: BusConfig):
    """The `zenoh.Config` for ``bus``: the file first, then the flags and ``extra``.

    The flags never silently overwrite the file: where the file sets ``mode``, the endpoints
    or a key of ``extra`` to something other than Zenoh's default and the flags give another
    value, this raises (without ``--connect``/``--listen`` the file's endpoints are used).
    Multicast scouting off, shared memory off, the 1 s lease and gossip in peer mode are the
    bus's policy and always set.

    Raises:
        BusConfigError: the file does not load, or it and the flags disagree.
    """
    extra = list(bus.extra)
    flags = [("mode", json.dumps(bus.mode))]
    if not bus.endpoints_from_file:
        flags += [
            ("connect/endpoints", json.dumps(list(bus.connect))),
            ("listen/endpoints", json.dumps(list(bus.listen))),
        ]
    try:
        cfg = zenoh.Config.from_file(str(bus.config_file)) if bus.config_file else zenoh.Config()
        if bus.config_file is not None:
            _refuse_conflicts(cfg, [*flags, *extra], bus.config_file)
        for key, value in flags:
            cfg.insert_json5(key, value)
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("transport/shared_memory/enabled", "false")
        cfg.insert_json5("transport/link/tx/lease", str(int(bus.lease_ms)))
        if bus.mode == "peer":
            cfg.insert_json5("scouting/gossip/enabled", "true")
        for key, value in extra:
            cfg.insert_json5(key, value)
    except zenoh.ZError as e:
        raise BusConfigError(f"bad Zenoh config: {e}") from None
    return cfg


def _refuse_conflicts(cfg, pairs: list[tuple[str, str]], path: Path) -> None:
    default = zenoh.Config()
    for key, value in pairs:
        in_file = cfg.get_json(key)
        if in_file == default.get_json(key):
            continue  # the file leaves it alone
        probe = zenoh.Config()
        probe.insert_json5(key, value)
        wanted = probe.get_json(key)
        if json.loads(in_file) != json.loads(wanted):
            raise BusConfigError(
                f"--config {path}: sets {key} = {in_file}, but the flags give {wanted}; "
                "set it in one place (drop it from the file or pass the same value)"
            )


PROCESS_BUS_WAIT_S = 30.0
"""How long a process started by hand (an agent, the world, ``deploy fly``) waits for the router
to listen before it gives up: started in any order, they find each other."""

_RUST_PLACE = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def zenoh_reason(e: BaseException) -> str:
    """Zenoh's error text without the Rust source place it names (``at .../orchestrator.rs:447``),
    which says nothing to a user."""
    return _RUST_PLACE.sub("", str(e)).strip()


def open_session(
    bus: BusConfig,
    *,
    wait_s: float = 0.0,
    log: logging.Logger | None = None,
    stop: threading.Event | None = None,
):
    """Open a Zenoh session; use it in a ``with`` block so that it is closed on exit.

    A client whose router does not answer yet retries for up to ``wait_s`` (saying so once on
    ``log``), so that processes started by hand need no order; ``stop`` ends the wait.

    Raises:
        BusConfigError: the config is invalid, or the endpoints cannot be used within
            ``wait_s``.
    """
    cfg = zenoh_config(bus)
    deadline = time.monotonic() + wait_s
    said = False
    while True:
        try:
            return zenoh.open(cfg)
        except zenoh.ZError as e:
            reason = zenoh_reason(e)
            if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
                waited = f" (waited {wait_s:g} s)" if wait_s > 0 else ""
                raise BusConfigError(
                    f"cannot open the Zenoh session ({bus.mode}, connect "
                    f"{list(bus.connect)}, listen {list(bus.listen)}){waited}: {reason}"
                ) from None
        if log is not None and not said:
            log.warning(
                "waiting up to %g s for the bus at %s (%s)", wait_s, ", ".join(bus.connect), reason
            )
            said = True
        time.sleep(0.5)
        cfg = zenoh_config(bus)  # a Config is consumed by zenoh.open
