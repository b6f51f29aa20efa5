"""The world process on a live bus: what it does when an agent dies."""

import numpy as np


def test_a_killed_agent_is_seen_to_vanish_held_by_the_world_and_reported(bus):
    bus.world("passage", "--steps", "60")
    for a in ("cf1", "cf2", "cf3", "cf4", "cf5"):
        bus.agent(a, "passage", "--samples", "100", "--max-rate-hz", "20")
    bus.wait_status(lambda s: len(s) == 5 and all(st.tick >= 8 for st in s.values()), timeout=90)
    bus.procs["cf3"].kill()
    snap = bus.wait_status(
        lambda s: all("cf3" not in s[a].peers_alive for a in ("cf1", "cf2", "cf4", "cf5")),
        timeout=5,
    )
    assert all(
        set(snap[a].peers_alive) == {"cf1", "cf2", "cf4", "cf5"} - {a}
        for a in ("cf1", "cf2", "cf4", "cf5")
    )
    assert bus.procs["world"].wait(timeout=60) == 0, bus.logs()
    rec = bus.read_record()
    lost = rec["lost_at_step"]["cf3"]
    pos = np.array(rec["positions"])
    held = pos[lost + 1 :, 2]
    assert np.allclose(held, held[0]), "the world holds the lost agent's drone"
    # The others kept clear of it: nobody came within the drones' contact distance.
    others = pos[lost + 1 :, [0, 1, 3, 4]]
    gaps = np.linalg.norm(others - held[:, None, :], axis=-1)
    assert gaps.min() > 2 * 0.07
    assert rec["reason"] == "60 steps"
