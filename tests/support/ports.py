"""Free loopback UDP ports for the simulator's tests."""

from __future__ import annotations

import socket

from runtime.children import free_port

_handed_out: set[int] = set()


def free_udp_port() -> int:
    """A loopback UDP port that was free a moment ago and was not handed out before in this
    session (so a link still closing from an earlier test cannot reach a new vehicle)."""
    while True:
        port = free_port(socket.SOCK_DGRAM)
        if port not in _handed_out:
            _handed_out.add(port)
            return port
