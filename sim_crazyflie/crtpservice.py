"""The link port (0xF): echo, source and sink.

Firmware: ``src/modules/src/crtpservice.c``. cflib pings with echo packets every 0.1 s while
connected and asks the source channel for its magic string before anything else, which is
where `sim_crazyflie.crtp` counts a connection.
"""

from __future__ import annotations

from sim_crazyflie.crtp_packet import MAX_PAYLOAD, PORT_LINK, BadPacketError, packet

ECHO, SOURCE, SINK = 0, 1, 2  # channels (crtpservice.c LinkNbr)

SOURCE_STRING = b"Bitcraze Crazyflie"


def handle(channel: int, payload: bytes) -> list[bytes]:
    """Answer one packet on the link port."""
    if channel == ECHO:  # cflib's latency ping
        return [packet(PORT_LINK, ECHO, payload)]
    if channel == SOURCE:  # the magic string cflib checks before asking the version
        return [packet(PORT_LINK, SOURCE, SOURCE_STRING.ljust(MAX_PAYLOAD, b"\0"))]
    if channel == SINK:
        return []
    raise BadPacketError("link channel")
