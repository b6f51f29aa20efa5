"""Static geometry the planner and the world share: spheres, axis-aligned boxes and bounds.

All coordinates are in the world frame, in metres. The arrays are float64 and C-contiguous
so that the compiled kernels can read them without a copy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Obstacles:
    """The static part of a world.

    Attributes:
        spheres: (S, 4) float64, rows ``[cx, cy, cz, radius]`` [m].
        boxes: (B, 6) float64, rows ``[xmin, ymin, zmin, xmax, ymax, zmax]`` [m].
        bounds: (6,) float64, ``[xmin, ymin, zmin, xmax, ymax, zmax]`` of the flyable volume [m].
    """

    spheres: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    bounds: np.ndarray = field(default_factory=lambda: np.array([-1e3, -1e3, -1e3, 1e3, 1e3, 1e3]))

    def __post_init__(self) -> None:
        spheres = np.asarray(self.spheres, dtype=np.float64).reshape(-1, 4)
        boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 6)
        bounds = np.asarray(self.bounds, dtype=np.float64).reshape(6)
        if np.any(spheres[:, 3] <= 0):
            raise ValueError("Obstacles: every sphere radius must be > 0")
        if np.any(boxes[:, 3:] <= boxes[:, :3]):
            raise ValueError("Obstacles: every box needs max > min on each axis")
        if np.any(bounds[3:] <= bounds[:3]):
            raise ValueError("Obstacles: bounds need max > min on each axis")
        object.__setattr__(self, "spheres", _readonly(spheres))
        object.__setattr__(self, "boxes", _readonly(boxes))
        object.__setattr__(self, "bounds", _readonly(bounds))


def obstacle_distance(points: np.ndarray, obstacles: Obstacles) -> np.ndarray:
    """Signed distance from each point to the nearest obstacle surface (spheres and boxes).

    Args:
        points: (..., 3) positions [m].

    Returns:
        (...) distance [m]; negative inside an obstacle, ``+inf`` when there are none.
    """
    p = np.asarray(points, dtype=np.float64)
    best = np.full(p.shape[:-1], np.inf)
    for cx, cy, cz, r in obstacles.spheres:
        d = np.linalg.norm(p - np.array([cx, cy, cz]), axis=-1) - r
        best = np.minimum(best, d)
    for box in obstacles.boxes:
        lo, hi = box[:3], box[3:]
        outside = np.maximum(np.maximum(lo - p, p - hi), 0.0)
        d_out = np.linalg.norm(outside, axis=-1)
        d_in = np.min(np.minimum(p - lo, hi - p), axis=-1)
        best = np.minimum(best, np.where(d_out > 0.0, d_out, -d_in))
    return best


def bounds_distance(points: np.ndarray, obstacles: Obstacles) -> np.ndarray:
    """Distance from each point to the nearest wall of the bounds [m]; negative outside."""
    p = np.asarray(points, dtype=np.float64)
    lo, hi = obstacles.bounds[:3], obstacles.bounds[3:]
    return np.min(np.minimum(p - lo, hi - p), axis=-1)
