"""The platform port (0xD): platform commands, version queries and the app channel.

Firmware: ``src/modules/src/platformservice.c`` (``platformCommandProcess``,
``versionCommandProcess``). Arming and crash recovery here are deprecated since protocol 12
(the supervisor port has them now) but still served, as the firmware does.
"""

from __future__ import annotations

import struct

from sim_crazyflie.crtp_packet import PORT_PLATFORM, BadPacketError, need, packet
from sim_crazyflie.vehicle import Vehicle

CRTP_PROTOCOL_VERSION = 12  # crazyflie-firmware crtp.h
FIRMWARE_VERSION = "sim_crazyflie"
DEVICE_TYPE = "Crazyflie 2.1 (sim)"

PLATFORM_COMMAND, VERSION_COMMAND, APP_CHANNEL = 0, 1, 2  # channels


def handle(v: Vehicle, channel: int, payload: bytes) -> list[bytes]:
    """Answer one packet on the platform port."""
    if channel == PLATFORM_COMMAND:
        return _platform_command(v, payload)
    if channel == VERSION_COMMAND:
        return _version_command(payload)
    if channel == APP_CHANNEL:  # no app in the simulator
        return []
    raise BadPacketError("platform channel")


def _platform_command(v: Vehicle, payload: bytes) -> list[bytes]:
    need(payload, 1)
    cmd = payload[0]
    if cmd == 0:  # continuous wave: echoed
        return [packet(PORT_PLATFORM, 0, payload)]
    if cmd == 1:  # arming (deprecated since protocol 12, still served)
        if len(payload) < 2:
            return [packet(PORT_PLATFORM, 0, bytes((1, 0, int(v.armed))))]
        ok, armed = v.request_arming(bool(payload[1]))
        return [packet(PORT_PLATFORM, 0, bytes((1, int(ok), int(armed))))]
    if cmd == 2:  # crash recovery (deprecated)
        ok, rec = v.request_crash_recovery()
        return [packet(PORT_PLATFORM, 0, bytes((2, int(ok), int(rec))))]
    if cmd == 3:  # user notification: answered with an empty packet
        return [packet(PORT_PLATFORM, 0, b"")]
    raise BadPacketError("platform command")


def _version_command(payload: bytes) -> list[bytes]:
    need(payload, 1)
    cmd = payload[0]
    if cmd == 0:
        return [packet(PORT_PLATFORM, 1, struct.pack("<Bi", 0, CRTP_PROTOCOL_VERSION))]
    if cmd == 1:
        return [packet(PORT_PLATFORM, 1, b"\x01" + FIRMWARE_VERSION.encode()[:29])]
    if cmd == 2:
        return [packet(PORT_PLATFORM, 1, b"\x02" + DEVICE_TYPE.encode()[:29])]
    raise BadPacketError("version command")
