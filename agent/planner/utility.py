"""Per-step reward R and trajectory utility U (paper Eq. 1), in a compiled and a reference form.

The reward of step k is evaluated at the position the step reaches, ``p[k+1]``:

    R = - goal_weight * ||p - g||
        - collision_weight * ( sum over spheres, boxes and peers of phi
                               + 1 if p is closer than safety_radius_m to the bounds )

``phi`` is 0 outside a safety zone and ``1 + (R0^2 - d^2) / R0^2`` inside it, where ``d`` is the
distance to the sphere centre (zone radius ``R0 = radius + safety_radius_m``), to the box
(``R0 = safety_radius_m``; inside the box ``d = 0``) or to the peer's predicted position at the
same step (``R0 = separation_m``). So a step in a zone costs between one and two
``collision_weight`` and the cost still rises with depth, which gives the importance weights a
direction even when every sample touches an obstacle.

Why these weights: ``beta`` multiplies U in ``exp(beta * U)`` (Eq. 5), so the scale of U decides
what a given beta means. With ``dt = 0.2 s``, ``H = 20`` and uniform perturbations of up to
1 m/s, samples end a few tenths of a metre apart on average, so with ``goal_weight = 10`` the
utilities of D samples differ by tens of units: the paper's ``beta = 0.03`` to ``0.1`` then gives
log-weight spreads of about 1 to 5 nats, neither uniform weights nor a single winner. One step in a
safety zone costs 200 to 400, i.e. 6 to 12 nats at ``beta = 0.03``: collisions are strongly but
not infinitely penalised, so a team in a tight spot still ranks its samples. docs/planner.md has
the derivation and the measured effective sample sizes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from agent.planner.geometry import Obstacles


@dataclass(frozen=True)
class UtilityWeights:
    """Weights and radii of the per-step reward.

    Attributes:
        goal_weight: cost per metre of distance to the goal, per step.
        collision_weight: cost per step and per violated safety zone.
        safety_radius_m: clearance kept from obstacle surfaces and from the bounds [m].
        separation_m: centre-to-centre distance kept from every peer [m].
    """

    goal_weight: float = 10.0
    collision_weight: float = 200.0
    safety_radius_m: float = 0.25
    separation_m: float = 0.5

    def __post_init__(self) -> None:
        for name in ("goal_weight", "collision_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"UtilityWeights: {name} must be >= 0, got {getattr(self, name)}")
        for name in ("safety_radius_m", "separation_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"UtilityWeights: {name} must be > 0, got {getattr(self, name)}")


NO_PEERS = np.zeros((0, 0, 3))


def step_rewards(
    positions: np.ndarray,
    goal: np.ndarray,
    obstacles: Obstacles,
    weights: UtilityWeights,
    peers: np.ndarray = NO_PEERS,
) -> np.ndarray:
    """Reference (NumPy) per-step rewards; the compiled kernels must agree with it.

    Args:
        positions: (..., H, 3) positions reached by each step [m].
        goal: (3,) goal [m].
        peers: (P, H, 3) peers' predicted positions at the same steps [m], or (0, 0, 3).

    Returns:
        (..., H) rewards.
    """
    p = np.asarray(positions, dtype=np.float64)
    r = -weights.goal_weight * np.linalg.norm(p - goal, axis=-1)
    penalty = np.zeros(p.shape[:-1])
    rs2 = weights.safety_radius_m**2
    for cx, cy, cz, rad in obstacles.spheres:
        R2 = (rad + weights.safety_radius_m) ** 2
        d2 = np.sum((p - np.array([cx, cy, cz])) ** 2, axis=-1)
        penalty += np.where(d2 < R2, 1.0 + (R2 - d2) / R2, 0.0)
    for box in obstacles.boxes:
        out = np.maximum(np.maximum(box[:3] - p, p - box[3:]), 0.0)
        d2 = np.sum(out**2, axis=-1)
        penalty += np.where(d2 < rs2, 1.0 + (rs2 - d2) / rs2, 0.0)
    lo = obstacles.bounds[:3] + weights.safety_radius_m
    hi = obstacles.bounds[3:] - weights.safety_radius_m
    penalty += np.any((p < lo) | (p > hi), axis=-1)
    S2 = weights.separation_m**2
    for peer in np.asarray(peers, dtype=np.float64):
        d2 = np.sum((p - peer) ** 2, axis=-1)
        penalty += np.where(d2 < S2, 1.0 + (S2 - d2) / S2, 0.0)
    return r - weights.collision_weight * penalty


def trajectory_utility(
    positions: np.ndarray,
    goal: np.ndarray,
    obstacles: Obstacles,
    weights: UtilityWeights,
    peers: np.ndarray = NO_PEERS,
) -> np.ndarray:
    """U = sum of the step rewards over the trajectory (Eq. 1). Shapes as in `step_rewards`."""
    return step_rewards(positions, goal, obstacles, weights, peers).sum(axis=-1)


# --- compiled kernels ----------------------------------------------------------------------
# Layout: samples are the innermost (contiguous) axis, so that every loop over d is a
# straight SIMD loop; time is the outer loop, as in the paper's rollout. The kernels take their
# arguments packed in these named tuples (numba passes them as plain structs, at no cost).


class KernelWorld(NamedTuple):
    """The geometry every kernel scores against (float64, C-contiguous).

    Attributes:
        spheres: (S, 4) centre and radius [m]. boxes: (B, 6) min and max corners [m].
        bounds: (6,) min and max corners [m]. peers: (P, H, 3) predicted peer positions [m].
    """

    spheres: np.ndarray
    boxes: np.ndarray
    bounds: np.ndarray
    peers: np.ndarray


class KernelDynamics(NamedTuple):
    """The single integrator's step [s] and speed limits [m/s] (`Limits`)."""

    dt: float
    vmin: float
    vmax: float


class KernelReward(NamedTuple):
    """`UtilityWeights` as the kernels read them: goal and collision weights, safety radius and
    separation [m]."""

    wg: float
    wc: float
    rs: float
    sep: float


def kernel_world(obstacles: Obstacles, peers: np.ndarray) -> KernelWorld:
    """The kernels' view of the obstacles and the peers' predictions."""
    return KernelWorld(
        obstacles.spheres,
        obstacles.boxes,
        obstacles.bounds,
        np.ascontiguousarray(peers, np.float64),
    )


def kernel_reward(w: UtilityWeights) -> KernelReward:
    return KernelReward(w.goal_weight, w.collision_weight, w.safety_radius_m, w.separation_m)


@nb.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _add_ball_cost(px, py, pz, U, cx, cy, cz, R2, wc, box):
    """Add one spherical zone's cost (centre c, squared radius R2) to every sample in it.

    ``box`` is this step's sample bounding box: a zone that cannot reach it is skipped.
    """
    x_lo, x_hi, y_lo, y_hi, z_lo, z_hi = box
    ox = max(x_lo - cx, 0.0, cx - x_hi)
    oy = max(y_lo - cy, 0.0, cy - y_hi)
    oz = max(z_lo - cz, 0.0, cz - z_hi)
    if ox * ox + oy * oy + oz * oz >= R2:
        return
    inv = wc / R2
    for d in range(px.shape[0]):
        dx = px[d] - cx
        dy = py[d] - cy
        dz = pz[d] - cz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < R2:
            U[d] -= wc + (R2 - d2) * inv


@nb.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def speed_scale(ax, ay, az, dt, vmin, vmax):
    """``dt`` times the factor that clips the command's norm to [vmin, vmax] (zero stays zero)."""
    n2 = ax * ax + ay * ay + az * az
    if n2 > vmax * vmax:
        return dt * vmax / np.sqrt(n2)
    if n2 < vmin * vmin and n2 > 0.0:
        return dt * vmin / np.sqrt(n2)
    return dt


@nb.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def add_step_cost(k, px, py, pz, U, goal, world, rew):
    """Add step k's reward (Eq. 1) at the positions (px, py, pz) to every sample's U."""
    spheres, boxes, bounds, peers = world
    wg, wc, rs, sep = rew
    D = px.shape[0]
    gx, gy, gz = goal[0], goal[1], goal[2]
    # The bounding box of this step's sample cloud lets every zone that cannot touch any
    # sample be skipped; the result is exact, only the work shrinks.
    x_lo, x_hi = px[0], px[0]
    y_lo, y_hi = py[0], py[0]
    z_lo, z_hi = pz[0], pz[0]
    for d in range(D):
        dx = px[d] - gx
        dy = py[d] - gy
        dz = pz[d] - gz
        U[d] -= wg * np.sqrt(dx * dx + dy * dy + dz * dz)
        x_lo = min(x_lo, px[d])
        x_hi = max(x_hi, px[d])
        y_lo = min(y_lo, py[d])
        y_hi = max(y_hi, py[d])
        z_lo = min(z_lo, pz[d])
        z_hi = max(z_hi, pz[d])
    box = (x_lo, x_hi, y_lo, y_hi, z_lo, z_hi)
    for j in range(spheres.shape[0]):
        R = spheres[j, 3] + rs
        _add_ball_cost(px, py, pz, U, spheres[j, 0], spheres[j, 1], spheres[j, 2], R * R, wc, box)
    rs2 = rs * rs
    inv_b = wc / rs2
    for j in range(boxes.shape[0]):
        x0, y0, z0 = boxes[j, 0], boxes[j, 1], boxes[j, 2]
        x1, y1, z1 = boxes[j, 3], boxes[j, 4], boxes[j, 5]
        ox = max(x0 - x_hi, 0.0, x_lo - x1)
        oy = max(y0 - y_hi, 0.0, y_lo - y1)
        oz = max(z0 - z_hi, 0.0, z_lo - z1)
        if ox * ox + oy * oy + oz * oz >= rs2:
            continue
        for d in range(D):
            ox = max(x0 - px[d], 0.0, px[d] - x1)
            oy = max(y0 - py[d], 0.0, py[d] - y1)
            oz = max(z0 - pz[d], 0.0, pz[d] - z1)
            d2 = ox * ox + oy * oy + oz * oz
            if d2 < rs2:
                U[d] -= wc + (rs2 - d2) * inv_b
    lx, ly, lz = bounds[0] + rs, bounds[1] + rs, bounds[2] + rs
    hx, hy, hz = bounds[3] - rs, bounds[4] - rs, bounds[5] - rs
    if x_lo < lx or x_hi > hx or y_lo < ly or y_hi > hy or z_lo < lz or z_hi > hz:
        for d in range(D):
            if px[d] < lx or px[d] > hx or py[d] < ly or py[d] > hy or pz[d] < lz or pz[d] > hz:
                U[d] -= wc
    for j in range(peers.shape[0]):
        _add_ball_cost(
            px, py, pz, U, peers[j, k, 0], peers[j, k, 1], peers[j, k, 2], sep * sep, wc, box
        )


@nb.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def open_loop_utilities(x0, A_bar, dA, goal, world, dyn, rew):
    """Roll out ``A_bar + dA`` for every sample and return the utilities (Eq. 1).

    Args:
        x0: (3,) start [m]. A_bar: (H, 3) mean [m/s]. dA: (H, 3, D) perturbations [m/s].
        goal: (3,) [m]. world: `KernelWorld` (its peers may number 0). dyn: `KernelDynamics`.
        rew: `KernelReward`.

    Returns:
        (D,) float64 utilities.
    """
    dt, vmin, vmax = dyn
    H = A_bar.shape[0]
    D = dA.shape[2]
    px = np.full(D, x0[0])
    py = np.full(D, x0[1])
    pz = np.full(D, x0[2])
    U = np.zeros(D)
    for k in range(H):
        mx, my, mz = A_bar[k, 0], A_bar[k, 1], A_bar[k, 2]
        for d in range(D):
            ax = mx + dA[k, 0, d]
            ay = my + dA[k, 1, d]
            az = mz + dA[k, 2, d]
            s = speed_scale(ax, ay, az, dt, vmin, vmax)
            px[d] += s * ax
            py[d] += s * ay
            pz[d] += s * az
        add_step_cost(k, px, py, pz, U, goal, world, rew)
    return U


@nb.njit(cache=True, fastmath=True, error_model="numpy", nogil=True)
def positions_utilities(P, goal, world, rew):
    """Utilities of given rollouts (closed-loop priors roll out outside the kernel).

    Args:
        P: (H, 3, D) positions reached by each step [m].

    Returns:
        (D,) float64 utilities.
    """
    H = P.shape[0]
    D = P.shape[2]
    U = np.zeros(D)
    for k in range(H):
        add_step_cost(k, P[k, 0], P[k, 1], P[k, 2], U, goal, world, rew)
    return U
