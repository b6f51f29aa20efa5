"""Angles and quaternions as the firmware's ``math3d.h`` and ``quatcompress.h`` define them.

Degrees where the firmware's logs and low-level setpoints speak degrees; quaternions are
``(qx, qy, qz, qw)``; rotations are ZYX (yaw, then pitch, then roll).
"""

from __future__ import annotations

import math

G = 9.81  # gravity [m/s^2] (physicalConstants.h GRAVITY_MAGNITUDE)


def wrap180(a: float) -> float:
    """Angle wrapped to [-180, 180) [deg]."""
    return (a + 180.0) % 360.0 - 180.0


def clip(v: float, lo: float, hi: float) -> float:
    """``v`` limited to [lo, hi] (constrain() in the firmware's math3d.h)."""
    return lo if v < lo else hi if v > hi else v


def quat_from_euler(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple:
    """(qx, qy, qz, qw) of a ZYX (yaw, pitch, roll) rotation given in degrees."""
    r, p, y = math.radians(roll_deg) / 2, math.radians(pitch_deg) / 2, math.radians(yaw_deg) / 2
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def yaw_from_quat(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw [deg] of a quaternion (ZYX convention)."""
    return math.degrees(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))


def decompress_quaternion(comp: int) -> tuple[float, float, float, float]:
    """Decode the firmware's 32-bit "smallest three" quaternion (quatcompress.h layout).

    Bits 31..30 give the index of the largest component (rebuilt from the unit norm); the
    other three follow from the high bits down, 10 bits each: a sign bit and a 9-bit
    magnitude scaled to 1/sqrt(2).
    """
    comp &= 0xFFFFFFFF
    largest = comp >> 30
    q = [0.0, 0.0, 0.0, 0.0]
    s = 0.0
    for i in range(3, -1, -1):
        if i == largest:
            continue
        mag = comp & 0x1FF
        neg = (comp >> 9) & 1
        comp >>= 10
        val = mag / 511.0 / math.sqrt(2.0)
        q[i] = -val if neg else val
        s += val * val
    q[largest] = math.sqrt(max(0.0, 1.0 - s))
    return q[0], q[1], q[2], q[3]
