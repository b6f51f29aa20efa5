"""CRTP packets as the firmware's ``src/modules/interface/crtp.h`` defines them.

One datagram is one CRTP packet: a header byte (port in bits 7..4, channel in bits 1..0;
cflib sets bits 3..2, which the answers here set too) and up to 30 payload bytes
(``cflib/crtp/udpdriver.py``). Every service module (one per port, named after the firmware's)
builds its answers with `packet` and refuses what the firmware would not accept with
`BadPacketError`; `sim_crazyflie.crtp` counts and drops those.
"""

from __future__ import annotations

import math
import struct

MAX_PAYLOAD = 30  # CRTP_MAX_DATA_SIZE

# Ports (crtp.h CRTPPort).
PORT_CONSOLE, PORT_PARAM, PORT_COMMANDER, PORT_MEM, PORT_LOG = 0x0, 0x2, 0x3, 0x4, 0x5
PORT_LOCALIZATION, PORT_GENERIC, PORT_HL, PORT_SUPERVISOR = 0x6, 0x7, 0x8, 0x9
PORT_PLATFORM, PORT_LINK = 0xD, 0xF

# errno values the firmware answers with.
ENOENT, E2BIG, ENOEXEC, ENOMEM, EEXIST, EINVAL, EACCES = 2, 7, 8, 12, 17, 22, 13

# TOC commands shared by the log and param ports (log.c, param_logic.c).
TOC_CMD_ITEM_V2, TOC_CMD_INFO_V2 = 2, 3


def packet(port: int, channel: int, payload: bytes = b"") -> bytes:
    """One datagram: header (port, channel, link bits 3..2 set) + payload (<= 30 bytes)."""
    return bytes(((port & 0x0F) << 4 | 0x0C | (channel & 0x03),)) + payload[:MAX_PAYLOAD]


class BadPacketError(ValueError):
    """Raised when a datagram is one the firmware would not accept (wrong size, unknown
    command...)."""


def need(payload: bytes, n: int) -> None:
    """Refuse a payload shorter than ``n`` bytes."""
    if len(payload) < n:
        raise BadPacketError(f"need {n} bytes, got {len(payload)}")


def finite(*vals: float) -> bool:
    """True if every value is finite (the firmware drops a NaN or infinite command)."""
    return all(math.isfinite(v) for v in vals)


def unpack_exact(data: bytes, fmt: str) -> tuple:
    """``data`` unpacked as ``fmt``, which it must fill exactly, its floats finite."""
    if len(data) != struct.calcsize(fmt):
        raise BadPacketError(f"setpoint size {len(data)}")
    vals = struct.unpack(fmt, data)
    if not finite(*[x for x in vals if isinstance(x, float)]):
        raise BadPacketError("non-finite setpoint")
    return vals


def unpack_prefix(data: bytes, fmt: str, what: str) -> tuple:
    """The start of ``data`` unpacked as ``fmt`` (longer data is allowed), its floats finite;
    ``what`` names the packet in the refusal."""
    if len(data) < struct.calcsize(fmt):
        raise BadPacketError(f"{what} size")
    vals = struct.unpack_from(fmt, data, 0)
    if not finite(*[x for x in vals if isinstance(x, float)]):
        raise BadPacketError(f"non-finite {what}")
    return vals
