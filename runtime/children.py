"""What a process needs to start others on this machine: a free loopback port or endpoint, and
the environment a child process of the team runs in.

The launcher, the benchmarks, the experiments and the tests all start the team's processes; they
take these from here so that a child's environment and a port's choice are decided once."""

from __future__ import annotations

import os
import socket


def free_ports(n: int = 1, kind: int = socket.SOCK_STREAM) -> list[int]:
    """``n`` loopback ports of ``kind`` (TCP or UDP) free right now: bound together, so they
    differ, then released (another process may still take one before the caller does)."""
    socks: list[socket.socket] = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, kind)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """One loopback port of ``kind`` free right now."""
    return free_ports(1, kind)[0]


def free_endpoint(proto: str = "tcp") -> str:
    """A Zenoh endpoint on a free loopback TCP port, e.g. ``tcp/127.0.0.1:40123`` (``proto``
    ``tls`` for the secured bus)."""
    return f"{proto}/127.0.0.1:{free_port()}"


def child_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a child process of the team: ``base`` (this process's environment by
    default) with unbuffered output, so its log lines arrive as written, and one BLAS thread,
    since there is one process per drone and thread pools would only fight over the cores."""
    env = dict(os.environ if base is None else base)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env["PYTHONUNBUFFERED"] = "1"
    return env
