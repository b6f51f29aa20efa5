"""Smooth 7th-order segments for takeoff, land and go-to (the firmware's ``pptraj.c``).

The high-level commander (``crtp_commander_high_level.c`` and its ``planner.c``) plans each
command as one 7th-order polynomial per axis (x, y, z, yaw) with zero jerk at both ends
(``piecewise_plan_7th_order_no_jerk`` in ``pptraj.c``). This module solves the same
boundary-value problem with its own code: given the start position, velocity and
acceleration and the goal position, velocity and acceleration (jerk zero at both ends) over a
duration T, the eight coefficients follow from a 4x4 linear system. Units: metres, seconds,
radians (yaw). The planner's states live with the commander that runs them
(`sim_crazyflie.crtp_commander_high_level`).
"""

from __future__ import annotations

import math

import numpy as np


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi) [rad]."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Segment:
    """One planned segment: per-axis polynomial coefficients over [t0, t0 + duration].

    ``coef`` has shape (4, 8): rows x, y, z, yaw; column i multiplies ``tau**i`` with
    ``tau = t - t0`` in seconds. Outside the interval the segment holds its end points.
    """

    __slots__ = ("coef", "duration", "t0")

    def __init__(self, coef: np.ndarray, t0: float, duration: float) -> None:
        self.coef = [list(map(float, row)) for row in coef]
        self.t0 = float(t0)
        self.duration = float(duration)

    def evaluate(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Position, velocity and acceleration of (x, y, z, yaw) at time t [s]."""
        tau = min(max(t - self.t0, 0.0), self.duration)
        pos, vel, acc = [], [], []
        for c in self.coef:
            # Horner's scheme for p, p', p''.
            p = c[7]
            for i in range(6, -1, -1):
                p = p * tau + c[i]
            v = 7.0 * c[7]
            for i in range(6, 0, -1):
                v = v * tau + i * c[i]
            a = 42.0 * c[7]
            for i in range(6, 1, -1):
                a = a * tau + i * (i - 1) * c[i]
            pos.append(p)
            vel.append(v)
            acc.append(a)
        return pos, vel, acc

    def is_finished(self, t: float) -> bool:
        """True once t [s] is past the segment's end."""
        return t >= self.t0 + self.duration


def plan_segment(
    p0: list[float],
    v0: list[float],
    a0: list[float],
    p1: list[float],
    v1: list[float],
    a1: list[float],
    duration: float,
    t0: float,
) -> Segment:
    """Solve the 7th-order, zero-end-jerk segment for 4 axes (x, y, z, yaw).

    Each argument is a 4-list (m, m/s, m/s^2; rad for yaw). A non-positive duration is
    replaced by 1 ms, so the segment jumps (the firmware plans whatever it is given).
    """
    T = max(float(duration), 1e-3)
    p0, v0, a0 = np.asarray(p0, float), np.asarray(v0, float), np.asarray(a0, float)
    p1, v1, a1 = np.asarray(p1, float), np.asarray(v1, float), np.asarray(a1, float)
    coef = np.zeros((4, 8))
    coef[:, 0] = p0
    coef[:, 1] = v0
    coef[:, 2] = a0 / 2.0
    # c3 = jerk0 / 6 = 0. Unknowns c4..c7 from p, p', p'', p''' at T.
    known_p = p0 + v0 * T + a0 / 2.0 * T**2
    known_v = v0 + a0 * T
    known_a = a0
    A = np.array(
        [
            [T**4, T**5, T**6, T**7],
            [4 * T**3, 5 * T**4, 6 * T**5, 7 * T**6],
            [12 * T**2, 20 * T**3, 30 * T**4, 42 * T**5],
            [24 * T, 60 * T**2, 120 * T**3, 210 * T**4],
        ]
    )
    rhs = np.stack([p1 - known_p, v1 - known_v, a1 - known_a, np.zeros(4)])  # (4 eq, 4 axes)
    coef[:, 4:] = np.linalg.solve(A, rhs).T
    return Segment(coef, t0, T)
