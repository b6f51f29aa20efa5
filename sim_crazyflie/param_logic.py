"""The param port (0x2): the TOC, read, write, and the misc commands.

Firmware: ``src/modules/src/param_logic.c`` (``paramTOCProcess``, ``paramReadProcess``,
``paramWriteProcess``, ``paramSetByName``, ``paramGetExtendedType(V2)``,
``paramPersistentStore``/``GetState``/``Clear``, ``paramGetDefaultValue(V2)``), dispatched by
``param_task.c``; channels and commands from ``param.h``. The table itself is
`sim_crazyflie.tables`; a write goes through `Vehicle.set_param`, which runs its side effect.
"""

from __future__ import annotations

import struct

from sim_crazyflie.crtp_packet import (
    EACCES,
    EINVAL,
    ENOENT,
    PORT_PARAM,
    TOC_CMD_INFO_V2,
    TOC_CMD_ITEM_V2,
    BadPacketError,
    need,
    packet,
)
from sim_crazyflie.tables import (
    EXTENDED_PERSISTENT,
    PARAM_BY_NAME,
    PARAM_TOC_CRC,
    PARAMS,
    ParamVar,
    fit_to_format,
    toc_item_payload,
)
from sim_crazyflie.vehicle import Vehicle

TOC_CH, READ_CH, WRITE_CH, MISC_CH = 0, 1, 2, 3
MISC_SETBYNAME, MISC_GET_EXTENDED_TYPE, MISC_PERSISTENT_STORE = 0, 2, 3
MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR, MISC_GET_DEFAULT_VALUE = 4, 5, 6
MISC_GET_EXTENDED_TYPE_V2, MISC_GET_DEFAULT_VALUE_V2 = 7, 8
PARAM_NOT_FOUND = 2  # ENOENT, as the v1 answers spell it


def handle(v: Vehicle, channel: int, payload: bytes) -> list[bytes]:
    """Answer one packet on the param port."""
    if channel == TOC_CH:
        return _toc(payload)
    if channel == READ_CH:
        need(payload, 2)
        (i,) = struct.unpack_from("<H", payload, 0)
        if i >= len(PARAMS):
            return [packet(PORT_PARAM, READ_CH, struct.pack("<HB", i, ENOENT))]
        p = PARAMS[i]
        val = struct.pack(p.fmt, v.params[p.full])
        return [packet(PORT_PARAM, READ_CH, struct.pack("<HB", i, 0) + val)]
    if channel == WRITE_CH:  # answered by echoing the packet, as paramWriteProcess does
        need(payload, 2)
        (i,) = struct.unpack_from("<H", payload, 0)
        if i >= len(PARAMS):
            return [packet(PORT_PARAM, WRITE_CH, struct.pack("<HB", i, PARAM_NOT_FOUND))]
        p = PARAMS[i]
        size = struct.calcsize(p.fmt)
        need(payload, 2 + size)
        if p.readonly:
            return []
        (value,) = struct.unpack_from(p.fmt, payload, 2)
        v.set_param(p.full, value, source="crtp")
        return [packet(PORT_PARAM, WRITE_CH, payload[: 2 + size])]
    if channel == MISC_CH:
        need(payload, 1)
        if payload[0] == MISC_SETBYNAME:
            return _set_by_name(v, payload)
        return _misc(v, payload)
    raise BadPacketError("param channel")


def _toc(payload: bytes) -> list[bytes]:
    need(payload, 1)
    cmd = payload[0]
    if cmd == TOC_CMD_INFO_V2:
        return [packet(PORT_PARAM, TOC_CH, struct.pack("<BHI", cmd, len(PARAMS), PARAM_TOC_CRC))]
    if cmd == TOC_CMD_ITEM_V2:
        need(payload, 3)
        (i,) = struct.unpack_from("<H", payload, 1)
        if i >= len(PARAMS):
            return [packet(PORT_PARAM, TOC_CH, bytes((cmd,)))]
        p = PARAMS[i]
        body = struct.pack("<BHB", cmd, i, p.toc_byte) + toc_item_payload(p.group, p.name)
        return [packet(PORT_PARAM, TOC_CH, body)]
    raise BadPacketError("param TOC command")


def _set_by_name(v: Vehicle, payload: bytes) -> list[bytes]:
    """``[0, group\\0, name\\0, type, value]``: the type must match the param's."""
    parts = payload[1:].split(b"\0", 2)
    if len(parts) < 3:
        raise BadPacketError("set by name")
    group, name = parts[0].decode(), parts[1].decode()
    rest = parts[2]
    need(rest, 1)
    ptype = rest[0]
    head = payload[: 1 + len(parts[0]) + 1 + len(parts[1]) + 1]
    full = f"{group}.{name}"
    pdef = PARAM_BY_NAME.get(full)
    if pdef is None:
        err = ENOENT
    elif ptype != pdef.ptype:
        err = EINVAL
    elif pdef.readonly:
        err = EACCES
    else:
        size = struct.calcsize(pdef.fmt)
        need(rest, 1 + size)
        (value,) = struct.unpack_from(pdef.fmt, rest, 1)
        v.set_param(full, value, source="crtp-by-name")
        err = 0
    return [packet(PORT_PARAM, MISC_CH, head + bytes((err,)))]


def _misc(v: Vehicle, payload: bytes) -> list[bytes]:
    """The misc commands that name a param by its TOC index: ``[cmd, id (uint16), ...]``."""
    cmd = payload[0]
    need(payload, 3)
    (i,) = struct.unpack_from("<H", payload, 1)
    pdef = PARAMS[i] if i < len(PARAMS) else None
    head = payload[:3]

    def answer(body: bytes) -> list[bytes]:
        return [packet(PORT_PARAM, MISC_CH, head + body)]

    # v1 answers [..type], v2 [..status, type]
    if cmd in (MISC_GET_EXTENDED_TYPE, MISC_GET_EXTENDED_TYPE_V2):
        if pdef is None:
            return answer(bytes((PARAM_NOT_FOUND if cmd == MISC_GET_EXTENDED_TYPE else ENOENT,)))
        ext = EXTENDED_PERSISTENT if pdef.persistent else 0
        return answer(bytes((ext,)) if cmd == MISC_GET_EXTENDED_TYPE else bytes((0, ext)))
    if cmd == MISC_PERSISTENT_STORE:
        ok = pdef is not None and v.persist_param(pdef.full)
        return answer(bytes((0 if ok else ENOENT,)))
    if cmd == MISC_PERSISTENT_CLEAR:
        ok = pdef is not None and v.clear_persistent(pdef.full)
        return answer(bytes((0 if ok else ENOENT,)))
    if cmd == MISC_PERSISTENT_GET_STATE:
        if pdef is None or not pdef.persistent:
            return answer(bytes((PARAM_NOT_FOUND,)))
        if pdef.full in v.persistent_store:
            stored = struct.pack(pdef.fmt, v.persistent_store[pdef.full])
            return answer(b"\x01" + _default(pdef) + stored)
        return answer(b"\x00" + _default(pdef))
    # v1 answers [..value], v2 [..status, value]
    if cmd in (MISC_GET_DEFAULT_VALUE, MISC_GET_DEFAULT_VALUE_V2):
        if pdef is None:
            return answer(bytes((PARAM_NOT_FOUND if cmd == MISC_GET_DEFAULT_VALUE else ENOENT,)))
        default = _default(pdef)
        return answer(default if cmd == MISC_GET_DEFAULT_VALUE else b"\x00" + default)
    raise BadPacketError("param misc command")


def _default(pdef: ParamVar) -> bytes:
    """A param's default value, packed in its C type."""
    return struct.pack(pdef.fmt, fit_to_format(pdef.fmt, pdef.default))
