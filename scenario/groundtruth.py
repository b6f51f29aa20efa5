"""Ground truth for simulated flights: clearance, collisions and the per-agent run metrics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agent.planner.geometry import Obstacles, bounds_distance, obstacle_distance
from agent.planner.utility import UtilityWeights, step_rewards


@dataclass(frozen=True)
class World:
    """The static world and the drones' physical size.

    Attributes:
        obstacles: spheres, boxes and bounds.
        drone_radius_m: each drone is a sphere of this radius for ground truth [m].
    """

    obstacles: Obstacles
    drone_radius_m: float

    def clearances(self, positions: np.ndarray) -> np.ndarray:
        """Smallest surface-to-surface distance of each drone to anything [m].

        Anything is an obstacle, a wall of the bounds, or another drone. Negative means contact.

        Args:
            positions: (N, 3) drone centres [m].

        Returns:
            (N,) clearance [m].
        """
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        r = self.drone_radius_m
        c = np.minimum(obstacle_distance(p, self.obstacles), bounds_distance(p, self.obstacles)) - r
        if len(p) > 1:
            d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1) - 2 * r
            np.fill_diagonal(d, np.inf)
            c = np.minimum(c, d.min(axis=1))
        return c

    def collisions(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool: which drones touch something (clearance < 0)."""
        return self.clearances(positions) < 0.0


@dataclass(frozen=True)
class TrajectoryMetrics:
    """Ground-truth metrics of an executed trajectory, per agent.

    Attributes:
        collision_steps: (N,) number of executed steps in contact with anything.
        min_clearance_m: (N,) smallest clearance over the run [m].
        final_distance_m: (N,) distance to the goal at the end [m].
    """

    collision_steps: np.ndarray
    min_clearance_m: np.ndarray
    final_distance_m: np.ndarray


def evaluate_trajectory(
    world: World, positions: np.ndarray, goals: np.ndarray, airborne: np.ndarray | None = None
) -> TrajectoryMetrics:
    """Metrics of a (T+1, N, 3) executed trajectory (the start row included) [m].

    ``airborne``, (T+1, N) bool, limits the clearance and collision counts to the rows where
    each drone flew: a real drone resting on the floor before take-off or after landing
    touches the floor of the bounds without being in a collision. A drone that never flew has
    no clearance (NaN) and no collision steps.
    """
    pos = np.asarray(positions, dtype=np.float64)
    clear = np.array([world.clearances(p) for p in pos])  # (T+1, N)
    if airborne is not None:
        clear = np.where(np.asarray(airborne, dtype=bool), clear, np.inf)
    lowest = clear.min(axis=0)
    return TrajectoryMetrics(
        collision_steps=(clear[1:] < 0).sum(axis=0),
        min_clearance_m=np.where(np.isfinite(lowest), lowest, np.nan),
        final_distance_m=np.linalg.norm(pos[-1] - goals, axis=1),
    )


def executed_utilities(
    positions: np.ndarray,
    goals: np.ndarray,
    obstacles: Obstacles,
    weights: UtilityWeights,
    agents: Sequence[int] | None = None,
) -> np.ndarray:
    """J of each agent: its step rewards (the planner's, Eq. 1) summed over the executed steps,
    with the other agents' executed positions as peers.

    Args:
        positions: (T+1, N, 3) executed trajectory, the start row included [m].
        goals: (N, 3) [m]. agents: which agents to score (default all).

    Returns:
        (len(agents),) utilities.
    """
    pos = np.asarray(positions, dtype=np.float64)[1:]  # (T, N, 3): the start is not a step
    idx = range(pos.shape[1]) if agents is None else agents
    J = []
    for i in idx:
        peers = np.ascontiguousarray(np.delete(pos, i, axis=1).transpose(1, 0, 2))
        J.append(step_rewards(pos[:, i], goals[i], obstacles, weights, peers).sum())
    return np.array(J)
