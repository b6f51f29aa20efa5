"""A link lost for good in flight, through cflib's real driver and the simulated Crazyflie: the
drone is reported lost at once (cflib's ``connection_lost``), nothing flies it, its motors stop by
the firmware's e-stop watchdog as on hardware, and the other drone finishes its flight."""

import json
import time

import pytest

from deploy.link import DroneLink, cflib_factory
from tests.support.sitl import Flight, fly_in_thread


@pytest.fixture
def flight(bus):
    f = Flight(bus, "swap-gap")
    try:
        yield f
    finally:
        f.close()


def cut_link(flight: Flight, vid: str) -> None:
    """Close the vehicle's end of its link for good (a radio out of range, a dongle pulled):
    the vehicle flies on, deaf; cflib's driver hears the port gone and reports a link error.
    The simulator has no call for it, so this closes its socket under its lock."""
    flight.sim.call(lambda: flight.sim._slots[vid].sock.close())


def test_a_link_dropped_for_good_is_reported_lost_at_once_and_the_other_drone_finishes(flight):
    lost_at: dict[str, float] = {}

    class Watched(DroneLink):  # the real link, with the instant cflib reported it lost
        def watch(self, on_lost):
            def noted(name: str, why: str) -> None:
                lost_at.setdefault(name, time.monotonic())
                on_lost(name, why)

            super().watch(noted)

    def factory(cfg, timeout_s):
        link = cflib_factory(cfg, timeout_s)
        link.__class__ = Watched
        return link

    thread, stop, out = fly_in_thread(flight, factory)
    try:
        flight.wait_airborne()
        t_cut, t_cut_ns = time.monotonic(), time.time_ns()
        cut_link(flight, "cf1")
        off = flight.sim.wait_event("motors-off", "cf1", timeout=5.0, since_ns=t_cut_ns)
        assert off is not None, flight.logs()
        watchdog = flight.sim.wait_event("estop-watchdog", "cf1", timeout=0.1, since_ns=t_cut_ns)
        assert watchdog is not None, "the firmware's watchdog, not a command, stopped it"
        assert 0.8 <= (off["t_ns"] - t_cut_ns) / 1e9 <= 2.0, off
        assert "cf1" in lost_at and lost_at["cf1"] - t_cut < 1.0, (lost_at, t_cut)
        assert "cf2" not in lost_at
        snap = flight.sim.snapshot()
        assert snap["cf2"]["motors"] and snap["cf2"]["pos"][2] > 1.0, "cf2 flies on"
        thread.join(timeout=120)  # the world ends at cf2's goal: cf1 is not waited for
        assert not thread.is_alive(), flight.logs()
    finally:
        stop.set()
        thread.join(timeout=30)
    assert out["code"] == 0
    summary = json.loads((flight.tmp / "flight.json").read_text())["drones"]
    assert summary["cf1"]["final_phase"] == "lost", summary["cf1"]
    assert summary["cf1"]["reason"].startswith("link lost while flying"), summary["cf1"]
    assert summary["cf2"]["final_phase"] == "landed" and summary["cf2"]["error"] == ""
    assert summary["cf2"]["extpos_rate_hz"] >= 50, summary["cf2"]
    # cf2 reached its goal: cf1's agent plans on, but its drone is down, a fixed obstacle
    record = json.loads((flight.tmp / "run.json").read_text())
    assert record["reason"] == "all drones at their goals", record["reason"]
    assert record["reached_step"][record["ids"].index("cf2")] >= 0
