"""The log port (0x5): the TOC, log blocks and their data packets.

Firmware: ``src/modules/src/log.c`` (``logTOCProcess``, ``logControlProcess``:
create/append v2, start v1/v2, stop, delete, reset; ``logRunBlock``: data packets
``[id, ts 24-bit ms, values...]`` at each block's period). The v1 create and append commands
are gone from the firmware and answered ENOEXEC. The table of variables is
`sim_crazyflie.tables`.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from sim_crazyflie.crtp_packet import (
    E2BIG,
    EEXIST,
    EINVAL,
    ENOENT,
    ENOEXEC,
    ENOMEM,
    PORT_LOG,
    TOC_CMD_INFO_V2,
    TOC_CMD_ITEM_V2,
    BadPacketError,
    need,
    packet,
)
from sim_crazyflie.tables import (
    LOG_FORMAT,
    LOG_MAX_BLOCKS,
    LOG_MAX_LEN,
    LOG_MAX_OPS,
    LOG_SIZE,
    LOG_TOC_CRC,
    LOGS,
    LogVar,
    fit_to_format,
    toc_item_payload,
)
from sim_crazyflie.vehicle import Vehicle

TOC_CH, CONTROL_CH, LOG_CH = 0, 1, 2
CONTROL_DELETE_BLOCK, CONTROL_START_BLOCK, CONTROL_STOP_BLOCK, CONTROL_RESET = 2, 3, 4, 5
CONTROL_CREATE_BLOCK_V2, CONTROL_APPEND_BLOCK_V2, CONTROL_START_BLOCK_V2 = 6, 7, 8


class LogBlock:
    """A log block on the vehicle: variables (with their fetch types), period, owner."""

    def __init__(self, block_id: int, owner: Any) -> None:
        self.id = block_id
        self.ops: list[tuple[LogVar, int]] = []
        self.period_s = 0.0
        self.running = False
        self.next_due = 0.0
        self.owner = owner

    @property
    def length(self) -> int:
        """Bytes of values in one data packet."""
        return sum(LOG_SIZE[f] for _, f in self.ops)


class LogService:
    """The log blocks of one vehicle, by id; ``owner`` of a block is the client address that
    created it (its data goes there)."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.blocks: dict[int, LogBlock] = {}

    def handle(self, channel: int, payload: bytes, owner: Any) -> list[bytes]:
        """Answer one packet on the log port from client ``owner``."""
        if channel == TOC_CH:
            return self._toc(payload)
        if channel == CONTROL_CH:
            return self._control(payload, owner)
        raise BadPacketError("log channel")

    def reset(self) -> None:
        """logReset: every block gone (a reboot, a lost link, or the reset command)."""
        self.blocks.clear()

    def _toc(self, payload: bytes) -> list[bytes]:
        need(payload, 1)
        cmd = payload[0]
        if cmd == TOC_CMD_INFO_V2:
            body = struct.pack("<BHIBB", cmd, len(LOGS), LOG_TOC_CRC, LOG_MAX_BLOCKS, LOG_MAX_OPS)
            return [packet(PORT_LOG, TOC_CH, body)]
        if cmd == TOC_CMD_ITEM_V2:
            need(payload, 3)
            (i,) = struct.unpack_from("<H", payload, 1)
            if i >= len(LOGS):
                return [packet(PORT_LOG, TOC_CH, bytes((cmd,)))]
            var = LOGS[i]
            body = struct.pack("<BHB", cmd, i, var.ltype) + toc_item_payload(var.group, var.name)
            return [packet(PORT_LOG, TOC_CH, body)]
        raise BadPacketError("log TOC command")

    def _control(self, payload: bytes, owner: Any) -> list[bytes]:
        """logControlProcess: answered ``[cmd, block id, ret]``."""
        need(payload, 1)
        cmd = payload[0]
        bid = payload[1] if len(payload) > 1 else 0
        if cmd == CONTROL_CREATE_BLOCK_V2:
            need(payload, 2)
            ret = self._create_block(bid, payload[2:], owner)
        elif cmd == CONTROL_APPEND_BLOCK_V2:
            need(payload, 2)
            ret = self._append_block(bid, payload[2:])
        elif cmd == CONTROL_DELETE_BLOCK:
            need(payload, 2)
            ret = 0 if self.blocks.pop(bid, None) is not None else ENOENT
        elif cmd == CONTROL_START_BLOCK:  # v1: period in 10 ms units
            need(payload, 3)
            ret = self._start_block(bid, payload[2] * 10)
        elif cmd == CONTROL_START_BLOCK_V2:  # period in ms, uint16
            need(payload, 4)
            ret = self._start_block(bid, struct.unpack_from("<H", payload, 2)[0])
        elif cmd == CONTROL_STOP_BLOCK:
            need(payload, 2)
            blk = self.blocks.get(bid)
            if blk is None:
                ret = ENOENT
            else:
                blk.running = False
                ret = 0
        elif cmd == CONTROL_RESET:
            self.reset()
            ret = 0
        else:  # v1 create/append (0, 1) are gone from the firmware
            ret = ENOEXEC
        return [packet(PORT_LOG, CONTROL_CH, bytes((cmd, bid, ret)))]

    def _ops_in_use(self) -> int:
        return sum(len(b.ops) for b in self.blocks.values())

    def _create_block(self, bid: int, settings: bytes, owner: Any) -> int:
        if bid in self.blocks:
            return EEXIST
        if len(self.blocks) >= LOG_MAX_BLOCKS:
            return ENOMEM
        self.blocks[bid] = LogBlock(bid, owner)
        return self._append_block(bid, settings)

    def _append_block(self, bid: int, settings: bytes) -> int:
        blk = self.blocks.get(bid)
        if blk is None:
            return ENOENT
        for k in range(len(settings) // 3):
            log_type, var_id = struct.unpack_from("<BH", settings, 3 * k)
            fetch = log_type & 0x0F
            if fetch not in LOG_FORMAT:
                return EINVAL
            if blk.length + LOG_SIZE[fetch] > LOG_MAX_LEN:
                return E2BIG
            if self._ops_in_use() >= LOG_MAX_OPS:
                return ENOMEM
            if var_id >= len(LOGS):  # includes 0xFFFF (raw memory): not simulated
                return ENOENT
            blk.ops.append((LOGS[var_id], fetch))
        return 0

    def _start_block(self, bid: int, period_ms: int) -> int:
        blk = self.blocks.get(bid)
        if blk is None:
            return ENOENT
        blk.period_s = period_ms / 1000.0
        blk.running = True
        blk.next_due = self.v.t + blk.period_s if period_ms > 0 else self.v.t
        return 0

    # --- data --------------------------------------------------------------------------------
    def data_due(self) -> list[tuple[bytes, Any]]:
        """logRunBlock for every block due at the vehicle's time: (data packet, owner)."""
        out: list[tuple[bytes, Any]] = []
        if not self.blocks:
            return out
        t = self.v.t
        ts = round(t * 1000.0) & 0xFFFFFF
        for blk in self.blocks.values():
            if not blk.running or t + 1e-9 < blk.next_due:
                continue
            if blk.period_s > 0:
                blk.next_due += blk.period_s
                if blk.next_due < t:
                    blk.next_due = t + blk.period_s
            else:
                blk.running = False  # one-shot
            body = bytearray((blk.id, ts & 0xFF, (ts >> 8) & 0xFF, (ts >> 16) & 0xFF))
            for var, fetch in blk.ops:
                body += self._encode(var, fetch)
            out.append((packet(PORT_LOG, LOG_CH, bytes(body)), blk.owner))
        return out

    def _encode(self, var: LogVar, fetch: int) -> bytes:
        """One variable's value in its fetch type (a float to an integer type truncates)."""
        value = var.get(self.v)
        fmt = LOG_FORMAT[fetch]
        if fetch in (7, 8):
            return struct.pack(fmt, fit_to_format(fmt, float(value)))
        if isinstance(value, float):
            value = int(value) if math.isfinite(value) else 0  # C float -> int truncation
        return struct.pack(fmt, fit_to_format(fmt, value))
