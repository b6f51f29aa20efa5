"""The commander ports: legacy setpoints (0x3) and generic setpoints and meta commands (0x7).

Firmware: ``src/modules/src/crtp_commander.c`` (``commanderCrtpCB``: both ports, and the
``notifySetpointsStop`` meta command); the packets are decoded by ``crtp_commander_rpyt.c``
(roll, pitch, yaw rate, thrust ``<fffH``; its thrust lock is the commander's,
`sim_crazyflie.commander`) and ``crtp_commander_generic.c``
(`sim_crazyflie.crtp_commander_generic`). Every setpoint arrives with priority 2 (CRTP).
"""

from __future__ import annotations

import struct

from sim_crazyflie.crtp_commander_generic import decode_setpoint
from sim_crazyflie.crtp_packet import BadPacketError, finite, need
from sim_crazyflie.vehicle import Vehicle

SET_SETPOINT_CHANNEL, META_COMMAND_CHANNEL = 0, 1  # the generic port's channels
META_NOTIFY_SETPOINTS_STOP = 0


def handle_rpyt(v: Vehicle, channel: int, payload: bytes) -> list[bytes]:
    """One legacy commander packet (port 0x3): roll, pitch [deg], yaw rate [deg/s], thrust."""
    if channel != 0:
        raise BadPacketError("legacy commander channel")
    need(payload, 14)
    roll, pitch, yawrate, thrust = struct.unpack_from("<fffH", payload, 0)
    if not finite(roll, pitch, yawrate):
        raise BadPacketError("non-finite setpoint")
    v.receive_rpyt(roll, pitch, yawrate, thrust)
    return []


def handle_generic(v: Vehicle, channel: int, payload: bytes) -> list[bytes]:
    """One generic commander packet (port 0x7): a setpoint, or a meta command."""
    if channel == META_COMMAND_CHANNEL:
        need(payload, 1)
        if payload[0] == META_NOTIFY_SETPOINTS_STOP:
            if len(payload) != 5:
                raise BadPacketError("notify setpoint stop size")
            v.notify_setpoint_stop(struct.unpack_from("<I", payload, 1)[0])
            return []
        raise BadPacketError("meta command")
    if channel != SET_SETPOINT_CHANNEL:
        raise BadPacketError("generic commander channel")
    need(payload, 1)
    v.receive_setpoint(decode_setpoint(payload[0], payload[1:]))
    return []
