"""What an agent expects its peers to do: each one's positions over the horizon, the (P, H, 3)
the collision cost of its update reads (the other agents of Algorithm 1).

A peer that is alive and has a fresh plan flies that plan, shifted by its age; any other is a
fixed obstacle at its last known position. Alive means both: its agent's token is on the bus,
and the world's state does not mark its drone down (``DroneState.alive``: a Crazyflie whose link
is lost is not flown, though its agent may still publish plans it will never fly).
"""

from __future__ import annotations

import numpy as np

from agent.planner.episode import plan_at_age
from bus_schemas.messages import Plan, WorldState


class PeerPredictions:
    """The peers' predicted positions, in map order, from the world state and their plans.

    The free clock replans many times per world state and per plan: each state's positions are
    converted once (`positions_of`) and each plan decoded once.
    """

    def __init__(
        self, peers: list[str], horizon: int, fresh_ticks: int, reach_m: float, near_only: bool
    ) -> None:
        """``peers``: their ids in map order; ``fresh_ticks``: the oldest plan that counts [ticks]
        (the world executes a plan this fresh); ``reach_m``: how far a peer can be and still
        matter within the horizon; ``near_only``: only the peers within reach count (the free
        clock)."""
        self.peers, self.H, self.fresh_ticks = peers, horizon, fresh_ticks
        self.reach_m, self.near_only = reach_m, near_only
        self._positions: tuple | None = None  # (state, positions by id, ids, (N, 3), down)
        self._decoded: dict[str, tuple[Plan, np.ndarray]] = {}

    def positions_of(self, st: WorldState) -> dict[str, np.ndarray]:
        """Every drone's (3,) position [m] in ``st``, by id."""
        cached = self._positions
        if cached is not None and cached[0] is st:
            return cached[1]
        ids = [d.id for d in st.drones]
        P = np.array([d.position for d in st.drones], dtype=np.float64).reshape(-1, 3)
        pos = dict(zip(ids, P, strict=True))
        down = frozenset(d.id for d in st.drones if not d.alive)
        self._positions = (st, pos, ids, P, down)
        return pos

    def array(
        self,
        st_pos: dict[str, np.ndarray],
        plans: dict[str, Plan],
        tick: int,
        alive: set[str],
        position: np.ndarray | None,
    ) -> np.ndarray:
        """(P, H, 3) predictions [m] in map order at ``tick``: fresh plans shifted by age, else a
        fixed obstacle at the peer's position in ``st_pos``. A peer counts as ``alive`` only if
        the world state `positions_of` converted last does not mark it down.

        With ``near_only`` and this drone's ``position``, only the peers that can reach it within
        the horizon count (`_in_reach`): a peer farther away adds no cost to any sample, and
        leaving it out saves the kernel the work.
        """
        peers = self.peers
        if self._positions is not None:
            alive = alive - self._positions[4]
        if self.near_only and position is not None:
            peers = self._in_reach(position)
        out = np.empty((len(peers), self.H, 3))
        for j, peer in enumerate(peers):
            p = plans.get(peer) if peer in alive else None
            age = tick - p.tick if p is not None else -1
            if p is not None and 0 <= age <= self.fresh_ticks:
                out[j] = plan_at_age(self._decoded_positions(peer, p), age)
            else:
                out[j] = st_pos.get(peer, np.full(3, 1e6))
        return np.ascontiguousarray(out) if peers else np.zeros((0, self.H, 3))

    def _in_reach(self, position: np.ndarray) -> list[str]:
        """The peers that can reach ``position`` within the horizon (`reach_m`) by the positions
        of the world state `positions_of` converted last, in map order; a peer the state does
        not hold counts."""
        _, st_pos, ids, P, _ = self._positions
        near = np.flatnonzero(np.linalg.norm(P - position, axis=1) <= self.reach_m)
        close = {ids[i] for i in near}
        return [p for p in self.peers if p in close or p not in st_pos]

    def _decoded_positions(self, peer: str, plan: Plan) -> np.ndarray:
        """A peer's predicted (H, 3) positions, decoded once per plan received."""
        cached = self._decoded.get(peer)
        if cached is not None and cached[0] is plan:
            return cached[1]
        pos = plan.positions.to_numpy("positions", (self.H, 3))
        self._decoded[peer] = (plan, pos)
        return pos
