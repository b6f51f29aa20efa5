"""The supervisor port (0x9): the info bits, and arming, crash recovery and emergency stop.

Firmware: ``src/modules/src/crtp_supervisor.c`` (``handleSupervisorInfo``,
``handleSupervisorCommand``); answers carry ``cmd | 0x80``. The supervisor itself is
`sim_crazyflie.supervisor`.
"""

from __future__ import annotations

import struct

from sim_crazyflie.crtp_packet import PORT_SUPERVISOR, BadPacketError, need, packet
from sim_crazyflie.vehicle import Vehicle

INFO, COMMAND = 0, 1  # channels
CMD_ARM, CMD_RECOVER, CMD_ESTOP, CMD_ESTOP_WATCHDOG = 1, 2, 3, 4
INFO_BITFIELD = 0x0C


def handle(v: Vehicle, channel: int, payload: bytes) -> list[bytes]:
    """Answer one packet on the supervisor port."""
    need(payload, 1)
    cmd = payload[0]
    if channel == INFO:
        bits = v.info_bitfield
        if cmd == INFO_BITFIELD:
            return [packet(PORT_SUPERVISOR, INFO, struct.pack("<BH", 0x80 | cmd, bits))]
        if 1 <= cmd <= 11:  # one bit of the field
            return [packet(PORT_SUPERVISOR, INFO, bytes((0x80 | cmd, (bits >> (cmd - 1)) & 1)))]
        raise BadPacketError("supervisor info command")
    if channel != COMMAND:
        raise BadPacketError("supervisor channel")
    if cmd == CMD_ESTOP:
        v.emergency_stop("supervisor")
        return []
    if cmd == CMD_ESTOP_WATCHDOG:
        v.estop_watchdog()
        return []
    if cmd == CMD_ARM:
        need(payload, 2)
        ok, armed = v.request_arming(bool(payload[1]))
        return [packet(PORT_SUPERVISOR, COMMAND, bytes((0x81, int(ok), int(armed))))]
    if cmd == CMD_RECOVER:
        ok, rec = v.request_crash_recovery()
        return [packet(PORT_SUPERVISOR, COMMAND, bytes((0x82, int(ok), int(rec))))]
    raise BadPacketError("supervisor command")
