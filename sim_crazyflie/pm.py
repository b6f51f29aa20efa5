"""Power management: the battery's voltage, its low state, and the brown-out when it is empty.

Firmware: ``src/hal/src/pm_stm32f4.c`` (``pmTask`` at 10 Hz, ``pm.vbat``, ``pm.state``,
``pm.batteryLevel``; ``pm.lowVoltage`` held for ``DEFAULT_BAT_LOW_DURATION_TO_TRIGGER_SEC``
5 s makes the state lowPower (3)) with the thresholds of ``platform_defaults_cf2.h`` (low
3.2 V). The cell itself (`Battery`) has no firmware counterpart: it is the simulated world's,
and keeps its charge across reboots.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Callable

from sim_crazyflie.config import VehicleConfig
from sim_crazyflie.math3d import clip

LOW_POWER = 3  # pm.state lowPower (pm.h PMStates)

# Shape of a LiPo discharge curve (state of charge, share of full - empty voltage): steep at
# both ends, flat plateau in the middle.
_DISCHARGE_CURVE = (
    (0.0, 0.0),
    (0.05, 0.35),
    (0.2, 0.55),
    (0.5, 0.67),
    (0.8, 0.8),
    (0.95, 0.93),
    (1.0, 1.0),
)


class Battery:
    """One LiPo cell: its state of charge ``soc`` (0..1), drained by time, faster in flight."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.soc = clip(cfg.battery_initial, 0.0, 1.0)

    def ocv_v(self) -> float:
        """Open-circuit voltage [V] at the present state of charge."""
        full, empty = self.cfg.battery_full_v, self.cfg.battery_empty_v
        soc = clip(self.soc, 0.0, 1.0)
        for (s0, f0), (s1, f1) in itertools.pairwise(_DISCHARGE_CURVE):
            if soc <= s1:
                f = f0 + (f1 - f0) * (soc - s0) / (s1 - s0)
                return empty + (full - empty) * f
        return full

    def drain(self, dt: float, motors_on: bool) -> None:
        """``dt`` [s] of use, with or without the motors."""
        cfg = self.cfg
        if self.soc > 0.0:
            span = cfg.battery_flight_time_s if motors_on else cfg.battery_idle_time_s
            self.soc = max(0.0, self.soc - dt * cfg.battery_drain_scale / max(span, 1e-9))


class PowerManagement:
    """The pm task's state, fresh at every boot: ``vbat`` [V] (with noise from ``rng``),
    ``battery_level`` [%], ``state`` (0 battery, 3 lowPower) and ``brownout`` (the cell ran
    empty: no motor may run until a reboot with charge)."""

    def __init__(
        self,
        cfg: VehicleConfig,
        battery: Battery,
        params: dict[str, float],
        rng: random.Random,
        emit: Callable[..., dict],
    ) -> None:
        self.cfg = cfg
        self.battery = battery
        self.params = params
        self._rng = rng
        self._emit = emit
        self.state = 0
        self.brownout = False
        self._next_t = 0.0
        self._low_since = 0.0
        self._empty_reported = False
        self.vbat = battery.ocv_v()
        self.battery_level = round(battery.soc * 100)

    def update(self, t: float, dt: float, motors_on: bool) -> bool:
        """Drain the cell for ``dt`` [s]; at 10 Hz measure it. Returns True the moment the
        cell runs empty (the caller then stops the motors)."""
        cfg = self.cfg
        battery = self.battery
        battery.drain(dt, motors_on)
        if t < self._next_t:
            return False
        self._next_t = t + 0.1  # the pm task runs at 10 Hz
        v = battery.ocv_v() - (cfg.battery_sag_v if motors_on else 0.0)
        self.vbat = v + self._rng.gauss(0.0, 0.002)
        self.battery_level = round(battery.soc * 100)
        if self.vbat > self.params["pm.lowVoltage"]:
            self._low_since = t
        low = t - self._low_since > cfg.battery_low_s
        if low and self.state != LOW_POWER:
            self.state = LOW_POWER
            self._emit("battery-low", vbat=round(self.vbat, 3))
        elif not low:
            self.state = 0
        if battery.soc <= 0.0 and not self._empty_reported:
            self._empty_reported = True
            self.brownout = True
            self._emit("battery-empty", vbat=round(self.vbat, 3))
            return True
        return False
