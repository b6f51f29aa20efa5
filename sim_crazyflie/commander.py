"""The commander: which setpoint the controller follows, by priority.

Firmware: ``src/modules/src/commander.c`` (``commanderSetSetpoint``, ``commanderRelaxPriority``,
``commanderGetSetpoint``, the setpoint's timestamp that the supervisor's watchdog reads) with
the thrust lock of the legacy decoder, ``src/modules/src/crtp_commander_rpyt.c``.

A low-level CRTP setpoint has priority 2 and stops the high-level planner; the planner's
setpoints have priority 1 and are ignored until ``notify_setpoint_stop`` relaxes the priority
(``crtp_commander.c``), which also tells the planner the current state. The idle planner gives
a null setpoint (motors off) every step, which also keeps the setpoint fresh: no watchdog
under the high-level commander. The watchdog itself (0.5 s level out, 2 s shutdown) is the
supervisor's (`sim_crazyflie.supervisor`).
"""

from __future__ import annotations

from sim_crazyflie.crtp_commander_high_level import HighLevelCommander
from sim_crazyflie.setpoint import NULL_SETPOINT, Setpoint

# Commander priorities (commander.h)
PRIO_DISABLE, PRIO_HIGHLEVEL, PRIO_CRTP = 0, 1, 2


class Commander:
    """The setpoint that won, when it arrived, and its priority; fresh at every boot.

    ``sp_t`` [s] is the time of the last accepted setpoint (the firmware's
    ``setpoint->timestamp``).
    """

    def __init__(self, hlc: HighLevelCommander) -> None:
        self.hlc = hlc
        self.priority = PRIO_DISABLE
        self.sp: Setpoint = NULL_SETPOINT
        self.sp_t = 0.0
        self.rpyt_thrust_locked = True

    def set_setpoint(self, sp: Setpoint, priority: int, t: float) -> None:
        """commanderSetSetpoint: take ``sp`` unless a higher priority holds; a low-level
        setpoint stops the high-level planner so it forgets its plan."""
        if priority >= self.priority:
            self.sp = sp
            self.sp_t = t
            self.priority = priority
            if priority > PRIO_HIGHLEVEL:
                self.hlc.stop(0)

    def relax_priority(self, est_pos: list[float], est_vel: list[float], est_yaw: float) -> None:
        """commanderRelaxPriority: the planner's setpoints apply again, and its next plan
        starts from the state estimate given here (m, m/s, rad)."""
        self.hlc.tell_state(est_pos, est_vel, est_yaw)
        self.priority = PRIO_HIGHLEVEL

    def decode_rpyt(self, roll: float, pitch: float, yawrate: float, thrust: int) -> Setpoint:
        """The legacy commander packet's setpoint (crtp_commander_rpyt.c): angles in deg, yaw
        rate deg/s, raw thrust.

        Default firmware modes: roll/pitch absolute angles, yaw rate (sign inverted, as the
        legacy decoder does); thrust below 1000 is zero, capped at 60000, and locked to zero
        until a zero-thrust packet while the commander is disabled.
        """
        if self.priority == PRIO_DISABLE:
            self.rpyt_thrust_locked = True
        if thrust == 0:
            self.rpyt_thrust_locked = False
        th = 0.0 if (self.rpyt_thrust_locked or thrust < 1000) else float(min(thrust, 60000))
        return Setpoint.attitude_thrust(roll, pitch, -yawrate, th, "rpyt")
