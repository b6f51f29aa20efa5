"""CRTP for one simulated Crazyflie: take what cflib sends, hand it to the port's service.

`CrtpEndpoint.handle` takes a datagram (`sim_crazyflie.crtp_packet`) and returns the answers;
`CrtpEndpoint.poll` returns the log data due now. Nothing here raises on bad input: a datagram
that cannot be decoded is counted in ``bad_packets`` and dropped. The endpoint is the
firmware's ``crtp.c`` (a callback per port) plus the radio link's bookkeeping: who the client
is, whether it is connected, and the link timeout.

Ports and channels (crazyflie-firmware ``crtp.h``; cflib ``crtpstack.py``), each served by a
module named after the firmware's:

======  =====================  ================================================================
port    name                   handled here
======  =====================  ================================================================
0x0     console                (nothing is sent to it)
0x2     param                  `param_logic`: ch0 TOC v2 (info 3, item 2), ch1 read, ch2 write,
                               ch3 misc
0x3     commander (legacy)     `crtp_commander`: ch0 roll/pitch/yawrate/thrust ``<fffH``
0x4     memory                 `crtp_mem`: ch0 number of memories: none
0x5     log                    `log`: ch0 TOC v2, ch1 control (create/append v2, start v1/v2,
                               stop, delete, reset), ch2 data ``[id, ts 24-bit ms, values...]``
0x6     localization           `crtp_localization_service`: ch0 extpos ``<fff``, ch1 generic
                               (3 e-stop, 4 e-stop watchdog, 8 extpose, 9 extpose packed),
                               ch2 extpos packed
0x7     generic commander      `crtp_commander` (decoders in `crtp_commander_generic`): ch0
                               setpoints (types 0..11), ch1 meta (0 notify setpoint stop)
0x8     high-level commander   `crtp_commander_high_level`: ch0 commands; answer
                               ``[cmd, b1, b2, ret]``
0x9     supervisor             `crtp_supervisor`: ch0 info (0x0C bitfield), ch1 commands (1 arm,
                               2 recover, 3 e-stop, 4 e-stop watchdog); answers ``cmd | 0x80``
0xD     platform               `platformservice`: ch0 commands (1 arm, 2 recover: deprecated),
                               ch1 version (0 protocol -> 12)
0xF     link                   `crtpservice`: ch0 echo, ch1 source "Bitcraze Crazyflie",
                               ch3 null packet
======  =====================  ================================================================
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from functools import partial
from typing import Any

from sim_crazyflie import (
    crtp_commander,
    crtp_commander_high_level,
    crtp_localization_service,
    crtp_mem,
    crtp_supervisor,
    crtpservice,
    param_logic,
    platformservice,
)
from sim_crazyflie.crtp_packet import (
    MAX_PAYLOAD,
    PORT_COMMANDER,
    PORT_GENERIC,
    PORT_HL,
    PORT_LINK,
    PORT_LOCALIZATION,
    PORT_LOG,
    PORT_MEM,
    PORT_PARAM,
    PORT_PLATFORM,
    PORT_SUPERVISOR,
    BadPacketError,
)
from sim_crazyflie.log import LogService
from sim_crazyflie.vehicle import Vehicle

# What a service may raise on a malformed packet: counted as a bad packet, never answered.
_REFUSALS = (
    BadPacketError,
    struct.error,
    IndexError,
    KeyError,
    ValueError,
    OverflowError,
    UnicodeDecodeError,
)

# The radio MCU's power commands in a null packet [0xFE, cmd] (cflib PowerSwitch).
NRF_ALL_OFF, NRF_STM32_OFF, NRF_STM32_ON, NRF_RESET = 0x01, 0x02, 0x03, 0xF0


class CrtpEndpoint:
    """The firmware's CRTP services for one `Vehicle`.

    ``link_timeout_s`` is the radio link's activity timeout (``RADIO_ACTIVITY_TIMEOUT_MS``,
    1000 ms): without any packet for that long the link counts as lost and, as ``log.c``
    does, all log blocks are reset. cflib pings (link echo) every 0.1 s while connected.
    """

    def __init__(self, vehicle: Vehicle, link_timeout_s: float = 1.0) -> None:
        self.v = vehicle
        self.link_timeout_s = link_timeout_s
        self.log = LogService(vehicle)
        self.client: Any = None
        self.connected = False
        self.last_rx_t = 0.0
        self.connections = 0
        self._boots = vehicle.boots
        self._ports: dict[int, Callable[[int, bytes], list[bytes]]] = {
            PORT_LINK: self._link,
            PORT_PLATFORM: partial(platformservice.handle, vehicle),
            PORT_PARAM: partial(param_logic.handle, vehicle),
            PORT_LOG: self._log,
            PORT_MEM: crtp_mem.handle,
            PORT_COMMANDER: partial(crtp_commander.handle_rpyt, vehicle),
            PORT_GENERIC: partial(crtp_commander.handle_generic, vehicle),
            PORT_HL: self._high_level,
            PORT_LOCALIZATION: partial(crtp_localization_service.handle, vehicle),
            PORT_SUPERVISOR: partial(crtp_supervisor.handle, vehicle),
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
            out = handler(channel, payload)
        except _REFUSALS:
            v.counters["bad_packets"] += 1
            return []
        v.counters["tx_packets"] += len(out)
        return [(d, addr) for d in out]

    def _nrf_command(self, cmd: int) -> None:
        """The radio MCU's power commands (cflib ``PowerSwitch``): 0x01 all off and 0x02
        STM32 off power the firmware down; 0x03 STM32 on and 0xF0 reset (to firmware, or to
        the bootloader, which the simulator treats alike) boot it again."""
        v = self.v
        if cmd in (NRF_ALL_OFF, NRF_STM32_OFF):
            v.power_off()
        elif cmd in (NRF_STM32_ON, NRF_RESET):
            v.reboot(pick_up=False)

    def poll(self) -> list[tuple[bytes, Any]]:
        """Log data packets due at the vehicle's current time (call after each step)."""
        v = self.v
        if v.boots != self._boots:  # the vehicle rebooted: its log blocks are gone
            self._boots = v.boots
            self.log.reset()
            self.connected = False
            self.last_rx_t = v.t
        if self.connected and v.t - self.last_rx_t > self.link_timeout_s:
            self.connected = False
            n = len(self.log.blocks)
            self.log.reset()
            v.emit("disconnected", log_blocks_reset=n)
        out = self.log.data_due()
        v.counters["log_packets"] += len(out)
        v.counters["tx_packets"] += len(out)
        return out

    # ============================================================ ports with state ====
    def _link(self, channel: int, payload: bytes) -> list[bytes]:
        out = crtpservice.handle(channel, payload)
        if channel == crtpservice.SOURCE:  # cflib asks this first: a connection opens
            self.connections += 1
            self.connected = True
            addr = self.client
            self.v.emit("connected", client=f"{addr[0]}:{addr[1]}" if addr else "")
        return out

    def _log(self, channel: int, payload: bytes) -> list[bytes]:
        return self.log.handle(channel, payload, self.client)

    def _high_level(self, channel: int, payload: bytes) -> list[bytes]:
        # The high-level commander is the firmware's: a new one at every boot.
        return crtp_commander_high_level.handle_packet(self.v.hlc, self.v.t, channel, payload)
