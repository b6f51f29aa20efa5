"""The state estimator: where the drone believes it is, and external position fusing into it.

Firmware: ``src/modules/src/estimator/estimator.c`` (``estimatorEnqueuePosition``,
``estimatorEnqueuePose``: what ``crtp_localization_service.c`` hands over from motion capture)
and the Kalman filter it runs by default, ``estimator_kalman.c`` (``kalman.resetEstimation``,
``kalman.initialX/Y/Z/Yaw``).

What is simplified: the Kalman filter is a drift (random walk) of the estimate's error from the
truth, which each external position pulls back toward the measurement by a fixed share
(``extpos_gain``); velocity and attitude are the true ones. The controller flies the estimate,
so a biased motion capture moves the drone.
"""

from __future__ import annotations

import math
import random

from sim_crazyflie.config import VehicleConfig
from sim_crazyflie.math3d import wrap180, yaw_from_quat
from sim_crazyflie.physics import Body


class Estimator:
    """The estimate as an error from the truth, fresh at every boot.

    ``err`` [m] is estimate minus true position (world frame), ``yaw_err`` [deg] likewise; the
    estimate starts at ``kalman.initialX/Y/Z``, which default to the vehicle's initial position.
    ``last_extpos`` [m] is the last external position received (the ``locSrv`` log).
    """

    def __init__(
        self, cfg: VehicleConfig, body: Body, params: dict[str, float], rng: random.Random
    ) -> None:
        self.cfg = cfg
        self.body = body
        self.params = params
        self._rng = rng
        self.err = self._initial_err()
        self.yaw_err = 0.0
        self.last_extpos = [0.0, 0.0, 0.0]

    def _initial_err(self) -> list[float]:
        p, pos = self.params, self.body.pos
        return [
            p["kalman.initialX"] - pos[0],
            p["kalman.initialY"] - pos[1],
            p["kalman.initialZ"] - pos[2],
        ]

    @property
    def pos(self) -> list[float]:
        """The estimated position [m] (what the controller flies on)."""
        e, p = self.err, self.body.pos
        return [p[0] + e[0], p[1] + e[1], p[2] + e[2]]

    @property
    def yaw_deg(self) -> float:
        """Estimated yaw [deg], wrapped to [-180, 180)."""
        return wrap180(self.body.yaw + self.yaw_err)

    @property
    def yaw_unwrapped_deg(self) -> float:
        """Estimated yaw [deg] before wrapping: what the controller computes with."""
        return self.body.yaw + self.yaw_err

    def reset(self) -> None:
        """``kalman.resetEstimation``: the estimate jumps to ``kalman.initialX/Y/Z/Yaw``."""
        self.err = self._initial_err()
        self.yaw_err = wrap180(math.degrees(self.params["kalman.initialYaw"]) - self.body.yaw)

    def predict(self, dt: float) -> None:
        """One step of ``dt`` [s] without a measurement: the error walks."""
        cfg = self.cfg
        s = cfg.drift_sigma * math.sqrt(dt)
        if s > 0.0:
            g = self._rng.gauss
            e = self.err
            e[0] += g(0.0, s)
            e[1] += g(0.0, s)
            e[2] += g(0.0, s)
        if cfg.yaw_drift_sigma > 0.0:
            self.yaw_err += self._rng.gauss(0.0, cfg.yaw_drift_sigma * math.sqrt(dt))

    def enqueue_position(self, x: float, y: float, z: float) -> None:
        """estimatorEnqueuePosition: an external position [m]; a non-finite one is dropped."""
        if all(math.isfinite(c) for c in (x, y, z)):
            self._fuse(x, y, z)

    def enqueue_pose(
        self, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float
    ) -> None:
        """estimatorEnqueuePose: an external pose [m, unit quaternion] corrects position and
        yaw; a non-finite one is dropped."""
        if not all(math.isfinite(c) for c in (x, y, z, qx, qy, qz, qw)):
            return
        self._fuse(x, y, z)
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if n > 1e-6:
            meas = yaw_from_quat(qx / n, qy / n, qz / n, qw / n)
            self.yaw_err += self.cfg.extpos_gain * (wrap180(meas - self.body.yaw) - self.yaw_err)

    def _fuse(self, mx: float, my: float, mz: float) -> None:
        k = self.cfg.extpos_gain
        e = self.err
        p = self.body.pos
        e[0] += k * ((mx - p[0]) - e[0])
        e[1] += k * ((my - p[1]) - e[1])
        e[2] += k * ((mz - p[2]) - e[2])
        self.last_extpos = [mx, my, mz]
