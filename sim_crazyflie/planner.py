"""The high-level commander's planner: smooth 7th-order segments for takeoff, land and go-to.

The firmware's high-level commander (``crtp_commander_high_level.c`` / ``planner.c``) plans
each command as one 7th-order polynomial per axis (x, y, z, yaw) with zero jerk at both
ends. This module solves the same boundary-value problem with its own code: given the
start position, velocity and acceleration and the goal position, velocity and acceleration
(jerk zero at both ends) over a duration T, the eight coefficients follow from a 4x4 linear
system. Units: metres, seconds, radians (yaw).

The planner's states mirror the firmware's: ``IDLE`` (motors off: the commander gets a null
setpoint), ``FLYING`` (follow the segment, then hold its end point forever: no watchdog),
``LANDING`` (follow the segment, then go ``IDLE``, which cuts the motors) and ``DISABLED``.
"""

from __future__ import annotations

import math

import numpy as np

IDLE = 0
FLYING = 1
LANDING = 3
DISABLED = 4

# Return codes of the high-level commander, as the firmware answers them (errno values).
OK = 0
ERR_STATE = 1  # plan_takeoff/plan_land refuse: wrong planner state
EBUSY = 16  # the supervisor blocks the high-level commander (cannot fly)
ENOEXEC = 8  # unknown command
ENOENT = 2  # unknown trajectory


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


class Planner:
    """The high-level commander's planner state and its commands.

    ``pos``/``vel``/``yaw`` are the last known setpoint (m, m/s, rad): the initial condition
    of the next plan. While the planner is idle or disabled the vehicle tells it its state
    estimate every step (as the firmware does), so a takeoff starts where the drone is.
    """

    def __init__(self) -> None:
        self.state = IDLE
        self.segment: Segment | None = None
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.yaw = 0.0
        self.blocked = False
        self.group_mask = 0

    # --- queries ---------------------------------------------------------------------------
    def in_group(self, mask: int) -> bool:
        """The firmware's rule: mask 0 is everyone, else any common bit."""
        return mask == 0 or (mask & self.group_mask) != 0

    def is_finished(self, t: float) -> bool:
        """True if there is no segment or the current one has ended (t in s)."""
        return self.segment is None or self.segment.is_finished(t)

    def current(self, t: float) -> tuple[list[float], list[float], list[float], float]:
        """The goal now: position, velocity, acceleration (m, m/s, m/s^2) and yaw (rad)."""
        if self.segment is None or self.state in (IDLE, DISABLED):
            return list(self.pos), list(self.vel), [0.0, 0.0, 0.0], self.yaw
        p, v, a = self.segment.evaluate(t)
        return p[:3], v[:3], a[:3], p[3]

    # --- firmware hooks ----------------------------------------------------------------------
    def tell_state(self, pos: list[float], vel: list[float], yaw: float) -> None:
        """Set the initial condition for the next plan (commanderRelaxPriority does this)."""
        self.pos, self.vel, self.yaw = list(pos), list(vel), float(yaw)

    def block(self, do_block: bool) -> None:
        """The supervisor blocks the planner when the drone cannot fly: a running plan stops."""
        if do_block and not self.blocked and self.state not in (IDLE, DISABLED):
            self.state = IDLE
        self.blocked = do_block

    def setpoint(
        self, t: float, est_pos: list[float], est_vel: list[float], est_yaw: float
    ) -> tuple[str, tuple | None]:
        """What the planner gives the commander this step.

        Returns ``("none", None)`` (disabled: no setpoint), ``("null", None)`` (idle: motors
        off) or ``("track", (pos, vel, acc, yaw))`` with yaw in rad.
        """
        if self.state in (IDLE, DISABLED):
            self.pos, self.vel, self.yaw = list(est_pos), list(est_vel), float(est_yaw)
            return ("null", None) if self.state == IDLE else ("none", None)
        if self.state == LANDING and self.is_finished(t):
            self.state = IDLE  # cut motors from the next step on, as plan_current_goal does
        if self.segment is None:
            self.state = DISABLED
            return "none", None
        p, v, a = self.segment.evaluate(t)
        self.pos, self.vel, self.yaw = p[:3], v[:3], p[3]
        return "track", (p[:3], v[:3], a[:3], p[3])

    # --- commands (each returns the firmware's answer code) ---------------------------------
    def _vertical(self, height: float, yaw: float, use_current: bool, duration: float, t: float):
        goal_yaw = self.yaw if use_current else yaw
        cur = wrap_pi(self.yaw)
        goal = cur + wrap_pi(wrap_pi(goal_yaw) - cur)
        p1 = [self.pos[0], self.pos[1], height, goal]
        p0 = [self.pos[0], self.pos[1], self.pos[2], cur]
        zero = [0.0, 0.0, 0.0, 0.0]
        self.segment = plan_segment(p0, zero, zero, p1, zero, zero, duration, t)

    def takeoff(
        self,
        height: float,
        yaw: float,
        use_current_yaw: bool,
        duration: float,
        t: float,
        group_mask: int = 0,
    ) -> int:
        """Vertical takeoff from the current x, y to ``height`` [m] in ``duration`` [s]."""
        if self.blocked:
            return EBUSY
        if not self.in_group(group_mask):
            return OK
        if self.state != IDLE:
            return ERR_STATE
        self._vertical(height, yaw, use_current_yaw, duration, t)
        self.state = FLYING
        return OK

    def land(
        self,
        height: float,
        yaw: float,
        use_current_yaw: bool,
        duration: float,
        t: float,
        group_mask: int = 0,
    ) -> int:
        """Vertical descent to ``height`` [m] in ``duration`` [s]; motors off at the end."""
        if self.blocked:
            return EBUSY
        if not self.in_group(group_mask):
            return OK
        if self.state == LANDING:
            return ERR_STATE
        if self.state in (FLYING,):
            p, v, _a, yaw_now = self.current(t)
            self.pos, self.vel, self.yaw = p, v, yaw_now
        self._vertical(height, yaw, use_current_yaw, duration, t)
        self.state = LANDING
        return OK

    def go_to(
        self,
        x: float,
        y: float,
        z: float,
        yaw: float,
        duration: float,
        t: float,
        relative: bool = False,
        linear: bool = False,
        group_mask: int = 0,
    ) -> int:
        """Fly to (x, y, z) [m] and yaw [rad] in ``duration`` [s], then hover there.

        Starts from the current goal (or, if idle, from the last known state) including its
        velocity and acceleration, like ``plan_go_to``; ``relative`` adds the start point.
        """
        if self.blocked:
            return EBUSY
        if not self.in_group(group_mask):
            return OK
        if self.state in (IDLE, DISABLED) or self.segment is None:
            p0, v0, a0, yaw0 = list(self.pos), list(self.vel), [0.0, 0.0, 0.0], self.yaw
        else:
            p0, v0, a0, yaw0 = self.current(t)
        goal = [x, y, z]
        goal_yaw = yaw
        if relative:
            goal = [goal[i] + p0[i] for i in range(3)]
            goal_yaw += yaw0
        cur = wrap_pi(yaw0)
        dyaw = wrap_pi(wrap_pi(goal_yaw) - cur)
        T = max(float(duration), 1e-3)
        if linear:
            vel = [(goal[i] - p0[i]) / T for i in range(3)] + [dyaw / T]
            zero = [0.0] * 4
            self.segment = plan_segment([*p0, cur], vel, zero, [*goal, cur + dyaw], vel, zero, T, t)
        else:
            self.segment = plan_segment(
                [*p0, cur],
                [*v0, 0.0],
                [*a0, 0.0],
                [*goal, cur + dyaw],
                [0.0] * 4,
                [0.0] * 4,
                T,
                t,
            )
        self.state = FLYING
        return OK

    def stop(self, group_mask: int = 0) -> int:
        """Stop the plan: the planner goes idle, which turns the motors off."""
        if self.in_group(group_mask):
            self.state = IDLE
        return OK
