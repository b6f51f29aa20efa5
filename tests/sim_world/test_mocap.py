"""The world in mocap mode on a live bus: poses relayed from motioncapture's mock backend."""

import numpy as np

from bus_schemas import keys
from bus_schemas.messages import WorldState, decode


def test_the_world_relays_motion_capture_poses(bus):
    bodies = "cf1(1.5,3.0,1.2,0,0,0,1);cf2(6.5,3.0,0.8,0,0,0,1)"
    states = []
    bus.router.declare_subscriber(
        keys.WORLD_STATE, lambda s: states.append(decode(s.payload.to_bytes(), WorldState, key="k"))
    )
    bus.world(
        "swap-gap",
        "--world-mode",
        "mocap",
        "--mocap-type",
        "mock",
        "--mocap-host",
        bodies,
        "--start-timeout-s",
        "0.5",
        "--steps",
        "10",
    )
    assert bus.procs["world"].wait(timeout=60) == 0, bus.logs()
    late = [s for s in states if s.tick >= 2]
    assert late and all(s.mode == "mocap" for s in late)
    pos = {d.id: d.position for d in late[-1].drones}
    assert set(pos) == {"cf1", "cf2"}  # the library reports float32 positions
    np.testing.assert_allclose(pos["cf1"], (1.5, 3.0, 1.2), atol=1e-6)
    np.testing.assert_allclose(pos["cf2"], (6.5, 3.0, 0.8), atol=1e-6)
    assert all(d.tracked for d in late[-1].drones)
