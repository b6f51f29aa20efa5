"""One bounded-rational best-response update by importance sampling (Eq. 6, Algorithm 1 l.5-19).

Notation: D samples, horizon H, ``A_bar`` the agent's current mean action sequence (H, 3),
``dA`` the perturbations from the prior q, ``beta`` the rationality level.

The mean is stored as the part of the action the prior's policy does not give (the residual):
a rollout executes ``a[k] = pi(s[k], g) + A_bar[k] + dA[k]`` (clipped to the speed limits only
inside the rollout), and the update averages the unclipped ``A_bar + dA``. For the uninformed
priors ``pi = 0`` and this is exactly Eq. (6). For a learned prior it keeps the policy from being
counted twice across best-response iterations: ``A_bar`` never absorbs ``pi``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from agent.planner.dynamics import Limits, clip_speed
from agent.planner.geometry import Obstacles
from agent.planner.mlp_rollout import mlp_closed_loop_plan, mlp_closed_loop_utilities
from agent.planner.utility import (
    NO_PEERS,
    KernelDynamics,
    UtilityWeights,
    kernel_reward,
    kernel_world,
    open_loop_utilities,
    positions_utilities,
)
from agent.planner.weights import importance_weights
from agent.priors.base import Prior


@dataclass(frozen=True)
class AgentProblem:
    """What one agent's update needs besides its mean, prior and beta.

    Attributes:
        x0: (3,) current position [m].
        goal: (3,) goal [m].
        obstacles: static geometry.
        limits: dynamics' time step and speed limits.
        weights: reward weights.
        peers: (P, H, 3) peers' predicted positions after each of the H steps [m]; (0, 0, 3)
            when alone.
    """

    x0: np.ndarray
    goal: np.ndarray
    obstacles: Obstacles
    limits: Limits
    weights: UtilityWeights
    peers: np.ndarray = field(default_factory=lambda: NO_PEERS)


@dataclass(frozen=True)
class BestResponseResult:
    """Result of one update.

    Attributes:
        A_bar: (H, 3) new mean (residual) action sequence [m/s].
        utilities: (D,) utility of each sample.
        weights: (D,) normalised importance weights.
        ess: effective sample size of the weights, in [1, D].
    """

    A_bar: np.ndarray
    utilities: np.ndarray
    weights: np.ndarray
    ess: float


def _mean_bound(prior: Prior, limits: Limits) -> float:
    # A residual may need to cancel a full-speed policy action and replace it by another one.
    return limits.speed_max_mps * (2.0 if prior.closed_loop else 1.0)


def _closed_loop_positions(
    A_bar: np.ndarray, dA: np.ndarray, problem: AgentProblem, prior: Prior
) -> tuple[np.ndarray, np.ndarray]:
    """Roll out the closed loop step by step with `Prior.act`.

    Returns:
        ``(P, Pi)``: (H, 3, D) positions reached and (H, 3, D) the policy's actions [m/s].
    """
    H, _, D = dA.shape
    lim = problem.limits
    s = np.tile(np.asarray(problem.x0, dtype=np.float64), (D, 1))
    P = np.empty((H, 3, D))
    Pi = np.empty((H, 3, D))
    for k in range(H):  # closed loop: the prior sees the sampled state (l.11)
        pi = prior.act(s, problem.goal)
        s = s + lim.dt_s * clip_speed(pi + A_bar[k] + dA[k].T, lim)
        P[k] = s.T
        Pi[k] = pi.T
    return P, Pi


def _utilities_of_positions(P: np.ndarray, problem: AgentProblem) -> np.ndarray:
    return positions_utilities(
        np.ascontiguousarray(P),
        np.ascontiguousarray(problem.goal, dtype=np.float64),
        kernel_world(problem.obstacles, problem.peers),
        kernel_reward(problem.weights),
    )


def sample_utilities(
    A_bar: np.ndarray, dA: np.ndarray, problem: AgentProblem, prior: Prior
) -> np.ndarray:
    """Utilities of the D rollouts of ``A_bar + dA`` under the prior (Algorithm 1 l.8-16).

    Args:
        A_bar: (H, 3) float64 mean [m/s]. dA: (H, 3, D) float64 perturbations [m/s].

    Returns:
        (D,) utilities.
    """
    lim = problem.limits
    goal = np.ascontiguousarray(problem.goal, dtype=np.float64)
    x0 = np.ascontiguousarray(problem.x0, dtype=np.float64)
    # The arguments every kernel shares: the world, the dynamics' limits, the reward weights.
    world = kernel_world(problem.obstacles, problem.peers)
    dyn = KernelDynamics(lim.dt_s, lim.speed_min_mps, lim.speed_max_mps)
    rew = kernel_reward(problem.weights)
    if not prior.closed_loop:
        return open_loop_utilities(x0, A_bar, dA, goal, world, dyn, rew)
    policy = prior.compiled_policy(goal)
    if policy is not None:  # an MLP policy: the fused kernel runs it inside the rollout
        return mlp_closed_loop_utilities(x0, A_bar, dA, goal, policy, world, dyn, rew)
    P, _ = _closed_loop_positions(A_bar, dA, problem, prior)
    return _utilities_of_positions(P, problem)


MeanUpdate = Literal["residual", "literal"]


def best_response(
    A_bar: np.ndarray,
    problem: AgentProblem,
    prior: Prior,
    beta: float,
    D: int,
    rng: np.random.Generator,
    mean_update: MeanUpdate = "residual",
) -> BestResponseResult:
    """One importance-sampling update of the mean action sequence (Eq. 6).

    Args:
        A_bar: (H, 3) current mean [m/s].
        problem: the agent's state, goal, world and peers' predictions.
        prior: the default policy q.
        beta: rationality level (>= 0).
        D: number of sampled action sequences (>= 1).
        rng: the only source of randomness.
        mean_update: ``residual`` (the default, see the module docstring) or ``literal``:
            Algorithm 1 taken word for word, averaging the full actions ``pi + A_bar + dA`` into
            the mean, which then counts the policy again at the next update. ``literal`` exists
            to measure that choice (docs/informed-prior.md); for open-loop priors both agree.

    Returns:
        The new mean and the diagnostics of this update.
    """
    if D < 1:
        raise ValueError(f"best_response: D must be >= 1, got {D}")
    if not beta >= 0:
        raise ValueError(f"best_response: beta must be >= 0, got {beta}")
    A_bar = np.ascontiguousarray(A_bar, dtype=np.float64)
    H = A_bar.shape[0]
    dA = prior.perturbations(rng, D, H)
    if mean_update == "literal" and prior.closed_loop:
        P, Pi = _closed_loop_positions(A_bar, dA, problem, prior)
        U = _utilities_of_positions(P, problem)
        w, ess = importance_weights(U, beta)
        new = A_bar + (Pi + dA) @ w  # the policy's actions enter the mean
        bound = problem.limits.speed_max_mps
    elif mean_update in ("residual", "literal"):
        U = sample_utilities(A_bar, dA, problem, prior)
        w, ess = importance_weights(U, beta)
        # Eq. (6): sum_d w_d (A_bar + dA_d) = A_bar + sum_d w_d dA_d, from the unclipped samples.
        new = A_bar + dA @ w
        bound = _mean_bound(prior, problem.limits)
    else:
        raise ValueError(
            f"best_response: mean_update must be residual or literal, got {mean_update!r}"
        )
    n = np.linalg.norm(new, axis=1, keepdims=True)
    new = np.where(n > bound, new * (bound / np.maximum(n, 1e-300)), new)
    return BestResponseResult(A_bar=new, utilities=U, weights=w, ess=ess)


def plan_rollout(
    x0: np.ndarray,
    A_bar: np.ndarray,
    prior: Prior,
    goal: np.ndarray,
    limits: Limits,
    mean_update: MeanUpdate = "residual",
) -> tuple[np.ndarray, np.ndarray]:
    """The plan a mean stands for: its executed actions and the positions they reach.

    Args:
        x0: (3,) start [m]. A_bar: (H, 3) mean (residual) [m/s]. goal: (3,) [m].

    Returns:
        ``(actions, positions)``: (H, 3) feasible commands [m/s] and (H, 3) positions
        ``p[1] .. p[H]`` [m].
    """
    H = A_bar.shape[0]
    actions = np.empty((H, 3))
    positions = np.empty((H, 3))
    s = np.asarray(x0, dtype=np.float64).copy()
    if not prior.closed_loop or mean_update == "literal":  # literal: the mean is the plan
        actions[:] = clip_speed(A_bar, limits)
        positions[:] = s + limits.dt_s * np.cumsum(actions, axis=0)
        return actions, positions
    policy = prior.compiled_policy(goal)
    if policy is not None:  # an MLP policy: the whole closed loop in one kernel call
        dyn = KernelDynamics(limits.dt_s, limits.speed_min_mps, limits.speed_max_mps)
        return mlp_closed_loop_plan(s, np.ascontiguousarray(A_bar, dtype=np.float64), policy, dyn)
    for k in range(H):
        a = clip_speed(prior.act(s[None, :], goal)[0] + A_bar[k], limits)
        s = s + limits.dt_s * a
        actions[k], positions[k] = a, s
    return actions, positions
