"""The supervisor's states and their transitions: a pure table.

Firmware: ``src/modules/src/supervisor_state_machine.c`` (``supervisorStateUpdate`` over one
transition list per state). As there, each state lists its transitions in order and the first
whose condition holds wins; without one the state stays. The conditions are computed by the
supervisor (`sim_crazyflie.supervisor`) from what it saw this step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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


@dataclass(frozen=True, slots=True)
class Conditions:
    """The condition bits of one supervisor update (supervisor_state_machine.h
    ``supervisorConditionBits_t``), as booleans."""

    armed: bool
    is_flying: bool
    is_tumbled: bool
    commander_wdt_warning: bool
    commander_wdt_timeout: bool
    emergency_stop: bool
    is_crashed: bool
    preflight_timeout: bool
    landing_timeout: bool


Rule = tuple[str, Callable[[Conditions], bool]]


def _always(c: Conditions) -> bool:
    return True


def _estop(c: Conditions) -> bool:
    return c.emergency_stop


TRANSITIONS: dict[str, tuple[Rule, ...]] = {
    NOT_INIT: ((NOT_PASSED, _always),),
    NOT_PASSED: (
        (FREE_FALL, _estop),
        (PASSED, lambda c: not c.is_tumbled),
    ),
    PASSED: (
        (FREE_FALL, _estop),
        (NOT_PASSED, lambda c: c.is_tumbled),
        (ARMING, lambda c: c.armed),
    ),
    ARMING: (
        (FREE_FALL, _estop),
        (NOT_PASSED, lambda c: c.is_tumbled or not c.armed),
        (READY, _always),
    ),
    READY: (
        (FREE_FALL, _estop),
        (NOT_PASSED, lambda c: c.is_tumbled or c.preflight_timeout or not c.armed),
        (FLYING, lambda c: c.is_flying),
    ),
    FLYING: (
        (FREE_FALL, lambda c: c.commander_wdt_timeout or c.emergency_stop),
        (CRASHED, lambda c: c.is_tumbled),
        (RESET, lambda c: not c.armed),
        (LEVEL_OUT, lambda c: c.commander_wdt_warning),
        (LANDED, lambda c: not c.is_flying),
    ),
    LANDED: (
        (RESET, lambda c: c.landing_timeout or not c.armed),
        (FLYING, lambda c: c.is_flying),
    ),
    RESET: ((NOT_PASSED, _always),),
    LEVEL_OUT: (
        (FREE_FALL, lambda c: c.commander_wdt_timeout or c.is_tumbled or c.emergency_stop),
        (FLYING, lambda c: not c.commander_wdt_warning),
    ),
    FREE_FALL: ((LOCKED, _always),),
    LOCKED: (),
    CRASHED: (
        (NOT_PASSED, lambda c: not c.is_crashed and not c.is_tumbled),
        (LOCKED, _estop),
    ),
}


def next_state(state: str, conditions: Conditions) -> str:
    """The state after ``state`` under ``conditions`` (supervisorStateUpdate)."""
    for new, holds in TRANSITIONS[state]:
        if holds(conditions):
            return new
    return state
