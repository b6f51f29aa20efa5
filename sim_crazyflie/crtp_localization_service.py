"""The localization port (0x6): external position and pose, and the emergency stop.

Firmware: ``src/modules/src/crtp_localization_service.c`` (``extPositionHandler``,
``extPositionPackedHandler``, ``genericLocHandle``: e-stop, e-stop watchdog, extpose, packed
extpose, LPP short packets, lighthouse persist). Packed items carry a radio id and millimetres;
only this vehicle's items are used. The measurements go to the estimator
(`sim_crazyflie.estimator`).
"""

from __future__ import annotations

import struct

from sim_crazyflie.crtp_packet import PORT_LOCALIZATION, BadPacketError, need, packet, unpack_exact
from sim_crazyflie.math3d import decompress_quaternion
from sim_crazyflie.vehicle import Vehicle

EXT_POSITION, GENERIC, EXT_POSITION_PACKED = 0, 1, 2  # channels
# Generic channel types (locsrv_t in crtp_localization_service.h).
LPS_SHORT_LPP_PACKET, EMERGENCY_STOP, EMERGENCY_STOP_WATCHDOG = 2, 3, 4
EXT_POSE, EXT_POSE_PACKED, LH_PERSIST_DATA = 8, 9, 11


def handle(v: Vehicle, channel: int, payload: bytes) -> list[bytes]:
    """Answer (mostly: take) one packet on the localization port."""
    if channel == EXT_POSITION:
        need(payload, 12)
        x, y, z = unpack_exact(payload[:12], "<fff")
        v.extpos(x, y, z)
        return []
    if channel == EXT_POSITION_PACKED:  # items of (id, x, y, z mm)
        if len(payload) < 7:
            raise BadPacketError("packed extpos size")
        for k in range(len(payload) // 7):
            rid, x, y, z = struct.unpack_from("<Bhhh", payload, 7 * k)
            if rid == v.radio_id:
                v.extpos(x / 1000.0, y / 1000.0, z / 1000.0, kind="extpos_packed")
        return []
    if channel != GENERIC:
        raise BadPacketError("localization channel")
    return _generic(v, payload)


def _generic(v: Vehicle, payload: bytes) -> list[bytes]:
    need(payload, 1)
    kind = payload[0]
    if kind == EMERGENCY_STOP:
        v.emergency_stop("localization")
        return []
    if kind == EMERGENCY_STOP_WATCHDOG:
        v.estop_watchdog()
        return []
    if kind == EXT_POSE:
        vals = unpack_exact(payload[1:29], "<fffffff")
        v.extpose(*vals)
        return []
    if kind == EXT_POSE_PACKED:
        items = payload[1:]
        if len(items) < 11:
            raise BadPacketError("packed extpose size")
        for k in range(len(items) // 11):
            rid, x, y, z, q = struct.unpack_from("<BhhhI", items, 11 * k)
            if rid == v.radio_id:
                v.extpose(x / 1000.0, y / 1000.0, z / 1000.0, *decompress_quaternion(q))
        return []
    if kind == LPS_SHORT_LPP_PACKET:  # no loco deck: answered "not sent"
        need(payload, 2)
        return [packet(PORT_LOCALIZATION, GENERIC, bytes((kind, payload[1], 0)))]
    if kind == LH_PERSIST_DATA:  # no lighthouse deck
        return [packet(PORT_LOCALIZATION, GENERIC, bytes((kind, 0)))]
    raise BadPacketError("localization type")
