"""Fixtures for the coordinator's tests."""

import pytest


@pytest.fixture
def run(bus):
    """A live two-drone swap-gap run that goes on after the drones arrive: the world and both
    agents planning."""
    bus.world("swap-gap", "--steps", "100000", "--no-stop-at-goal")
    bus.agent("cf1", "swap-gap", "--max-rate-hz", "20")
    bus.agent("cf2", "swap-gap", "--max-rate-hz", "20")
    bus.wait_status(
        lambda s: {"cf1", "cf2"} <= set(s) and all(st.plan_seq > 3 for st in s.values())
    )
    return bus
