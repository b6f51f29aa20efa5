"""The memory port (0x4): the simulator has no memories.

Firmware: ``src/modules/src/crtp_mem.c`` (``createNbrResponse``). cflib asks how many memories
there are when it connects; the answer is none, so it asks nothing more.
"""

from __future__ import annotations

from sim_crazyflie.crtp_packet import PORT_MEM, BadPacketError, need, packet

SETTINGS = 0  # channel
CMD_GET_NBR = 1


def handle(channel: int, payload: bytes) -> list[bytes]:
    """Answer one packet on the memory port."""
    if channel == SETTINGS:
        need(payload, 1)
        if payload[0] == CMD_GET_NBR:
            return [packet(PORT_MEM, SETTINGS, bytes((CMD_GET_NBR, 0)))]
    raise BadPacketError("memory request")
