"""What an agent expects of its peers (`agent.peers.PeerPredictions`): a fresh plan of a live
peer is flown; a peer whose drone the world marks down is a fixed obstacle, plans or not."""

import numpy as np

from agent.peers import PeerPredictions
from bus_schemas.messages import Array, DroneState, Plan, WorldState

H = 4


def state(cf2_alive: bool) -> WorldState:
    return WorldState(
        tick=10,
        t_s=1.0,
        stamp_ns=1,
        clock="free",
        mode="mocap",
        drones=[
            DroneState(id="cf1", position=(0.0, 0.0, 1.0), velocity=(0.0, 0.0, 0.0)),
            DroneState(
                id="cf2", position=(2.0, 3.0, 0.0), velocity=(0.0, 0.0, 0.0), alive=cf2_alive
            ),
        ],
    )


def plan() -> Plan:
    positions = np.array([[2.0 + k, 3.0, 1.5] for k in range(1, H + 1)])
    return Plan(
        agent_id="cf2",
        seq=1,
        tick=10,
        dt_s=0.1,
        actions=Array.of(np.zeros((H, 3))),
        positions=Array.of(positions),
        beta=1.0,
        prior_id="uniform",
        ibr_round=1,
    )


def test_a_peer_the_world_marks_down_is_a_fixed_obstacle_though_its_agent_plans_on():
    """A Crazyflie whose link is lost is not flown: its agent's plans (through the gap it was
    heading for) must not hold its peers back; its last pose does."""
    preds = PeerPredictions(["cf2"], H, fresh_ticks=5, reach_m=100.0, near_only=False)
    p = plan()
    up = preds.array(preds.positions_of(state(True)), {"cf2": p}, 10, {"cf1", "cf2"}, None)
    assert np.allclose(up[0, :, 0], [3.0, 4.0, 5.0, 6.0])  # its plan, flown
    down = preds.array(preds.positions_of(state(False)), {"cf2": p}, 10, {"cf1", "cf2"}, None)
    assert np.allclose(down[0], np.tile([2.0, 3.0, 0.0], (H, 1)))  # where it is, every step
    gone = preds.array(preds.positions_of(state(True)), {"cf2": p}, 10, {"cf1"}, None)
    assert np.allclose(gone[0], np.tile([2.0, 3.0, 0.0], (H, 1)))  # no token: the same
