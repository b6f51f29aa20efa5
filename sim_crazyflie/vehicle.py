"""One simulated Crazyflie: dynamics, estimator, commander, supervisor, high-level commander.

Pure and socket-free: a `Vehicle` is driven by calling its command methods (what the CRTP
layer decodes from packets) and `Vehicle.step` at a fixed rate. Everything is in SI units in
the world frame (x, y, z up, metres; m/s; m/s^2; seconds) except where the firmware speaks
degrees (low-level setpoint yaw, attitude logs) or radians (high-level commander yaw).

What follows the firmware (crazyflie-firmware ``src/modules/src``), and where it was read:

* Commander priorities (``commander.c``/``commander.h``): a low-level CRTP setpoint has
  priority 2 and stops the high-level planner; the planner's setpoints have priority 1 and
  are ignored until ``notify_setpoint_stop`` relaxes the priority (``crtp_commander.c``),
  which also tells the planner the current state. The idle planner gives a null setpoint
  (motors off) every step, which also keeps the setpoint fresh: no watchdog under the HLC.
* Setpoint watchdog (``supervisor.c``: ``COMMANDER_WDT_TIMEOUT_STABILIZE`` 500 ms and
  ``COMMANDER_WDT_TIMEOUT_SHUTDOWN`` 2000 ms): while flying, a setpoint older than 0.5 s
  levels the drone off (x/y control off, roll = pitch = 0, yaw rate 0, z control kept), older
  than 2 s is an exception: motors stop and the supervisor locks (reboot needed).
* Emergency stop (``crtp_supervisor.c``, ``crtp_localization_service.c``): latched for the
  life of the firmware; the supervisor goes exception/free-fall then locked. The emergency
  stop watchdog (``DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT`` 1000 ms in ``supervisor.c``)
  only runs once a first watchdog packet arrived.
* Supervisor state machine (``supervisor_state_machine.c``) with its conditions, arming
  (auto-arming unless ``CONFIG_MOTORS_REQUIRE_ARMING``: a Crazyflie 2.1 arms itself, a 2.1
  Brushless or Bolt needs an arming request), tumble check (tilted > 1 s), is-flying check
  (thrust seen in the last 2 s), preflight (30 s) and landing (3 s) timeouts, crash state
  and crash recovery, and the ``supervisor.info`` bits.
* Battery thresholds (``pm_stm32f4.c``, ``platform_defaults_cf2.h``): low 3.2 V for 5 s makes
  ``pm.state`` lowPower (3).

What is simplified: the attitude loop and motors are not modelled (a cascaded position ->
velocity -> acceleration controller with speed and acceleration limits stands for the PID
controller, so the pose lags its setpoint); the attitude shown is the tilt that this
acceleration needs; the Kalman filter is a drift (random walk) of the estimate error that
each extpos pulls back toward the measurement; a hard floor impact (above
``crash_speed``) leaves the drone on its side, which the tumble check then sees.
"""

from __future__ import annotations

import itertools
import math
import random
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from sim_crazyflie import planner as pl
from sim_crazyflie.tables import PARAM_BY_NAME, PARAMS, fit_to_format

G = 9.81

# Setpoint modes (stabilizer_types.h)
DISABLE, ABS, VEL = 0, 1, 2

# Commander priorities (commander.h)
PRIO_DISABLE, PRIO_HIGHLEVEL, PRIO_CRTP = 0, 1, 2

# Supervisor states, named as the firmware names them.
NOT_INIT = "Not initialized"
NOT_PASSED = "Pre-flight checks not passed"
PASSED = "Pre-flight checks passed"
ARMING = "Arming"
READY = "Ready to fly"
FLYING = "Flying"
LANDED = "Landed"
RESET = "Reset"
LEVEL_OUT = "Warning, level out"
FREE_FALL = "Exception, free fall"
LOCKED = "Locked"
CRASHED = "Crashed"

CAN_FLY_STATES = frozenset((READY, FLYING, LEVEL_OUT, LANDED))
MOTORS_ALLOWED_STATES = frozenset((ARMING, READY, FLYING, LEVEL_OUT, LANDED))
ARMED_STATES = MOTORS_ALLOWED_STATES

PHASES = ("ground", "flying", "falling", "crashed")


@dataclass
class VehicleConfig:
    """Tunables of the simulated Crazyflie (defaults: a Crazyflie 2.1 with the PID controller).

    Speeds in m/s, accelerations in m/s^2, gains in 1/s, times in s, voltages in V.
    """

    max_speed_xy: float = 1.0  # posCtlPid.xVelMax/yVelMax (firmware PID_POS_VEL_X_MAX)
    max_speed_z: float = 1.0  # posCtlPid.zVelMax
    max_accel_xy: float = 3.5  # ~ g * tan(20 deg): the PID's roll/pitch limit
    max_accel_z: float = 4.0
    pos_gain: float = 2.0  # position -> velocity (PID_POS_X_KP = 2)
    vel_gain: float = 5.0  # velocity -> acceleration (time constant 0.2 s)
    yaw_gain: float = 6.0
    max_yaw_rate: float = 200.0  # deg/s
    max_tilt: float = 30.0  # deg, for attitude (RPYT/manual/zdistance) setpoints
    hover_thrust: float = 39000.0  # raw thrust (0..65535) that hovers, for thrust setpoints
    drag: float = 0.15  # horizontal velocity decay [1/s]
    trim_accel_sigma: float = 0.05  # per-vehicle constant horizontal accel bias (bad trim)
    drift_sigma: float = 0.005  # estimate random walk without extpos [m/sqrt(s)]
    yaw_drift_sigma: float = 0.1  # yaw estimate random walk [deg/sqrt(s)]
    extpos_gain: float = 0.5  # share of the innovation each extpos corrects
    crash_speed: float = 1.5  # impact speed above which the drone ends on its side
    # Battery: a single cell, full 4.2 V, empty 3.0 V (open-circuit), sagging under load.
    battery_full_v: float = 4.2
    battery_empty_v: float = 3.0
    battery_sag_v: float = 0.25
    battery_flight_time_s: float = 420.0  # full to empty with motors on
    battery_idle_time_s: float = 5400.0  # full to empty with motors off
    battery_drain_scale: float = 1.0  # >1 runs the battery down faster (tests)
    battery_initial: float = 1.0  # state of charge at boot, 0..1
    auto_arm: bool = True  # CF2.1 default firmware; False = CONFIG_MOTORS_REQUIRE_ARMING
    # Firmware constants (kept configurable only for experiments).
    commander_level_s: float = 0.5
    commander_shutdown_s: float = 2.0
    estop_watchdog_s: float = 1.0
    flying_hysteresis_s: float = 2.0
    tumble_tilt_s: float = 1.0
    battery_low_s: float = 5.0
    rssi: int = 40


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


NULL_SETPOINT = Setpoint("null")
HLC_NULL_SETPOINT = Setpoint("hlc-null")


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


def _wrap180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class Vehicle:
    """One simulated Crazyflie (true pose, estimate, firmware state), stepped at ``dt``.

    ``clock_ns`` stamps events (default: simulated time since boot, in ns); ``on_event``
    receives each event dict as it happens (they are also kept in ``event_log``). The
    vehicle is deterministic for a given ``seed`` and sequence of calls.
    """

    def __init__(
        self,
        vid: str,
        initial_position: tuple[float, float, float] = (0.0, 0.0, 0.0),
        config: VehicleConfig | None = None,
        *,
        seed: int = 0,
        dt: float = 0.005,
        clock_ns: Callable[[], int] | None = None,
        on_event: Callable[[dict], None] | None = None,
        radio_id: int = 0xE7,
    ) -> None:
        self.id = vid
        self.cfg = config or VehicleConfig()
        self.dt = float(dt)
        self.seed = seed
        self.radio_id = radio_id & 0xFF
        self._clock_ns = clock_ns
        self.on_event = on_event
        self.event_log: deque[dict] = deque(maxlen=20000)
        self.initial_position = (
            float(initial_position[0]),
            float(initial_position[1]),
            max(0.0, float(initial_position[2])),
        )
        self.counters: dict[str, Any] = {}
        # Persistent params survive a reboot, as the firmware keeps them in EEPROM.
        self.persistent_store: dict[str, float] = {}
        rng = random.Random(f"{seed}:{vid}")
        self._rng = rng
        self._trim = (
            rng.gauss(0.0, self.cfg.trim_accel_sigma),
            rng.gauss(0.0, self.cfg.trim_accel_sigma),
        )
        # Physical state (kept across reboots).
        x0, y0, z0 = self.initial_position
        self.pos = [x0, y0, z0]
        self.vel = [0.0, 0.0, 0.0]
        self.yaw = 0.0  # true yaw [deg]
        self.roll = 0.0  # true roll [deg]
        self.pitch = 0.0  # true pitch [deg], positive = nose down (accelerates +x)
        self.tilted = False  # lying on its side after a hard impact
        self.airborne = z0 > 0.0
        self._max_z_air = z0
        self.soc = _clip(self.cfg.battery_initial, 0.0, 1.0)
        self.boots = 0
        self.powered = True
        self._reset_counters()
        self._boot()

    # ===================================================================== boot / reboot ====
    def _reset_counters(self) -> None:
        self.counters = {
            "setpoints": {},
            "extpos": 0,
            "extpose": 0,
            "extpos_packed": 0,
            "estop_watchdog": 0,
            "estop": 0,
            "hlc": {},
            "arming_requests": 0,
            "crash_recovery_requests": 0,
            "param_writes": 0,
            "bad_packets": 0,
            "rx_packets": 0,
            "tx_packets": 0,
            "log_packets": 0,
        }

    def _boot(self) -> None:
        """Firmware state at power-on (the physical state is untouched)."""
        self.boots += 1
        self.t = 0.0
        cfg = self.cfg
        self.params: dict[str, float] = {p.full: p.default for p in PARAMS}
        x0, y0, z0 = self.initial_position
        self.params["kalman.initialX"] = fit_to_format("<f", x0)
        self.params["kalman.initialY"] = fit_to_format("<f", y0)
        self.params["kalman.initialZ"] = fit_to_format("<f", z0)
        self.params["posCtlPid.xVelMax"] = fit_to_format("<f", cfg.max_speed_xy)
        self.params["posCtlPid.yVelMax"] = fit_to_format("<f", cfg.max_speed_xy)
        self.params["posCtlPid.zVelMax"] = fit_to_format("<f", cfg.max_speed_z)
        self.params.update(self.persistent_store)
        self._apply_speed_params()
        # Estimator: the error of the estimate relative to the truth (the estimate starts
        # at kalman.initialX/Y/Z, which default to the vehicle's initial position).
        self.est_err = [
            self.params["kalman.initialX"] - self.pos[0],
            self.params["kalman.initialY"] - self.pos[1],
            self.params["kalman.initialZ"] - self.pos[2],
        ]
        self.yaw_err = 0.0
        self.last_extpos = [0.0, 0.0, 0.0]
        # Commander.
        self.priority = PRIO_DISABLE
        self.sp: Setpoint = NULL_SETPOINT
        self.sp_t = 0.0
        self.rpyt_thrust_locked = True
        # High-level commander.
        self.hlc = pl.Planner()
        self.hlc.group_mask = int(self.params["hlCommander.groupmask"])
        # Supervisor.
        self.sup_state = NOT_INIT
        self.armed = False
        self.crashed = False
        self.estop_latched = False
        self.wdog_t: float | None = None
        self.latest_thrust_t: float | None = None
        self.latest_arming_t = 0.0
        self.latest_landing_t: float | None = None
        self.tumble_start: float | None = None
        self.tumbled = False
        self.can_fly = False
        self.is_flying = False
        self.info_bitfield = 0
        self._level_reason = ""
        # Motors and control outputs.
        self.motors_on = False
        self.thrust = 0.0
        self.brownout = False
        self.acc_cmd = [0.0, 0.0, 0.0]
        self.acc_body = [0.0, 0.0, 1.0]
        self.target = [0.0, 0.0, 0.0]
        self.target_yaw = 0.0
        # Power management.
        self.pm_state = 0
        self._pm_next = 0.0
        self._low_since = 0.0
        self._empty_reported = False
        self.vbat = self._ocv(self.soc)
        self.battery_level = round(self.soc * 100)
        self.rssi = self.cfg.rssi
        self._update_outputs()

    def reboot(self, pick_up: bool = True) -> None:
        """Power-cycle the firmware: latches (e-stop, lock, crash) clear and params reset,
        except persistent ones; the battery is unchanged.

        ``pick_up`` (the default, what a person does) also sets the drone upright and at rest
        on the floor where it is; without it (a remote reset) the body keeps its state: a
        drone reset in flight falls, one lying on its side stays there.
        """
        if pick_up:
            self.pick_up()
        self._set_motors(False, "reboot")
        self.brownout = self.soc <= 0.0
        self.powered = True
        self._boot()
        self.emit("reboot", pick_up=pick_up)

    def pick_up(self) -> None:
        """What a person does to a crashed drone: set it upright, at rest on the floor below
        where it is. The firmware is untouched (a lock or crash state stays)."""
        if self.airborne:
            self.pos[2] = 0.0
            self.airborne = False
        self.vel = [0.0, 0.0, 0.0]
        self.tilted = False
        self.roll = self.pitch = 0.0

    def power_off(self) -> None:
        """The STM32 loses power (nRF51 ``SYSOFF``): motors stop at once, the firmware
        answers nothing until `reboot` (``SYSON``); the body keeps its physics (it falls)."""
        if not self.powered:
            return
        self._set_motors(False, "power off")
        self.powered = False
        self.emit("power-off")

    # ========================================================================== events ====
    def now_ns(self) -> int:
        """The event clock [ns]: wall time when run by a SimFleet, else simulated time."""
        return self._clock_ns() if self._clock_ns else int(self.t * 1e9)

    def emit(self, event: str, **fields: Any) -> dict:
        """Record an event (and hand it to ``on_event``); returns the event dict."""
        ev = {"t_ns": self.now_ns(), "id": self.id, "event": event, "t_sim": round(self.t, 4)}
        ev.update(fields)
        self.event_log.append(ev)
        if self.on_event is not None:
            self.on_event(ev)
        return ev

    def count(self, key: str, sub: str | None = None) -> None:
        """Increment a counter (or a per-type sub-counter)."""
        if sub is None:
            self.counters[key] = self.counters.get(key, 0) + 1
        else:
            d = self.counters.setdefault(key, {})
            d[sub] = d.get(sub, 0) + 1

    # ===================================================================== observables ====
    @property
    def est_pos(self) -> list[float]:
        """The state estimate's position [m] (what the controller flies on)."""
        e = self.est_err
        return [self.pos[0] + e[0], self.pos[1] + e[1], self.pos[2] + e[2]]

    @property
    def est_yaw(self) -> float:
        """Estimated yaw [deg]."""
        return _wrap180(self.yaw + self.yaw_err)

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """True attitude (qx, qy, qz, qw)."""
        return quat_from_euler(self.roll, self.pitch, self.yaw)

    @property
    def phase(self) -> str:
        """``ground``, ``flying`` (airborne, motors on), ``falling`` (airborne, motors off) or
        ``crashed`` (lying on its side)."""
        if self.tilted:
            return "crashed"
        if self.airborne:
            return "flying" if self.motors_on else "falling"
        return "ground"

    @property
    def locked(self) -> bool:
        return self.sup_state == LOCKED

    # ===================================================================== commander ====
    def _commander_set(self, sp: Setpoint, priority: int) -> None:
        if priority >= self.priority:
            self.sp = sp
            self.sp_t = self.t
            self.priority = priority
            if priority > PRIO_HIGHLEVEL:
                self.hlc.stop(0)

    def receive_setpoint(self, sp: Setpoint) -> None:
        """A low-level setpoint from CRTP (priority 2): it takes over from the planner."""
        self.count("setpoints", sp.kind)
        self._commander_set(sp, PRIO_CRTP)

    def receive_rpyt(self, roll: float, pitch: float, yawrate: float, thrust: int) -> None:
        """Legacy commander packet (port 3): angles in deg, yaw rate deg/s, raw thrust.

        Default firmware modes: roll/pitch absolute angles, yaw rate (sign inverted, as the
        legacy decoder does); thrust below 1000 is zero, capped at 60000, and locked to zero
        until a zero-thrust packet while the commander is disabled (crtp_commander_rpyt.c).
        """
        if self.priority == PRIO_DISABLE:
            self.rpyt_thrust_locked = True
        if thrust == 0:
            self.rpyt_thrust_locked = False
        th = 0.0 if (self.rpyt_thrust_locked or thrust < 1000) else float(min(thrust, 60000))
        self.receive_setpoint(Setpoint.attitude_thrust(roll, pitch, -yawrate, th, "rpyt"))

    def notify_setpoint_stop(self, remain_valid_ms: int = 0) -> None:
        """Meta command: relax the priority so the planner's setpoints apply again; the
        planner starts its next plan from the current estimate (commanderRelaxPriority)."""
        self.count("setpoints", "notify_stop")
        self.hlc.tell_state(self.est_pos, list(self.vel), math.radians(self.est_yaw))
        self.priority = PRIO_HIGHLEVEL
        self.emit("setpoint-stop", remain_valid_ms=int(remain_valid_ms))

    # ============================================================ high-level commander ====
    def hlc_command(self, name: str, **kw: Any) -> int:
        """Run a high-level commander command; returns the firmware's answer code.

        ``takeoff``/``land``: height [m], yaw [rad], use_current_yaw, duration [s],
        group_mask; ``go_to``: x, y, z [m], yaw [rad], duration [s], relative, linear,
        group_mask; ``stop``: group_mask; ``set_group_mask``: group_mask.
        """
        self.count("hlc", name)
        h, t = self.hlc, self.t
        if name in ("takeoff", "land"):
            ret = getattr(h, name)(
                kw["height"],
                kw.get("yaw", 0.0),
                kw.get("use_current_yaw", False),
                kw["duration"],
                t,
                kw.get("group_mask", 0),
            )
        elif name == "go_to":
            ret = h.go_to(
                kw["x"],
                kw["y"],
                kw["z"],
                kw.get("yaw", 0.0),
                kw["duration"],
                t,
                kw.get("relative", False),
                kw.get("linear", False),
                kw.get("group_mask", 0),
            )
        elif name == "stop":
            ret = h.stop(kw.get("group_mask", 0))
        elif name == "set_group_mask":
            h.group_mask = int(kw["group_mask"]) & 0xFF
            self.params["hlCommander.groupmask"] = h.group_mask
            ret = pl.OK
        elif name in ("start_trajectory", "define_trajectory"):
            ret = pl.ENOENT  # no trajectory memory in the simulator
        else:
            ret = pl.ENOEXEC
        ev = {"takeoff": "takeoff", "land": "land", "go_to": "goto", "stop": "hlc-stop"}.get(name)
        if ev:
            fields = {k: v for k, v in kw.items() if isinstance(v, int | float | bool)}
            self.emit(ev, ret=ret, **fields)
        return ret

    # ===================================================================== localization ====
    def _fuse(self, mx: float, my: float, mz: float) -> None:
        k = self.cfg.extpos_gain
        e = self.est_err
        p = self.pos
        e[0] += k * ((mx - p[0]) - e[0])
        e[1] += k * ((my - p[1]) - e[1])
        e[2] += k * ((mz - p[2]) - e[2])
        self.last_extpos = [mx, my, mz]

    def extpos(self, x: float, y: float, z: float, kind: str = "extpos") -> None:
        """External position measurement [m] (motion capture): corrects the estimate."""
        self.count(kind)
        if all(math.isfinite(c) for c in (x, y, z)):
            self._fuse(x, y, z)

    def extpose(
        self, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float
    ) -> None:
        """External pose [m, unit quaternion]: corrects position and yaw estimates."""
        self.count("extpose")
        vals = (x, y, z, qx, qy, qz, qw)
        if not all(math.isfinite(c) for c in vals):
            return
        self._fuse(x, y, z)
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if n > 1e-6:
            meas = yaw_from_quat(qx / n, qy / n, qz / n, qw / n)
            self.yaw_err += self.cfg.extpos_gain * (_wrap180(meas - self.yaw) - self.yaw_err)

    # ======================================================================= supervisor ====
    def emergency_stop(self, source: str = "supervisor") -> None:
        """Emergency stop: latched until reboot; motors are cut now (not at the next step)."""
        self.count("estop")
        first = not self.estop_latched
        self.estop_latched = True
        self.emit("estop", source=source, first=first)
        self._supervisor_update()
        self._apply_motor_gate()

    def estop_watchdog(self) -> None:
        """Emergency-stop watchdog notification: from now on a gap > 1 s stops the drone."""
        self.count("estop_watchdog")
        self.wdog_t = self.t

    def request_arming(self, do_arm: bool) -> tuple[bool, bool]:
        """supervisorRequestArming: returns (success, is_armed)."""
        self.count("arming_requests")
        ok = True
        if bool(do_arm) != self.armed:
            if do_arm and self.sup_state != PASSED:
                ok = False
            else:
                self._set_armed(bool(do_arm), "request")
        self.emit("arming-request", arm=bool(do_arm), success=ok, armed=self.armed)
        return ok, self.armed

    def request_crash_recovery(self) -> tuple[bool, bool]:
        """supervisorRequestCrashRecovery(true): returns (success, recovered)."""
        self.count("crash_recovery_requests")
        ok = True
        if self.crashed:
            if not self.tumbled:
                self.crashed = False
            else:
                ok = False
        return ok, not self.crashed

    def _set_armed(self, armed: bool, why: str) -> None:
        if armed != self.armed:
            self.armed = armed
            self.emit("armed" if armed else "disarmed", reason=why)

    def _supervisor_update(self) -> None:
        t = self.t
        cfg = self.cfg
        st = self.sup_state
        can_fly = st in CAN_FLY_STATES
        age = (t - self.sp_t) if can_fly else t  # a blocked commander reads as timestamp 0
        flying = (
            self.latest_thrust_t is not None and t - self.latest_thrust_t < cfg.flying_hysteresis_s
        )
        tumbled = self.tumbled and self.params["supervisor.tmblChckEn"] != 0
        wdt_warn = age > cfg.commander_level_s
        wdt_timeout = age > cfg.commander_shutdown_s
        wd_expired = self.wdog_t is not None and t >= self.wdog_t + cfg.estop_watchdog_s
        estop = self.estop_latched or wd_expired or self.params["stabilizer.stop"] != 0
        preflight_to = (
            st == READY
            and t - self.latest_arming_t > self.params["supervisor.prefltTimeout"] / 1000.0
        )
        landing_to = (
            self.latest_landing_t is not None
            and t - self.latest_landing_t > self.params["supervisor.landedTimeout"] / 1000.0
        )
        armed = self.armed
        new = st
        if st == NOT_INIT:
            new = NOT_PASSED
        elif st == NOT_PASSED:
            new = FREE_FALL if estop else PASSED if not tumbled else st
        elif st == PASSED:
            new = FREE_FALL if estop else NOT_PASSED if tumbled else ARMING if armed else st
        elif st == ARMING:
            new = FREE_FALL if estop else NOT_PASSED if (tumbled or not armed) else READY
        elif st == READY:
            if estop:
                new = FREE_FALL
            elif tumbled or preflight_to or not armed:
                new = NOT_PASSED
            elif flying:
                new = FLYING
        elif st == FLYING:
            if wdt_timeout or estop:
                new = FREE_FALL
            elif tumbled:
                new = CRASHED
            elif not armed:
                new = RESET
            elif wdt_warn:
                new = LEVEL_OUT
            elif not flying:
                new = LANDED
        elif st == LANDED:
            if landing_to or not armed:
                new = RESET
            elif flying:
                new = FLYING
        elif st == RESET:
            new = NOT_PASSED
        elif st == LEVEL_OUT:
            if wdt_timeout or tumbled or estop:
                new = FREE_FALL
            elif not wdt_warn:
                new = FLYING
        elif st == FREE_FALL:
            new = LOCKED
        elif st == CRASHED:
            if not self.crashed and not tumbled:
                new = NOT_PASSED
            elif estop:
                new = LOCKED
        if new != st:
            self.sup_state = new
            self.emit("supervisor", state=new, previous=st)
            if new == LEVEL_OUT:
                self.emit("commander-level", setpoint_age_s=round(age, 4))
            elif new == FREE_FALL:
                if wdt_timeout and st in (FLYING, LEVEL_OUT):
                    self.emit("commander-shutdown", setpoint_age_s=round(age, 4))
                if wd_expired and not self.estop_latched:
                    self.emit("estop-watchdog", since_last_s=round(t - self.wdog_t, 4))
                if self.params["stabilizer.stop"] != 0:
                    self.emit("estop", source="param stabilizer.stop", first=True)
            elif new == LOCKED:
                self.emit("locked")
            elif new == READY:
                self.latest_arming_t = t
            elif new == LANDED:
                self.latest_landing_t = t
            elif new == CRASHED:
                self.crashed = True
            if new not in ARMED_STATES:
                self._set_armed(False, f"supervisor: {new}")
            if cfg.auto_arm and new == PASSED:
                self._set_armed(True, "auto-arm")
        # Log data (updateLogData).
        st = self.sup_state
        self.can_fly = st in CAN_FLY_STATES
        self.is_flying = st in (FLYING, LEVEL_OUT)
        bits = 0
        if st == PASSED:
            bits |= 0x0001
        if self.armed:
            bits |= 0x0002
        if cfg.auto_arm:
            bits |= 0x0004
        if self.can_fly:
            bits |= 0x0008
        if self.is_flying:
            bits |= 0x0010
        if tumbled:
            bits |= 0x0020
        if st == LOCKED:
            bits |= 0x0040
        if self.crashed:
            bits |= 0x0080
        if self.hlc.state & pl.FLYING and self.hlc.state != pl.DISABLED:
            bits |= 0x0100
        if self.hlc.is_finished(t):
            bits |= 0x0200
        if self.hlc.state == pl.DISABLED:
            bits |= 0x0400
        self.info_bitfield = bits

    def _apply_motor_gate(self) -> None:
        """Cut the motors at once if the supervisor no longer allows them."""
        if self.motors_on and (self.sup_state not in MOTORS_ALLOWED_STATES or self.brownout):
            self._set_motors(False, f"supervisor: {self.sup_state}")

    def _set_motors(self, on: bool, why: str) -> None:
        if on != self.motors_on:
            self.motors_on = on
            self.emit("motors-on" if on else "motors-off", reason=why, z=round(self.pos[2], 4))
            if not on:
                self.thrust = 0.0

    # ========================================================================= params ====
    def _apply_speed_params(self) -> None:
        self.max_speed_xy = max(0.0, float(self.params["posCtlPid.xVelMax"]))
        self.max_speed_z = max(0.0, float(self.params["posCtlPid.zVelMax"]))

    def get_param(self, name: str) -> float:
        """Current value of param ``group.name`` (KeyError if unknown)."""
        return self.params[name]

    def set_param(self, name: str, value: float, source: str = "api") -> float:
        """Write param ``group.name`` as the firmware would (wrapped/rounded to its C type)
        and run its side effect; returns the value written. KeyError if unknown, PermissionError
        if read-only."""
        pdef = PARAM_BY_NAME[name]
        if pdef.readonly:
            raise PermissionError(f"{name} is read-only")
        val = fit_to_format(pdef.fmt, value)
        self.params[name] = val
        self.count("param_writes")
        self.emit("param", name=name, value=val, source=source)
        if name == "kalman.resetEstimation" and val:
            self.est_err = [
                self.params["kalman.initialX"] - self.pos[0],
                self.params["kalman.initialY"] - self.pos[1],
                self.params["kalman.initialZ"] - self.pos[2],
            ]
            self.yaw_err = _wrap180(math.degrees(self.params["kalman.initialYaw"]) - self.yaw)
            self.params[name] = 0  # the estimator clears the flag after resetting
            self.emit("estimator-reset")
        elif name.startswith("posCtlPid."):
            self._apply_speed_params()
        elif name == "hlCommander.groupmask":
            self.hlc.group_mask = int(val)
        elif name == "supervisor.infdmp" and val:
            self.params[name] = 0
            self.emit(
                "supervisor-info", state=self.sup_state, armed=self.armed, info=self.info_bitfield
            )
        elif name == "stabilizer.stop" and val:
            self._supervisor_update()
            self._apply_motor_gate()
        return val

    def persist_param(self, name: str) -> bool:
        """Store a persistent param's current value (survives ``reboot``)."""
        pdef = PARAM_BY_NAME.get(name)
        if pdef is None or not pdef.persistent:
            return False
        self.persistent_store[name] = self.params[name]
        return True

    def clear_persistent(self, name: str) -> bool:
        """Forget a stored persistent param value."""
        pdef = PARAM_BY_NAME.get(name)
        if pdef is None or not pdef.persistent:
            return False
        self.persistent_store.pop(name, None)
        return True

    # ======================================================================== battery ====
    def _ocv(self, soc: float) -> float:
        """Open-circuit voltage [V] of a LiPo cell at state of charge ``soc`` (0..1)."""
        full, empty = self.cfg.battery_full_v, self.cfg.battery_empty_v
        # Shape of a LiPo discharge curve: steep at both ends, flat plateau in the middle.
        pts = (
            (0.0, 0.0),
            (0.05, 0.35),
            (0.2, 0.55),
            (0.5, 0.67),
            (0.8, 0.8),
            (0.95, 0.93),
            (1.0, 1.0),
        )
        soc = _clip(soc, 0.0, 1.0)
        for (s0, f0), (s1, f1) in itertools.pairwise(pts):
            if soc <= s1:
                f = f0 + (f1 - f0) * (soc - s0) / (s1 - s0)
                return empty + (full - empty) * f
        return full

    def _battery(self, dt: float) -> None:
        cfg = self.cfg
        if self.soc > 0.0:
            span = cfg.battery_flight_time_s if self.motors_on else cfg.battery_idle_time_s
            self.soc = max(0.0, self.soc - dt * cfg.battery_drain_scale / max(span, 1e-9))
        if self.t < self._pm_next:
            return
        self._pm_next = self.t + 0.1  # the pm task runs at 10 Hz
        v = self._ocv(self.soc) - (cfg.battery_sag_v if self.motors_on else 0.0)
        self.vbat = v + self._rng.gauss(0.0, 0.002)
        self.battery_level = round(self.soc * 100)
        if self.vbat > self.params["pm.lowVoltage"]:
            self._low_since = self.t
        low = self.t - self._low_since > cfg.battery_low_s
        if low and self.pm_state != 3:
            self.pm_state = 3
            self.emit("battery-low", vbat=round(self.vbat, 3))
        elif not low:
            self.pm_state = 0
        if self.soc <= 0.0 and not self._empty_reported:
            self._empty_reported = True
            self.brownout = True
            self.emit("battery-empty", vbat=round(self.vbat, 3))
            self._apply_motor_gate()

    # =========================================================================== step ====
    def step(self) -> None:
        """Advance the vehicle by ``dt`` seconds: planner, commander, supervisor, controller,
        physics, estimator, battery."""
        cfg = self.cfg
        dt = self.dt
        self.t += dt
        t = self.t
        if not self.powered:
            self._control_and_physics(NULL_SETPOINT, dt)
            return
        self._battery(dt)
        # --- stabilizer loop, in the firmware's order ---
        can_fly = self.sup_state in CAN_FLY_STATES
        hlc = self.hlc
        hlc.block(not can_fly)
        if can_fly:
            est = self.est_pos
            kind, val = hlc.setpoint(t, est, self.vel, math.radians(self.est_yaw))
            if kind == "null":
                self._commander_set(HLC_NULL_SETPOINT, PRIO_HIGHLEVEL)
            elif kind == "track":
                self._commander_set(Setpoint.tracking(*val), PRIO_HIGHLEVEL)
        self._supervisor_update()
        st = self.sup_state
        sp = self.sp if st in CAN_FLY_STATES else NULL_SETPOINT
        if st == LEVEL_OUT:
            sp = sp.copy()
            sp.mode_x = sp.mode_y = DISABLE
            sp.mode_roll = sp.mode_pitch = ABS
            sp.roll = sp.pitch = 0.0
            sp.mode_yaw = VEL
            sp.yaw_rate = 0.0
        elif st not in (ARMING, READY, LANDED, FLYING):
            sp = NULL_SETPOINT
        allowed = st in MOTORS_ALLOWED_STATES and not self.brownout
        want = allowed and sp.wants_thrust
        if want != self.motors_on:
            self._set_motors(want, sp.kind if want else f"setpoint {sp.kind}, state {st}")
        if want:
            self.latest_thrust_t = t
        self._control_and_physics(sp, dt)
        # --- estimator drift ---
        s = cfg.drift_sigma * math.sqrt(dt)
        if s > 0.0:
            g = self._rng.gauss
            e = self.est_err
            e[0] += g(0.0, s)
            e[1] += g(0.0, s)
            e[2] += g(0.0, s)
        if cfg.yaw_drift_sigma > 0.0:
            self.yaw_err += self._rng.gauss(0.0, cfg.yaw_drift_sigma * math.sqrt(dt))
        # --- tumble check (tilted > 1 s) ---
        if self.tilted:
            if self.tumble_start is None:
                self.tumble_start = t
            if not self.tumbled and t - self.tumble_start > cfg.tumble_tilt_s:
                self.tumbled = True
                self.emit("tumbled")
        else:
            self.tumble_start = None
            self.tumbled = False

    def _control_and_physics(self, sp: Setpoint, dt: float) -> None:
        cfg = self.cfg
        p, v = self.pos, self.vel
        e = self.est_err
        ex, ey, ez = p[0] + e[0], p[1] + e[1], p[2] + e[2]
        yaw_est = self.yaw + self.yaw_err
        on = self.motors_on and not self.tilted
        ax = ay = 0.0
        az = -G
        yaw_rate = 0.0
        if on:
            # Horizontal.
            vmax, amax = self.max_speed_xy, cfg.max_accel_xy
            if sp.mode_x != DISABLE:
                if sp.mode_x == ABS:
                    vcx = cfg.pos_gain * (sp.x - ex)
                    vcy = cfg.pos_gain * (sp.y - ey)
                    if sp.ff:
                        vcx += sp.vx
                        vcy += sp.vy
                    self.target[0], self.target[1] = sp.x, sp.y
                else:
                    vcx, vcy = sp.vx, sp.vy
                    if sp.body:
                        c, s = math.cos(math.radians(yaw_est)), math.sin(math.radians(yaw_est))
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
                theta = math.radians(_clip(-sp.pitch, -tmax, tmax))  # legacy pitch sign
                phi = math.radians(_clip(sp.roll, -tmax, tmax))
                bx, by = G * math.tan(theta), -G * math.tan(phi)
                c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
                ax, ay = c * bx - s * by, s * bx + c * by
            # Vertical.
            vzmax, azmax = self.max_speed_z, cfg.max_accel_z
            if sp.mode_z == ABS:
                vcz = cfg.pos_gain * (sp.z - ez)
                if sp.ff:
                    vcz += sp.vz
                vcz = _clip(vcz, -vzmax, vzmax)
                az = cfg.vel_gain * (vcz - v[2]) + (sp.az if sp.ff else 0.0)
                az = _clip(az, -azmax, azmax)
                self.target[2] = sp.z
            elif sp.mode_z == VEL:
                vcz = _clip(sp.vz, -vzmax, vzmax)
                az = _clip(cfg.vel_gain * (vcz - v[2]), -azmax, azmax)
            else:
                az = _clip(sp.thrust / cfg.hover_thrust * G - G, -G, azmax)
            # Yaw.
            if sp.mode_yaw == ABS:
                yaw_rate = _clip(
                    cfg.yaw_gain * _wrap180(sp.yaw - yaw_est), -cfg.max_yaw_rate, cfg.max_yaw_rate
                )
                self.target_yaw = sp.yaw
            elif sp.mode_yaw == VEL:
                yaw_rate = _clip(sp.yaw_rate, -cfg.max_yaw_rate, cfg.max_yaw_rate)
            self.thrust = _clip((az + G) / G * cfg.hover_thrust, 0.0, 65535.0)
            self.acc_cmd = [ax, ay, az]
            ax += self._trim[0]
            ay += self._trim[1]
        else:
            self.acc_cmd = [0.0, 0.0, -G]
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
        self.yaw = _wrap180(self.yaw + yaw_rate * dt)
        # Floor.
        if p[2] <= 0.0:
            if self.airborne or v[2] < 0.0:
                impact = -v[2]
                p[2] = 0.0
                v[2] = 0.0
                if self.airborne:
                    self.airborne = False
                    flew = self._max_z_air > 0.02
                    self._max_z_air = 0.0
                    if impact > cfg.crash_speed:
                        self.tilted = True
                        self.emit("crashed", impact_speed=round(impact, 3), motors=self.motors_on)
                    elif flew:
                        self.emit("landed", impact_speed=round(impact, 3), motors=self.motors_on)
            p[2] = 0.0
            if v[2] <= 0.0:
                v[0] = v[1] = 0.0
                v[2] = 0.0
        else:
            self.airborne = True
            if p[2] > self._max_z_air:
                self._max_z_air = p[2]
        # Attitude shown: the tilt the commanded acceleration needs (level on the ground).
        if on and self.airborne:
            c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
            cax, cay, caz = self.acc_cmd
            bx, by = c * cax + s * cay, -s * cax + c * cay
            up = max(caz + G, 0.5)
            self.pitch = math.degrees(math.atan2(bx, up))
            self.roll = math.degrees(math.atan2(-by, up))
        elif self.tilted:
            self.roll, self.pitch = 90.0, 0.0
        else:
            self.roll = self.pitch = 0.0
        self._update_outputs()

    def _update_outputs(self) -> None:
        if self.tilted:
            self.acc_body = [0.0, 1.0, 0.0]
        elif self.airborne and not self.motors_on:
            self.acc_body = [0.0, 0.0, 0.0]  # free fall reads zero g
        else:
            self.acc_body = [0.0, 0.0, (self.acc_cmd[2] + G) / G if self.motors_on else 1.0]

    # ==================================================================== snapshot ====
    def snapshot(self) -> dict[str, Any]:
        """A plain-data view of the vehicle now (copies; safe to keep)."""
        return {
            "id": self.id,
            "t": self.t,
            "pos": list(self.pos),
            "vel": list(self.vel),
            "est_pos": self.est_pos,
            "yaw": self.yaw,
            "roll": self.roll,
            "pitch": self.pitch,
            "quat": list(self.quaternion),
            "motors": self.motors_on,
            "phase": self.phase,
            "supervisor": self.sup_state,
            "info": self.info_bitfield,
            "armed": self.armed,
            "locked": self.locked,
            "crashed": self.crashed,
            "tumbled": self.tumbled,
            "vbat": self.vbat,
            "soc": self.soc,
            "pm_state": self.pm_state,
            "hlc_state": self.hlc.state,
            "priority": self.priority,
        }
