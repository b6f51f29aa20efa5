"""A fleet file's firmware parameters, checked against the drone's own parameter table over
cflib's real udp:// driver to a simulated Crazyflie, before anything flies."""

import time

import pytest

from deploy.fleet import parse_fleet
from deploy.link import LinkError, cflib_factory
from sim_crazyflie import SimFleet, VehicleSpec
from tests.support.ports import free_udp_port


@pytest.fixture
def vehicle():
    port = free_udp_port()
    fleet = SimFleet([VehicleSpec("cf1", port, (1.0, 1.0, 0.0))]).start()
    yield fleet, port
    fleet.stop()


def drone(port, params):
    groups = {}
    for name, value in params.items():
        group, _, key = name.partition(".")
        groups.setdefault(group, {})[key] = value
    return parse_fleet(
        {
            "types": {"t": {"firmware_params": groups}},
            "robots": {
                "cf1": {
                    "uri": f"udp://127.0.0.1:{port}",
                    "initial_position": [1, 1, 0],
                    "type": "t",
                }
            },
        },
        "test",
    ).drones[0]


def test_parameters_are_written_as_the_firmware_types_them(vehicle):
    sim, port = vehicle
    import cflib.crtp  # the deploy extra

    cflib.crtp.init_drivers()
    link = cflib_factory(drone(port, {"stabilizer.estimator": 2.0, "kalman.pNAcc_xy": 0.7}), 5.0)
    try:
        assert link.param_types["stabilizer.estimator"] == "<B"
        link.apply_params()  # 2.0 goes as "2" to a uint8; cflib would refuse "2.0"
        time.sleep(0.3)
        written = {e["name"]: e["value"] for e in sim.events("cf1", "param")}
        assert written["stabilizer.estimator"] == 2
        assert written["kalman.pNAcc_xy"] == pytest.approx(0.7)
    finally:
        link.close()


def test_names_the_firmware_does_not_have_stop_the_drone_before_take_off(vehicle):
    _, port = vehicle
    with pytest.raises(LinkError, match=r"cf1 .*not in its parameter table: kalman\.pNAcc_typo"):
        cflib_factory(drone(port, {"kalman.pNAcc_typo": 0.5, "kalman.pNAcc_xy": 0.5}), 5.0)
    with pytest.raises(LinkError, match=r"stabilizer\.estimator is an integer .*got 1\.5"):
        cflib_factory(drone(port, {"stabilizer.estimator": 1.5}), 5.0)
