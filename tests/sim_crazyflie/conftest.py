"""Fixtures for the simulator's tests: fleets on free loopback ports and cflib links to them."""

from __future__ import annotations

import threading

import pytest

from sim_crazyflie import SimFleet, VehicleSpec
from tests.support.ports import free_udp_port


@pytest.fixture
def make_fleet():
    """``make_fleet(positions, **SimFleet kwargs)`` -> a started fleet on free ports; stopped
    at teardown. Vehicles are named cf1, cf2, ..."""
    made: list[SimFleet] = []

    def make(positions=((0.0, 0.0, 0.0),), **kw) -> SimFleet:
        specs = [
            VehicleSpec(f"cf{i + 1}", free_udp_port(), tuple(p)) for i, p in enumerate(positions)
        ]
        fleet = SimFleet(specs, **kw).start()
        made.append(fleet)
        return fleet

    yield make
    for f in made:
        errors = list(f.errors)
        f.stop()
        assert not errors, "the simulator thread reported errors:\n" + "\n".join(errors)


@pytest.fixture(scope="session")
def cflib_drivers():
    import cflib.crtp  # the deploy extra: the socket-free tests run without it

    cflib.crtp.init_drivers()


@pytest.fixture
def connect(cflib_drivers):
    """``connect(uri)`` -> an open, fully connected (params read) SyncCrazyflie; closed at
    teardown. Fails instead of hanging if the link does not open within 10 s."""
    from cflib.crazyflie import Crazyflie  # the deploy extra, as above
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    opened = []

    def open_one(uri: str, timeout: float = 10.0):
        scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None))
        err: list[BaseException] = []

        def run():
            try:
                scf.open_link()
            except Exception as e:  # cflib raises plain Exception
                err.append(e)

        t = threading.Thread(target=run, daemon=True)
        t.start()
        t.join(timeout)
        assert not t.is_alive(), f"open_link to {uri} did not return within {timeout} s"
        assert not err, f"open_link failed: {err}"
        assert scf.is_link_open()
        opened.append(scf)
        done = threading.Event()
        scf.cf.fully_connected.add_callback(lambda _uri: done.set())
        assert scf.is_params_updated() or done.wait(timeout), "params were not all read"
        return scf

    yield open_one
    # cflib's close_link waits ~1 s for its reader threads' timeouts: close in the background.
    for scf in opened:
        if scf.is_link_open():
            threading.Thread(target=scf.close_link, daemon=True).start()
