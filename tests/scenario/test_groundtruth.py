import numpy as np
import pytest

from agent.planner import Obstacles
from scenario import World, evaluate_trajectory

WORLD = World(
    Obstacles(spheres=[[5, 5, 2, 1.0]], boxes=[[0, 0, 0, 1, 1, 1]], bounds=[0, 0, 0, 10, 10, 4]),
    0.1,
)


def test_clearance_to_spheres_boxes_bounds_and_drones():
    p = np.array([[5, 5, 3.5], [2, 2, 2], [8, 8, 2], [8.15, 8, 2]])
    c = WORLD.clearances(p)
    assert c[0] == pytest.approx(0.4)  # 0.5 m to the sphere, 0.5 to the ceiling, minus radius
    assert c[1] == pytest.approx(np.sqrt(3) - 0.1)  # to the box corner (1, 1, 1)
    assert c[2] == pytest.approx(c[3]) == pytest.approx(0.15 - 0.2)
    np.testing.assert_array_equal(WORLD.collisions(p), [False, False, True, True])


def test_inside_obstacles_is_negative():
    c = WORLD.clearances(np.array([[5, 5, 2], [0.5, 0.5, 0.5]]))
    assert c[0] == pytest.approx(-1.1) and c[1] == pytest.approx(-0.6)


def test_trajectory_metrics_count_collision_steps():
    traj = np.array([[[3, 5, 2]], [[3.95, 5, 2]], [[4.5, 5, 2]], [[3, 5, 2]]])
    m = evaluate_trajectory(WORLD, traj, np.array([[3, 5, 2]]))
    assert m.collision_steps[0] == 2
    assert m.min_clearance_m[0] == pytest.approx(-0.6)
    assert m.final_distance_m[0] == 0
