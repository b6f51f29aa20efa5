"""Tests for real hardware: a Crazyflie 2.1 and a Crazyradio. Marked `hardware`, they never
run by default (conftest skips them); run with `pytest -m hardware --run-hardware` at the lab,
with IBR_CF_URI set, following the checklist in docs/deploy.md."""

import os

import pytest

from deploy.fleet import parse_fleet
from deploy.link import cflib_factory

pytestmark = pytest.mark.hardware


def test_a_real_crazyflie_connects_and_closes():
    uri = os.environ.get("IBR_CF_URI", "radio://0/80/2M/E7E7E7E701")
    fleet = parse_fleet(
        {
            "types": {"t": {}},
            "robots": {"cf1": {"uri": uri, "initial_position": [0, 0, 0], "type": "t"}},
        },
        "hw",
    )
    link = cflib_factory(fleet.drones[0], 5.0)
    try:
        link.arm(False)
    finally:
        link.close()
