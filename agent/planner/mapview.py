"""The planner's view of the world map: the map message turned into the core's types.

It reads the map's fields and needs nothing of the bus: the contract's `WorldMap` is named for
the reader and the type checker only, so the core stays free of the wire (docs/architecture.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from agent.planner.dynamics import Limits
from agent.planner.geometry import Obstacles
from agent.planner.utility import UtilityWeights

if TYPE_CHECKING:  # the annotation only; the core does not load the contract
    from bus_schemas.messages import WorldMap


def map_obstacles(m: WorldMap) -> Obstacles:
    """The spheres, boxes and bounds of ``m``."""
    return Obstacles(
        spheres=np.array(m.spheres).reshape(-1, 4),
        boxes=np.array(m.boxes).reshape(-1, 6),
        bounds=np.array(m.bounds),
    )


def map_limits(m: WorldMap) -> Limits:
    """The dynamics' step and speed limits of ``m``."""
    return Limits(dt_s=m.dt_s, speed_min_mps=m.speed_min_mps, speed_max_mps=m.speed_max_mps)


def map_weights(m: WorldMap) -> UtilityWeights:
    """The reward weights of ``m``."""
    return UtilityWeights(
        goal_weight=m.goal_weight,
        collision_weight=m.collision_weight,
        safety_radius_m=m.safety_radius_m,
        separation_m=m.separation_m,
    )


def reach_m(m: WorldMap) -> float:
    """How far another drone can be and still matter within one horizon [m]: both may close in
    at full speed for H steps, plus the separation the reward keeps and a margin."""
    return 2.0 * m.horizon_steps * m.dt_s * m.speed_max_mps + m.separation_m + 0.5
