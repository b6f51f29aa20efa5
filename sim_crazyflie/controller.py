"""The controller: from a setpoint and the state estimate to the acceleration the motors make.

Firmware: ``src/modules/src/controller/controller_pid.c`` and its position loop,
``position_controller_pid.c`` (``posCtlPid.xVelMax``/``zVelMax``: the speed limits).

What is simplified: the attitude loop and the motors are not modelled. A cascaded position ->
velocity -> acceleration controller with speed and acceleration limits stands for the PID
controller, so the pose lags its setpoint; attitude setpoints (RPYT, manual, zdistance) give
the horizontal acceleration their tilt would; a thrust setpoint without z control gives the
vertical acceleration its thrust would, relative to ``hover_thrust``.
"""

from __future__ import annotations

import math

from sim_crazyflie.config import VehicleConfig
from sim_crazyflie.math3d import G, clip, wrap180
from sim_crazyflie.setpoint import ABS, DISABLE, VEL, Setpoint


class Controller:
    """The controller's outputs and limits, fresh at every boot.

    ``acc_cmd`` [m/s^2, world frame] is the acceleration asked for, ``thrust`` the raw thrust
    (0..65535) it needs, ``target``/``target_yaw`` [m, deg] the last position and yaw held (the
    ``ctrltarget`` log); ``max_speed_xy``/``max_speed_z`` [m/s] follow the ``posCtlPid`` params.
    """

    def __init__(self, cfg: VehicleConfig, params: dict[str, float]) -> None:
        self.cfg = cfg
        self.params = params
        self.thrust = 0.0
        self.acc_cmd = [0.0, 0.0, 0.0]
        self.target = [0.0, 0.0, 0.0]
        self.target_yaw = 0.0
        self.apply_speed_params()

    def apply_speed_params(self) -> None:
        """Read the speed limits from ``posCtlPid.xVelMax`` and ``posCtlPid.zVelMax``."""
        self.max_speed_xy = max(0.0, float(self.params["posCtlPid.xVelMax"]))
        self.max_speed_z = max(0.0, float(self.params["posCtlPid.zVelMax"]))

    def idle(self) -> None:
        """Motors off (or lying on its side): nothing is asked for, gravity acts alone."""
        self.acc_cmd = [0.0, 0.0, -G]

    def update(
        self,
        sp: Setpoint,
        est_pos: list[float],
        est_yaw_deg: float,
        vel: list[float],
        yaw_deg: float,
    ) -> tuple[float, float, float, float]:
        """The commanded acceleration (ax, ay, az) [m/s^2, world] and yaw rate [deg/s].

        ``est_pos`` [m] and ``est_yaw_deg`` are the estimate the loops close on; ``vel``
        [m/s] and ``yaw_deg`` the true velocity and yaw (an attitude setpoint tilts the body).
        Also sets ``thrust``, ``acc_cmd`` and the targets.
        """
        ax, ay = self._horizontal(sp, est_pos, est_yaw_deg, vel, yaw_deg)
        az = self._vertical(sp, est_pos[2], vel[2])
        yaw_rate = self._yaw(sp, est_yaw_deg)
        cfg = self.cfg
        self.thrust = clip((az + G) / G * cfg.hover_thrust, 0.0, 65535.0)
        self.acc_cmd = [ax, ay, az]
        return ax, ay, az, yaw_rate

    def _horizontal(
        self,
        sp: Setpoint,
        est_pos: list[float],
        est_yaw_deg: float,
        v: list[float],
        yaw_deg: float,
    ) -> tuple[float, float]:
        cfg = self.cfg
        ax = ay = 0.0
        vmax, amax = self.max_speed_xy, cfg.max_accel_xy
        if sp.mode_x != DISABLE:
            if sp.mode_x == ABS:
                vcx = cfg.pos_gain * (sp.x - est_pos[0])
                vcy = cfg.pos_gain * (sp.y - est_pos[1])
                if sp.ff:
                    vcx += sp.vx
                    vcy += sp.vy
                self.target[0], self.target[1] = sp.x, sp.y
            else:
                vcx, vcy = sp.vx, sp.vy
                if sp.body:
                    c, s = math.cos(math.radians(est_yaw_deg)), math.sin(math.radians(est_yaw_deg))
                    vcx, vcy = c * vcx - s * vcy, s * vcx + c * vcy
            n = math.hypot(vcx, vcy)
            if n > vmax:
                vcx, vcy = vcx * vmax / n, vcy * vmax / n
            ax = cfg.vel_gain * (vcx - v[0])
            ay = cfg.vel_gain * (vcy - v[1])
            if sp.ff and sp.mode_x == ABS:
                ax += sp.ax
                ay += sp.ay
            n = math.hypot(ax, ay)
            if n > amax:
                ax, ay = ax * amax / n, ay * amax / n
        elif sp.mode_roll == ABS:
            tmax = cfg.max_tilt
            theta = math.radians(clip(-sp.pitch, -tmax, tmax))  # legacy pitch sign
            phi = math.radians(clip(sp.roll, -tmax, tmax))
            bx, by = G * math.tan(theta), -G * math.tan(phi)
            c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
            ax, ay = c * bx - s * by, s * bx + c * by
        return ax, ay

    def _vertical(self, sp: Setpoint, est_z: float, vz: float) -> float:
        cfg = self.cfg
        vzmax, azmax = self.max_speed_z, cfg.max_accel_z
        if sp.mode_z == ABS:
            vcz = cfg.pos_gain * (sp.z - est_z)
            if sp.ff:
                vcz += sp.vz
            vcz = clip(vcz, -vzmax, vzmax)
            az = cfg.vel_gain * (vcz - vz) + (sp.az if sp.ff else 0.0)
            az = clip(az, -azmax, azmax)
            self.target[2] = sp.z
        elif sp.mode_z == VEL:
            vcz = clip(sp.vz, -vzmax, vzmax)
            az = clip(cfg.vel_gain * (vcz - vz), -azmax, azmax)
        else:
            az = clip(sp.thrust / cfg.hover_thrust * G - G, -G, azmax)
        return az

    def _yaw(self, sp: Setpoint, est_yaw_deg: float) -> float:
        cfg = self.cfg
        if sp.mode_yaw == ABS:
            self.target_yaw = sp.yaw
            return clip(
                cfg.yaw_gain * wrap180(sp.yaw - est_yaw_deg), -cfg.max_yaw_rate, cfg.max_yaw_rate
            )
        if sp.mode_yaw == VEL:
            return clip(sp.yaw_rate, -cfg.max_yaw_rate, cfg.max_yaw_rate)
        return 0.0
