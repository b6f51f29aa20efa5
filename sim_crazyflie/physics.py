"""The simulated world's side of a Crazyflie: its body, gravity, drag and the floor.

No firmware counterpart: this is what the firmware flies, not part of it. The body keeps its
state across reboots (a drone reset in flight falls). Everything is in SI units in the world
frame (x, y, z up, metres; m/s; m/s^2; seconds), angles in degrees.

What is simplified: the attitude shown is the tilt that the commanded acceleration needs
(level on the ground); a hard floor impact (above ``crash_speed``) leaves the drone on its
side, which the supervisor's tumble check then sees; the accelerometer reads the commanded
vertical acceleration plus gravity, zero in free fall.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

from sim_crazyflie.config import VehicleConfig
from sim_crazyflie.math3d import G, quat_from_euler, wrap180


class Body:
    """One drone's true pose and motion, stepped by semi-implicit Euler.

    ``pos`` [m], ``vel`` [m/s], ``yaw``/``roll``/``pitch`` [deg] (pitch positive = nose down,
    accelerating +x); ``tilted`` while it lies on its side after a hard impact; ``trim``
    [m/s^2] a per-vehicle constant horizontal acceleration bias (a bad trim), drawn from
    ``rng``; ``acc_g`` the accelerometer's reading in g (body frame). ``emit`` logs landings
    and crashes in the vehicle's event log.
    """

    def __init__(
        self,
        initial_position: tuple[float, float, float],
        cfg: VehicleConfig,
        rng: random.Random,
        emit: Callable[..., dict],
    ) -> None:
        self.cfg = cfg
        self._emit = emit
        self.trim = (rng.gauss(0.0, cfg.trim_accel_sigma), rng.gauss(0.0, cfg.trim_accel_sigma))
        x0, y0, z0 = initial_position
        self.pos = [x0, y0, z0]
        self.vel = [0.0, 0.0, 0.0]
        self.yaw = 0.0
        self.roll = 0.0
        self.pitch = 0.0
        self.tilted = False
        self.airborne = z0 > 0.0
        self._max_z_air = z0
        self.acc_g = [0.0, 0.0, 1.0]

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """True attitude (qx, qy, qz, qw)."""
        return quat_from_euler(self.roll, self.pitch, self.yaw)

    def phase(self, motors_on: bool) -> str:
        """``ground``, ``flying`` (airborne, motors on), ``falling`` (airborne, motors off) or
        ``crashed`` (lying on its side)."""
        if self.tilted:
            return "crashed"
        if self.airborne:
            return "flying" if motors_on else "falling"
        return "ground"

    def pick_up(self) -> None:
        """What a person does to a crashed drone: set it upright, at rest on the floor below
        where it is."""
        if self.airborne:
            self.pos[2] = 0.0
            self.airborne = False
        self.vel = [0.0, 0.0, 0.0]
        self.tilted = False
        self.roll = self.pitch = 0.0

    def step(
        self,
        acc: tuple[float, float, float] | None,
        yaw_rate: float,
        dt: float,
        acc_cmd: list[float],
        motors_on: bool,
    ) -> None:
        """Advance ``dt`` [s] under the motors' acceleration ``acc`` [m/s^2, world frame,
        gravity included], or under gravity alone when ``acc`` is None (nothing thrusts), and
        turn at ``yaw_rate`` [deg/s]. ``acc_cmd`` is the controller's command (for the attitude
        shown and the accelerometer); ``motors_on`` goes into the events."""
        cfg = self.cfg
        p, v = self.pos, self.vel
        if acc is None:
            ax, ay, az = 0.0, 0.0, -G
        else:
            ax, ay, az = acc
            ax += self.trim[0]
            ay += self.trim[1]
        # Aerodynamic drag on horizontal motion.
        ax -= cfg.drag * v[0]
        ay -= cfg.drag * v[1]
        # Integrate (semi-implicit Euler).
        v[0] += ax * dt
        v[1] += ay * dt
        v[2] += az * dt
        p[0] += v[0] * dt
        p[1] += v[1] * dt
        p[2] += v[2] * dt
        self.yaw = wrap180(self.yaw + yaw_rate * dt)
        self._floor(motors_on)
        self._attitude(acc is not None, acc_cmd)
        self.sense(motors_on, acc_cmd)

    def _floor(self, motors_on: bool) -> None:
        """Stop at the floor; a touchdown is a landing, or a crash above ``crash_speed``."""
        p, v = self.pos, self.vel
        if p[2] <= 0.0:
            if self.airborne or v[2] < 0.0:
                impact = -v[2]
                p[2] = 0.0
                v[2] = 0.0
                if self.airborne:
                    self.airborne = False
                    flew = self._max_z_air > 0.02
                    self._max_z_air = 0.0
                    if impact > self.cfg.crash_speed:
                        self.tilted = True
                        self._emit("crashed", impact_speed=round(impact, 3), motors=motors_on)
                    elif flew:
                        self._emit("landed", impact_speed=round(impact, 3), motors=motors_on)
            p[2] = 0.0
            if v[2] <= 0.0:
                v[0] = v[1] = 0.0
                v[2] = 0.0
        else:
            self.airborne = True
            if p[2] > self._max_z_air:
                self._max_z_air = p[2]

    def _attitude(self, thrusting: bool, acc_cmd: list[float]) -> None:
        """The attitude shown: the tilt the commanded acceleration needs (level on the
        ground, on its side after a crash)."""
        if thrusting and self.airborne:
            c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
            cax, cay, caz = acc_cmd
            bx, by = c * cax + s * cay, -s * cax + c * cay
            up = max(caz + G, 0.5)
            self.pitch = math.degrees(math.atan2(bx, up))
            self.roll = math.degrees(math.atan2(-by, up))
        elif self.tilted:
            self.roll, self.pitch = 90.0, 0.0
        else:
            self.roll = self.pitch = 0.0

    def sense(self, motors_on: bool, acc_cmd: list[float]) -> None:
        """The accelerometer's reading ``acc_g`` [g, body frame]."""
        if self.tilted:
            self.acc_g = [0.0, 1.0, 0.0]
        elif self.airborne and not motors_on:
            self.acc_g = [0.0, 0.0, 0.0]  # free fall reads zero g
        else:
            self.acc_g = [0.0, 0.0, (acc_cmd[2] + G) / G if motors_on else 1.0]
