"""How to reach the bus, as a value: `BusConfig` and its error (a leaf: `session` builds it
from flags, `security` adds the secured bus's entries to it)."""

from __future__ import annotations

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
        config_file: a Zenoh JSON5 config applied first (see `zenoh_config` for how it and the
            flags combine). keys_dir, identity: the secured bus (mutual TLS and the router's
            ACL, `runtime.security`): the key set and this process's identity in it.
        extra: further (json5 key, json5 value) pairs, applied last.
    """

    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    lease_ms: int = 1000
    extra: tuple[tuple[str, str], ...] = field(default=())
    keys_dir: Path | None = None
    identity: str | None = None
    endpoints_from_file: bool = False  # no --connect/--listen: the config file's are used

    @property
    def secured(self) -> bool:
        return self.keys_dir is not None
