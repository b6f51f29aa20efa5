"""The supervisor's transition table on its own: first matching rule wins, as in the firmware."""

from __future__ import annotations

import dataclasses

import pytest

from sim_crazyflie.supervisor_state_machine import (
    ARMING,
    CRASHED,
    FLYING,
    FREE_FALL,
    LANDED,
    LEVEL_OUT,
    LOCKED,
    NOT_INIT,
    NOT_PASSED,
    PASSED,
    READY,
    RESET,
    TRANSITIONS,
    Conditions,
    next_state,
)

QUIET = Conditions(
    armed=True,
    is_flying=True,
    is_tumbled=False,
    commander_wdt_warning=False,
    commander_wdt_timeout=False,
    emergency_stop=False,
    is_crashed=False,
    preflight_timeout=False,
    landing_timeout=False,
)


def cond(**changes: bool) -> Conditions:
    return dataclasses.replace(QUIET, **changes)


def test_every_state_has_its_rules_and_every_rule_a_known_state():
    states = set(TRANSITIONS)
    assert len(states) == 12
    assert all(new in states for rules in TRANSITIONS.values() for new, _ in rules)


@pytest.mark.parametrize(
    ("state", "conditions", "expected"),
    [
        (NOT_INIT, QUIET, NOT_PASSED),
        (NOT_PASSED, cond(is_tumbled=True), NOT_PASSED),
        (PASSED, QUIET, ARMING),
        (ARMING, QUIET, READY),
        (READY, cond(is_flying=False), READY),
        (READY, cond(preflight_timeout=True), NOT_PASSED),
        (READY, QUIET, FLYING),
        (FLYING, QUIET, FLYING),
        (FLYING, cond(commander_wdt_warning=True), LEVEL_OUT),
        (FLYING, cond(is_flying=False), LANDED),
        # First match wins: an emergency stop before a tumble, a tumble before disarming.
        (FLYING, cond(emergency_stop=True, is_tumbled=True), FREE_FALL),
        (FLYING, cond(is_tumbled=True, armed=False), CRASHED),
        (LEVEL_OUT, QUIET, FLYING),
        (LEVEL_OUT, cond(commander_wdt_warning=True, commander_wdt_timeout=True), FREE_FALL),
        (LANDED, cond(is_flying=False, landing_timeout=True), RESET),
        (RESET, QUIET, NOT_PASSED),
        (FREE_FALL, QUIET, LOCKED),
        (LOCKED, cond(armed=False, emergency_stop=True), LOCKED),  # only a reboot leaves it
        (CRASHED, cond(is_crashed=True), CRASHED),
        (CRASHED, QUIET, NOT_PASSED),  # recovered and upright
    ],
)
def test_transitions(state, conditions, expected):
    assert next_state(state, conditions) == expected
