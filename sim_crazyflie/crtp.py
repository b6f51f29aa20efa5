"""CRTP for one simulated Crazyflie: decode what cflib sends, answer as the firmware does.

One datagram is one CRTP packet: a header byte (port in bits 7..4, channel in bits 1..0;
cflib sets bits 3..2, which the answers here set too) and up to 30 payload bytes
(``cflib/crtp/udpdriver.py``). `CrtpEndpoint.handle` takes a datagram and returns the
answers; `CrtpEndpoint.poll` returns the log data due now. Nothing here raises on bad
input: a datagram that cannot be decoded is counted in ``bad_packets`` and dropped.

Ports and channels (crazyflie-firmware ``crtp.h``; cflib ``crtpstack.py``):

======  =====================  ===============================================================
port    name                   handled here
======  =====================  ===============================================================
0x0     console                (nothing is sent to it)
0x2     param                  ch0 TOC v2 (info 3, item 2), ch1 read, ch2 write, ch3 misc
0x3     commander (legacy)     ch0 roll/pitch/yawrate/thrust ``<fffH``
0x4     memory                 ch0 number of memories: none
0x5     log                    ch0 TOC v2, ch1 control (create/append v2, start v1/v2, stop,
                               delete, reset), ch2 data ``[id, ts 24-bit ms, values...]``
0x6     localization           ch0 extpos ``<fff``, ch1 generic (3 e-stop, 4 e-stop watchdog,
                               8 extpose, 9 extpose packed), ch2 extpos packed
0x7     generic commander      ch0 setpoints (types 0..11), ch1 meta (0 notify setpoint stop)
0x8     high-level commander   ch0 commands; answer ``[cmd, b1, b2, ret]``
0x9     supervisor             ch0 info (0x0C bitfield), ch1 commands (1 arm, 2 recover,
                               3 e-stop, 4 e-stop watchdog); answers carry ``cmd | 0x80``
0xD     platform               ch0 commands (1 arm, 2 recover: deprecated), ch1 version
                               (0 protocol -> 12)
0xF     link                   ch0 echo, ch1 source "Bitcraze Crazyflie", ch3 null packet
======  =====================  ===============================================================
"""

from __future__ import annotations

import math
import struct
from typing import Any

from sim_crazyflie.tables import (
    EXTENDED_PERSISTENT,
    LOG_FORMAT,
    LOG_MAX_BLOCKS,
    LOG_MAX_LEN,
    LOG_MAX_OPS,
    LOG_SIZE,
    LOG_TOC_CRC,
    LOGS,
    PARAM_BY_NAME,
    PARAM_TOC_CRC,
    PARAMS,
    LogVar,
    fit_to_format,
    toc_item_payload,
)
from sim_crazyflie.vehicle import Setpoint, Vehicle, decompress_quaternion, yaw_from_quat

CRTP_PROTOCOL_VERSION = 12  # crazyflie-firmware crtp.h
FIRMWARE_VERSION = "sim_crazyflie"
DEVICE_TYPE = "Crazyflie 2.1 (sim)"
MAX_PAYLOAD = 30

PORT_CONSOLE, PORT_PARAM, PORT_COMMANDER, PORT_MEM, PORT_LOG = 0x0, 0x2, 0x3, 0x4, 0x5
PORT_LOCALIZATION, PORT_GENERIC, PORT_HL, PORT_SUPERVISOR = 0x6, 0x7, 0x8, 0x9
PORT_PLATFORM, PORT_LINK = 0xD, 0xF

ENOENT, E2BIG, ENOEXEC, ENOMEM, EEXIST, EINVAL, EACCES = 2, 7, 8, 12, 17, 22, 13
PARAM_NOT_FOUND = 2

TOC_CMD_ITEM_V2, TOC_CMD_INFO_V2 = 2, 3


def packet(port: int, channel: int, payload: bytes = b"") -> bytes:
    """One datagram: header (port, channel, link bits 3..2 set) + payload (<= 30 bytes)."""
    return bytes(((port & 0x0F) << 4 | 0x0C | (channel & 0x03),)) + payload[:MAX_PAYLOAD]


class BadPacketError(ValueError):
    """A datagram that the firmware would not accept (wrong size, unknown command...)."""


def _need(payload: bytes, n: int) -> None:
    if len(payload) < n:
        raise BadPacketError(f"need {n} bytes, got {len(payload)}")


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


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
        return sum(LOG_SIZE[f] for _, f in self.ops)


class CrtpEndpoint:
    """The firmware's CRTP services for one `Vehicle`.

    ``link_timeout_s`` is the radio link's activity timeout (``RADIO_ACTIVITY_TIMEOUT_MS``,
    1000 ms): without any packet for that long the link counts as lost and, as ``log.c``
    does, all log blocks are reset. cflib pings (link echo) every 0.1 s while connected.
    """

    def __init__(self, vehicle: Vehicle, link_timeout_s: float = 1.0) -> None:
        self.v = vehicle
        self.link_timeout_s = link_timeout_s
        self.blocks: dict[int, LogBlock] = {}
        self.client: Any = None
        self.connected = False
        self.last_rx_t = 0.0
        self.connections = 0
        self._boots = vehicle.boots
        self._ports = {
            PORT_LINK: self._link,
            PORT_PLATFORM: self._platform,
            PORT_PARAM: self._param,
            PORT_LOG: self._log,
            PORT_MEM: self._mem,
            PORT_COMMANDER: self._commander,
            PORT_GENERIC: self._generic,
            PORT_HL: self._hlc,
            PORT_LOCALIZATION: self._localization,
            PORT_SUPERVISOR: self._supervisor,
        }

    # ================================================================== entry points ====
    def handle(self, data: bytes, addr: Any) -> list[tuple[bytes, Any]]:
        """Process one datagram from ``addr``; returns the (datagram, address) answers."""
        v = self.v
        v.counters["rx_packets"] += 1
        if not 1 <= len(data) <= 1 + MAX_PAYLOAD:
            v.counters["bad_packets"] += 1
            return []
        header = data[0]
        port, channel = header >> 4, header & 0x03
        payload = bytes(data[1:])
        if header == 0xFF:  # null packet (port 15, channel 3): the scan probe
            if len(payload) >= 2 and payload[0] == 0xFE:
                self._nrf_command(payload[1])
            v.counters["tx_packets"] += 1
            return [(b"\xff", addr)]
        if not v.powered:  # the nRF51 answers null packets only, the STM32 is off
            return []
        self.client = addr
        self.last_rx_t = v.t
        handler = self._ports.get(port)
        if handler is None:
            v.counters["bad_packets"] += 1
            return []
        try:
            out = handler(channel, payload, addr)
        except (
            BadPacketError,
            struct.error,
            IndexError,
            KeyError,
            ValueError,
            OverflowError,
            UnicodeDecodeError,
        ):
            v.counters["bad_packets"] += 1
            return []
        v.counters["tx_packets"] += len(out)
        return [(d, addr) for d in out]

    def _nrf_command(self, cmd: int) -> None:
        """The radio MCU's power commands (cflib ``PowerSwitch``): 0x01 all off and 0x02
        STM32 off power the firmware down; 0x03 STM32 on and 0xF0 reset (to firmware, or to
        the bootloader, which the simulator treats alike) boot it again."""
        v = self.v
        if cmd in (0x01, 0x02):
            v.power_off()
        elif cmd in (0x03, 0xF0):
            v.reboot(pick_up=False)

    def poll(self) -> list[tuple[bytes, Any]]:
        """Log data packets due at the vehicle's current time (call after each step)."""
        v = self.v
        if v.boots != self._boots:  # the vehicle rebooted: its log blocks are gone
            self._boots = v.boots
            self.blocks.clear()
            self.connected = False
            self.last_rx_t = v.t
        if self.connected and v.t - self.last_rx_t > self.link_timeout_s:
            self.connected = False
            n = len(self.blocks)
            self.blocks.clear()
            v.emit("disconnected", log_blocks_reset=n)
        out: list[tuple[bytes, Any]] = []
        if not self.blocks:
            return out
        t = v.t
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
            out.append((packet(PORT_LOG, 2, bytes(body)), blk.owner))
        v.counters["log_packets"] += len(out)
        v.counters["tx_packets"] += len(out)
        return out

    def _encode(self, var: LogVar, fetch: int) -> bytes:
        value = var.get(self.v)
        fmt = LOG_FORMAT[fetch]
        if fetch in (7, 8):
            return struct.pack(fmt, fit_to_format(fmt, float(value)))
        if isinstance(value, float):
            value = int(value) if math.isfinite(value) else 0  # C float -> int truncation
        return struct.pack(fmt, fit_to_format(fmt, value))

    # ========================================================================== link ====
    def _link(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        if ch == 0:  # echo (cflib's latency ping)
            return [packet(PORT_LINK, 0, payload)]
        if ch == 1:  # source: the magic string cflib checks before asking the version
            self.connections += 1
            self.connected = True
            self.v.emit("connected", client=f"{addr[0]}:{addr[1]}" if addr else "")
            return [packet(PORT_LINK, 1, b"Bitcraze Crazyflie".ljust(MAX_PAYLOAD, b"\0"))]
        if ch == 2:  # sink
            return []
        raise BadPacketError("link channel")

    # ====================================================================== platform ====
    def _platform(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        v = self.v
        if ch == 0:
            _need(payload, 1)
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
        if ch == 1:
            _need(payload, 1)
            cmd = payload[0]
            if cmd == 0:
                return [packet(PORT_PLATFORM, 1, struct.pack("<Bi", 0, CRTP_PROTOCOL_VERSION))]
            if cmd == 1:
                return [packet(PORT_PLATFORM, 1, b"\x01" + FIRMWARE_VERSION.encode()[:29])]
            if cmd == 2:
                return [packet(PORT_PLATFORM, 1, b"\x02" + DEVICE_TYPE.encode()[:29])]
            raise BadPacketError("version command")
        if ch == 2:  # app channel: no app in the simulator
            return []
        raise BadPacketError("platform channel")

    # ========================================================================= param ====
    def _param(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        v = self.v
        if ch == 0:
            _need(payload, 1)
            cmd = payload[0]
            if cmd == TOC_CMD_INFO_V2:
                return [packet(PORT_PARAM, 0, struct.pack("<BHI", cmd, len(PARAMS), PARAM_TOC_CRC))]
            if cmd == TOC_CMD_ITEM_V2:
                _need(payload, 3)
                (i,) = struct.unpack_from("<H", payload, 1)
                if i >= len(PARAMS):
                    return [packet(PORT_PARAM, 0, bytes((cmd,)))]
                p = PARAMS[i]
                body = struct.pack("<BHB", cmd, i, p.toc_byte) + toc_item_payload(p.group, p.name)
                return [packet(PORT_PARAM, 0, body)]
            raise BadPacketError("param TOC command")
        if ch == 1:  # read
            _need(payload, 2)
            (i,) = struct.unpack_from("<H", payload, 0)
            if i >= len(PARAMS):
                return [packet(PORT_PARAM, 1, struct.pack("<HB", i, ENOENT))]
            p = PARAMS[i]
            val = struct.pack(p.fmt, v.params[p.full])
            return [packet(PORT_PARAM, 1, struct.pack("<HB", i, 0) + val)]
        if ch == 2:  # write: answered by echoing the packet, as paramWriteProcess does
            _need(payload, 2)
            (i,) = struct.unpack_from("<H", payload, 0)
            if i >= len(PARAMS):
                return [packet(PORT_PARAM, 2, struct.pack("<HB", i, PARAM_NOT_FOUND))]
            p = PARAMS[i]
            size = struct.calcsize(p.fmt)
            _need(payload, 2 + size)
            if p.readonly:
                return []
            (value,) = struct.unpack_from(p.fmt, payload, 2)
            v.set_param(p.full, value, source="crtp")
            return [packet(PORT_PARAM, 2, payload[: 2 + size])]
        if ch == 3:
            return self._param_misc(payload)
        raise BadPacketError("param channel")

    def _param_misc(self, payload: bytes) -> list[bytes]:
        v = self.v
        _need(payload, 1)
        cmd = payload[0]
        if cmd == 0:  # set by name: [0, group\0, name\0, type, value]
            parts = payload[1:].split(b"\0", 2)
            if len(parts) < 3:
                raise BadPacketError("set by name")
            group, name = parts[0].decode(), parts[1].decode()
            rest = parts[2]
            _need(rest, 1)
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
                _need(rest, 1 + size)
                (value,) = struct.unpack_from(pdef.fmt, rest, 1)
                v.set_param(full, value, source="crtp-by-name")
                err = 0
            return [packet(PORT_PARAM, 3, head + bytes((err,)))]
        _need(payload, 3)
        (i,) = struct.unpack_from("<H", payload, 1)
        pdef = PARAMS[i] if i < len(PARAMS) else None
        head = payload[:3]
        if cmd in (2, 7):  # extended type (v1: [2,id,type]; v2: [7,id,status,type])
            if pdef is None:
                return [
                    packet(PORT_PARAM, 3, head + bytes((PARAM_NOT_FOUND if cmd == 2 else ENOENT,)))
                ]
            ext = EXTENDED_PERSISTENT if pdef.persistent else 0
            body = head + (bytes((ext,)) if cmd == 2 else bytes((0, ext)))
            return [packet(PORT_PARAM, 3, body)]
        if cmd == 3:  # persistent store
            ok = pdef is not None and v.persist_param(pdef.full)
            return [packet(PORT_PARAM, 3, head + bytes((0 if ok else ENOENT,)))]
        if cmd == 5:  # persistent clear
            ok = pdef is not None and v.clear_persistent(pdef.full)
            return [packet(PORT_PARAM, 3, head + bytes((0 if ok else ENOENT,)))]
        if cmd == 4:  # persistent get state
            if pdef is None or not pdef.persistent:
                return [packet(PORT_PARAM, 3, head + bytes((PARAM_NOT_FOUND,)))]
            default = struct.pack(pdef.fmt, fit_to_format(pdef.fmt, pdef.default))
            if pdef.full in v.persistent_store:
                stored = struct.pack(pdef.fmt, v.persistent_store[pdef.full])
                return [packet(PORT_PARAM, 3, head + b"\x01" + default + stored)]
            return [packet(PORT_PARAM, 3, head + b"\x00" + default)]
        if cmd in (6, 8):  # default value (v1: [6,id,value]; v2: [8,id,status,value])
            if pdef is None:
                return [
                    packet(PORT_PARAM, 3, head + bytes((PARAM_NOT_FOUND if cmd == 6 else ENOENT,)))
                ]
            default = struct.pack(pdef.fmt, fit_to_format(pdef.fmt, pdef.default))
            return [packet(PORT_PARAM, 3, head + (default if cmd == 6 else b"\x00" + default))]
        raise BadPacketError("param misc command")

    # =========================================================================== log ====
    def _log(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        if ch == 0:
            _need(payload, 1)
            cmd = payload[0]
            if cmd == TOC_CMD_INFO_V2:
                body = struct.pack(
                    "<BHIBB", cmd, len(LOGS), LOG_TOC_CRC, LOG_MAX_BLOCKS, LOG_MAX_OPS
                )
                return [packet(PORT_LOG, 0, body)]
            if cmd == TOC_CMD_ITEM_V2:
                _need(payload, 3)
                (i,) = struct.unpack_from("<H", payload, 1)
                if i >= len(LOGS):
                    return [packet(PORT_LOG, 0, bytes((cmd,)))]
                var = LOGS[i]
                body = struct.pack("<BHB", cmd, i, var.ltype) + toc_item_payload(
                    var.group, var.name
                )
                return [packet(PORT_LOG, 0, body)]
            raise BadPacketError("log TOC command")
        if ch == 1:
            _need(payload, 1)
            cmd = payload[0]
            bid = payload[1] if len(payload) > 1 else 0
            if cmd == 6:  # create block v2
                _need(payload, 2)
                ret = self._create_block(bid, payload[2:], addr)
            elif cmd == 7:  # append v2
                _need(payload, 2)
                ret = self._append_block(bid, payload[2:])
            elif cmd == 2:  # delete
                _need(payload, 2)
                ret = 0 if self.blocks.pop(bid, None) is not None else ENOENT
            elif cmd == 3:  # start (v1: period in 10 ms units)
                _need(payload, 3)
                ret = self._start_block(bid, payload[2] * 10)
            elif cmd == 8:  # start v2 (period in ms, uint16)
                _need(payload, 4)
                ret = self._start_block(bid, struct.unpack_from("<H", payload, 2)[0])
            elif cmd == 4:  # stop
                _need(payload, 2)
                blk = self.blocks.get(bid)
                if blk is None:
                    ret = ENOENT
                else:
                    blk.running = False
                    ret = 0
            elif cmd == 5:  # reset
                self.blocks.clear()
                ret = 0
            else:  # v1 create/append (0, 1) are gone from the firmware
                ret = ENOEXEC
            return [packet(PORT_LOG, 1, bytes((cmd, bid, ret)))]
        raise BadPacketError("log channel")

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

    # ======================================================================== memory ====
    def _mem(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        if ch == 0:
            _need(payload, 1)
            if payload[0] == 1:  # number of memories: the simulator has none
                return [packet(PORT_MEM, 0, b"\x01\x00")]
        raise BadPacketError("memory request")

    # ===================================================================== commanders ====
    def _commander(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        if ch != 0:
            raise BadPacketError("legacy commander channel")
        _need(payload, 14)
        roll, pitch, yawrate, thrust = struct.unpack_from("<fffH", payload, 0)
        if not _finite(roll, pitch, yawrate):
            raise BadPacketError("non-finite setpoint")
        self.v.receive_rpyt(roll, pitch, yawrate, thrust)
        return []

    def _generic(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        v = self.v
        if ch == 1:  # meta commands
            _need(payload, 1)
            if payload[0] == 0:
                if len(payload) != 5:
                    raise BadPacketError("notify setpoint stop size")
                v.notify_setpoint_stop(struct.unpack_from("<I", payload, 1)[0])
                return []
            raise BadPacketError("meta command")
        if ch != 0:
            raise BadPacketError("generic commander channel")
        _need(payload, 1)
        kind, data = payload[0], payload[1:]
        v.receive_setpoint(self._decode_generic(kind, data))
        return []

    @staticmethod
    def _floats(data: bytes, fmt: str) -> tuple:
        if len(data) != struct.calcsize(fmt):
            raise BadPacketError(f"setpoint size {len(data)}")
        vals = struct.unpack(fmt, data)
        if not _finite(*[x for x in vals if isinstance(x, float)]):
            raise BadPacketError("non-finite setpoint")
        return vals

    def _decode_generic(self, kind: int, data: bytes) -> Setpoint:
        """The generic commander's decoders (crtp_commander_generic.c), type by type."""
        f4 = "<ffff"
        if kind == 0:
            return Setpoint("stop")
        if kind == 1:
            vx, vy, vz, yr = self._floats(data, f4)
            return Setpoint.velocity_world(vx, vy, vz, -yr, kind="velocity_world_legacy")
        if kind == 2:
            r, p, yr, z = self._floats(data, f4)
            return Setpoint.zdistance(r, p, -yr, z, kind="zdistance_legacy")
        if kind == 3:
            if len(data) < 9:
                raise BadPacketError("cppm size")
            n_aux = data[0] & 0x0F
            if n_aux > 10 or len(data) != 9 + 2 * n_aux:
                raise BadPacketError("cppm size")
            ch = struct.unpack_from(f"<{4 + n_aux}H", data, 1)
            level = not (n_aux >= 1 and ch[4] < 1500)
            roll = -(ch[0] - 1500) / 500.0 * 50.0
            pitch = -(ch[1] - 1500) / 500.0 * 50.0
            yaw_rate = -(ch[2] - 1500) / 500.0 * 400.0
            thrust = max(0.0, (ch[3] - 1000) / 1000.0 * 65535.0)
            return Setpoint.attitude_thrust(roll, pitch, yaw_rate, thrust, "cppm", rate=not level)
        if kind == 4:
            r, p, yr, vz = self._floats(data, f4)
            return Setpoint.alt_hold(r, p, yr, vz)
        if kind == 5:
            vx, vy, yr, z = self._floats(data, f4)
            return Setpoint.hover(vx, vy, -yr, z, kind="hover_legacy")
        if kind == 6:
            vals = self._floats(data, "<hhhhhhhhhIhhh")
            pos = [c / 1000.0 for c in vals[0:3]]
            vel = [c / 1000.0 for c in vals[3:6]]
            acc = [c / 1000.0 for c in vals[6:9]]
            q = decompress_quaternion(vals[9])
            yaw_rate = math.degrees(vals[12] / 1000.0)
            return Setpoint.full_state(pos, vel, acc, yaw_from_quat(*q), yaw_rate)
        if kind == 7:
            x, y, z, yaw = self._floats(data, f4)
            return Setpoint.position(x, y, z, yaw)
        if kind == 8:
            vx, vy, vz, yr = self._floats(data, f4)
            return Setpoint.velocity_world(vx, vy, vz, yr)
        if kind == 9:
            r, p, yr, z = self._floats(data, f4)
            return Setpoint.zdistance(r, p, yr, z)
        if kind == 10:
            vx, vy, yr, z = self._floats(data, f4)
            return Setpoint.hover(vx, vy, yr, z)
        if kind == 11:
            r, p, yr, thrust, rate = self._floats(data, "<fffHB")
            return Setpoint.attitude_thrust(r, p, yr, thrust, "manual", rate=bool(rate))
        raise BadPacketError(f"setpoint type {kind}")

    def _hlc(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        v = self.v
        if ch != 0:
            raise BadPacketError("high-level commander channel")
        _need(payload, 2)
        cmd, data = payload[0], payload[1:]

        def unpack(fmt: str) -> tuple:
            if len(data) < struct.calcsize(fmt):
                raise BadPacketError("high-level command size")
            vals = struct.unpack_from(fmt, data, 0)
            if not _finite(*[x for x in vals if isinstance(x, float)]):
                raise BadPacketError("non-finite high-level command")
            return vals

        if cmd == 0:
            (g,) = unpack("<B")
            ret = v.hlc_command("set_group_mask", group_mask=g)
        elif cmd in (1, 2):  # deprecated takeoff/land: keep the current yaw
            g, h, d = unpack("<Bff")
            ret = v.hlc_command(
                "takeoff" if cmd == 1 else "land",
                height=h,
                yaw=0.0,
                use_current_yaw=True,
                duration=d,
                group_mask=g,
            )
        elif cmd in (7, 8):
            g, h, yaw, cur, d = unpack("<Bff?f")
            ret = v.hlc_command(
                "takeoff" if cmd == 7 else "land",
                height=h,
                yaw=yaw,
                use_current_yaw=bool(cur),
                duration=d,
                group_mask=g,
            )
        elif cmd in (9, 10):  # with velocity: duration from the distance to go
            g, h, rel, yaw, cur, vel = unpack("<Bf?f?f")
            z = v.hlc.pos[2]
            if rel:
                h = z + h if cmd == 9 else z - h
            default = v.params["hlCommander.vtoff" if cmd == 9 else "hlCommander.vland"]
            speed = vel if vel > 0 else default
            d = abs(h - z) / max(speed, 1e-3)
            ret = v.hlc_command(
                "takeoff" if cmd == 9 else "land",
                height=h,
                yaw=yaw,
                use_current_yaw=bool(cur),
                duration=d,
                group_mask=g,
            )
        elif cmd == 3:
            (g,) = unpack("<B")
            ret = v.hlc_command("stop", group_mask=g)
        elif cmd == 4:
            g, rel, x, y, z, yaw, d = unpack("<BBfffff")
            ret = v.hlc_command(
                "go_to",
                x=x,
                y=y,
                z=z,
                yaw=yaw,
                duration=d,
                relative=bool(rel),
                linear=False,
                group_mask=g,
            )
        elif cmd == 12:
            g, rel, lin, x, y, z, yaw, d = unpack("<BBBfffff")
            ret = v.hlc_command(
                "go_to",
                x=x,
                y=y,
                z=z,
                yaw=yaw,
                duration=d,
                relative=bool(rel),
                linear=bool(lin),
                group_mask=g,
            )
        elif cmd in (5, 13):
            ret = v.hlc_command("start_trajectory")
        elif cmd == 6:
            ret = v.hlc_command("define_trajectory")
        elif cmd == 11:
            ret = v.hlc_command("spiral")  # not simulated: answered ENOEXEC
        else:
            raise BadPacketError("high-level command")
        b1 = payload[1] if len(payload) > 1 else 0
        b2 = payload[2] if len(payload) > 2 else 0
        return [packet(PORT_HL, 0, bytes((cmd, b1, b2, ret & 0xFF)))]

    # ================================================================== localization ====
    def _localization(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        v = self.v
        if ch == 0:
            _need(payload, 12)
            x, y, z = self._floats(payload[:12], "<fff")
            v.extpos(x, y, z)
            return []
        if ch == 2:  # packed extpos: items of (id, x, y, z mm)
            if len(payload) < 7:
                raise BadPacketError("packed extpos size")
            for k in range(len(payload) // 7):
                rid, x, y, z = struct.unpack_from("<Bhhh", payload, 7 * k)
                if rid == v.radio_id:
                    v.extpos(x / 1000.0, y / 1000.0, z / 1000.0, kind="extpos_packed")
            return []
        if ch != 1:
            raise BadPacketError("localization channel")
        _need(payload, 1)
        kind = payload[0]
        if kind == 3:
            v.emergency_stop("localization")
            return []
        if kind == 4:
            v.estop_watchdog()
            return []
        if kind == 8:
            vals = self._floats(payload[1:29], "<fffffff")
            v.extpose(*vals)
            return []
        if kind == 9:
            items = payload[1:]
            if len(items) < 11:
                raise BadPacketError("packed extpose size")
            for k in range(len(items) // 11):
                rid, x, y, z, q = struct.unpack_from("<BhhhI", items, 11 * k)
                if rid == v.radio_id:
                    v.extpose(x / 1000.0, y / 1000.0, z / 1000.0, *decompress_quaternion(q))
            return []
        if kind == 2:  # LPP short packet: no loco deck, answered "not sent"
            _need(payload, 2)
            return [packet(PORT_LOCALIZATION, 1, bytes((2, payload[1], 0)))]
        if kind == 11:  # lighthouse persist: no lighthouse deck
            return [packet(PORT_LOCALIZATION, 1, bytes((11, 0)))]
        raise BadPacketError("localization type")

    # ==================================================================== supervisor ====
    def _supervisor(self, ch: int, payload: bytes, addr: Any) -> list[bytes]:
        v = self.v
        _need(payload, 1)
        cmd = payload[0]
        if ch == 0:
            bits = v.info_bitfield
            if cmd == 0x0C:
                return [packet(PORT_SUPERVISOR, 0, struct.pack("<BH", 0x80 | cmd, bits))]
            if 1 <= cmd <= 11:
                return [packet(PORT_SUPERVISOR, 0, bytes((0x80 | cmd, (bits >> (cmd - 1)) & 1)))]
            raise BadPacketError("supervisor info command")
        if ch != 1:
            raise BadPacketError("supervisor channel")
        if cmd == 3:
            v.emergency_stop("supervisor")
            return []
        if cmd == 4:
            v.estop_watchdog()
            return []
        if cmd == 1:
            _need(payload, 2)
            ok, armed = v.request_arming(bool(payload[1]))
            return [packet(PORT_SUPERVISOR, 1, bytes((0x81, int(ok), int(armed))))]
        if cmd == 2:
            ok, rec = v.request_crash_recovery()
            return [packet(PORT_SUPERVISOR, 1, bytes((0x82, int(ok), int(rec))))]
        raise BadPacketError("supervisor command")
