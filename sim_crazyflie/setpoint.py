"""`Setpoint`: the firmware's ``setpoint_t`` (``src/modules/interface/stabilizer_types.h``).

A setpoint says, axis by axis, what the controller is to hold: a position (``ABS``), a
velocity or rate (``VEL``) or nothing (``DISABLE``), as ``stab_mode_t`` does. The CRTP decoders
(``crtp_commander_generic.c``, ``crtp_commander_rpyt.c``) and the high-level commander build
them; the commander (``commander.c``) keeps the one that wins; the supervisor may override it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

# Setpoint modes (stabilizer_types.h stab_mode_t)
DISABLE, ABS, VEL = 0, 1, 2


class Setpoint:
    """The firmware's ``setpoint_t``, reduced to what the controller here uses.

    Positions in m, velocities in m/s, accelerations in m/s^2, angles in deg, rates in deg/s,
    ``thrust`` raw 0..65535 (used only when z control is disabled). ``kind`` names the
    packet type it came from (for counters and the controller's choices).
    """

    __slots__ = (
        "ax",
        "ay",
        "az",
        "body",
        "ff",
        "kind",
        "mode_pitch",
        "mode_roll",
        "mode_x",
        "mode_y",
        "mode_yaw",
        "mode_z",
        "pitch",
        "roll",
        "thrust",
        "vx",
        "vy",
        "vz",
        "x",
        "y",
        "yaw",
        "yaw_rate",
        "z",
    )

    def __init__(self, kind: str = "null") -> None:
        self.kind = kind
        self.mode_x = self.mode_y = self.mode_z = DISABLE
        self.mode_roll = self.mode_pitch = self.mode_yaw = DISABLE
        self.x = self.y = self.z = 0.0
        self.vx = self.vy = self.vz = 0.0
        self.ax = self.ay = self.az = 0.0
        self.roll = self.pitch = self.yaw = self.yaw_rate = 0.0
        self.thrust = 0.0
        self.body = False
        self.ff = False

    def copy(self) -> Setpoint:
        """A field-by-field copy (the supervisor overrides a copy, never the commander's)."""
        c = Setpoint.__new__(Setpoint)
        for k in Setpoint.__slots__:
            setattr(c, k, getattr(self, k))
        return c

    @property
    def wants_thrust(self) -> bool:
        """False for a null setpoint or zero thrust: the controller then stops the motors."""
        return self.mode_z != DISABLE or self.thrust > 0.0

    # --- constructors, one per packet type (crtp_commander_generic.c decoders) -------------
    @classmethod
    def position(cls, x: float, y: float, z: float, yaw_deg: float) -> Setpoint:
        s = cls("position")
        s.mode_x = s.mode_y = s.mode_z = ABS
        s.x, s.y, s.z = x, y, z
        s.mode_yaw = ABS
        s.yaw = yaw_deg
        return s

    @classmethod
    def velocity_world(
        cls, vx: float, vy: float, vz: float, yawrate: float, kind: str = "velocity_world"
    ) -> Setpoint:
        s = cls(kind)
        s.mode_x = s.mode_y = s.mode_z = VEL
        s.vx, s.vy, s.vz = vx, vy, vz
        s.mode_yaw = VEL
        s.yaw_rate = yawrate
        return s

    @classmethod
    def hover(cls, vx: float, vy: float, yawrate: float, z: float, kind: str = "hover") -> Setpoint:
        s = cls(kind)
        s.mode_z = ABS
        s.z = z
        s.mode_yaw = VEL
        s.yaw_rate = yawrate
        s.mode_x = s.mode_y = VEL
        s.vx, s.vy = vx, vy
        s.body = True
        return s

    @classmethod
    def zdistance(
        cls, roll: float, pitch: float, yawrate: float, z: float, kind: str = "zdistance"
    ) -> Setpoint:
        s = cls(kind)
        s.mode_z = ABS
        s.z = z
        s.mode_yaw = VEL
        s.yaw_rate = yawrate
        s.mode_roll = s.mode_pitch = ABS
        s.roll, s.pitch = roll, pitch
        return s

    @classmethod
    def alt_hold(cls, roll: float, pitch: float, yawrate: float, vz: float) -> Setpoint:
        s = cls("alt_hold")
        s.mode_z = VEL
        s.vz = vz
        s.mode_yaw = VEL
        s.yaw_rate = yawrate
        s.mode_roll = s.mode_pitch = ABS
        s.roll, s.pitch = roll, pitch
        return s

    @classmethod
    def attitude_thrust(
        cls, roll: float, pitch: float, yawrate: float, thrust: float, kind: str, rate: bool = False
    ) -> Setpoint:
        s = cls(kind)
        s.mode_roll = s.mode_pitch = VEL if rate else ABS
        if not rate:
            s.roll, s.pitch = roll, pitch
        s.mode_yaw = VEL
        s.yaw_rate = yawrate
        s.thrust = float(thrust)
        return s

    @classmethod
    def full_state(
        cls,
        pos: Sequence[float],
        vel: Sequence[float],
        acc: Sequence[float],
        yaw_deg: float,
        yaw_rate: float,
    ) -> Setpoint:
        s = cls("full_state")
        s.mode_x = s.mode_y = s.mode_z = ABS
        s.x, s.y, s.z = pos
        s.vx, s.vy, s.vz = vel
        s.ax, s.ay, s.az = acc
        s.ff = True
        s.mode_yaw = ABS
        s.yaw = yaw_deg
        s.yaw_rate = yaw_rate
        return s

    @classmethod
    def tracking(
        cls, pos: Sequence[float], vel: Sequence[float], acc: Sequence[float], yaw_rad: float
    ) -> Setpoint:
        """A high-level-commander trajectory point (position, velocity, acceleration)."""
        s = cls("hlc")
        s.mode_x = s.mode_y = s.mode_z = ABS
        s.x, s.y, s.z = pos
        s.vx, s.vy, s.vz = vel
        s.ax, s.ay, s.az = acc
        s.ff = True
        s.mode_yaw = ABS
        s.yaw = math.degrees(yaw_rad)
        return s


# Every axis disabled, thrust zero: the controller stops the motors (commander.c nullSetpoint).
NULL_SETPOINT = Setpoint("null")
# The same from the idle high-level commander (its own kind, for the counters and the events).
HLC_NULL_SETPOINT = Setpoint("hlc-null")
