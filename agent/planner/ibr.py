"""Iterated best response (Algorithm 1) towards a bounded-rational Nash equilibrium.

N_IBR rounds; in each round every agent makes N_UP best-response updates (Eq. 6) against the
peers' current predicted trajectories. Two orders:

- ``sequential`` (Gauss-Seidel), as printed in Algorithm 1: agent i sees the updates that agents
  before it made in the same round. The in-process runner uses it by default.
- ``simultaneous`` (Jacobi): every agent answers the predictions of the previous round. This is
  what independent processes on a bus do, and what a lockstep distributed run reproduces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from agent.planner.best_response import (
    AgentProblem,
    BestResponseResult,
    MeanUpdate,
    best_response,
    plan_rollout,
)
from agent.planner.budget import best_response_with_budget, kl_bits
from agent.planner.dynamics import Limits
from agent.planner.geometry import Obstacles
from agent.planner.utility import UtilityWeights
from agent.priors.base import Prior

Order = Literal["sequential", "simultaneous"]
ORDERS: tuple[Order, ...] = ("sequential", "simultaneous")


@dataclass(frozen=True)
class AgentParams:
    """Per-agent planner parameters.

    Attributes:
        beta: rationality level (Eq. 5), >= 0; the starting point when a budget is set.
        prior: the default policy q.
        num_samples: D, sampled action sequences per update.
        mean_update: how a closed-loop prior's policy enters the mean (`best_response`).
        kl_budget_bits: an information budget K [bits] instead of a fixed beta: each update
            picks the beta whose weights spend K (Eq. 3, `agent.planner.budget`).
    """

    beta: float
    prior: Prior
    num_samples: int
    mean_update: MeanUpdate = "residual"
    kl_budget_bits: float | None = None


@dataclass(frozen=True)
class Update:
    """One agent's update: the best response, the beta it used and the KL it spent [bits]."""

    result: BestResponseResult
    beta: float
    kl_bits: float


def agent_update(
    A_bar: np.ndarray,
    problem: AgentProblem,
    params: AgentParams,
    rng: np.random.Generator,
    *,
    beta: float | None = None,
) -> Update:
    """One update of one agent, the way every runner does it (in-process IBR and the agent
    process): Eq. 6 at a fixed ``beta`` (default ``params.beta``), or, with a budget, at the
    beta that spends it (warm-started from ``beta``); then the prior adapts its spread to the
    update's ESS (`Prior.adapt`, ``sigma=auto``)."""
    b = params.beta if beta is None else beta
    if params.kl_budget_bits is not None:
        res = best_response_with_budget(
            A_bar, problem, params.prior, params.kl_budget_bits, params.num_samples, rng,
            beta_init=b if b > 0 else None,
        )  # fmt: skip
        b, kl = res.beta, res.kl_bits
    else:
        res = best_response(
            A_bar, problem, params.prior, b, params.num_samples, rng, params.mean_update
        )
        kl = kl_bits(res.weights)
    params.prior.adapt(res.ess, params.num_samples)
    return Update(res, b, kl)


@dataclass(frozen=True)
class IBRResult:
    """Outcome of Algorithm 1 at one tick, for N agents and horizon H.

    Attributes:
        A_bars: (N, H, 3) mean (residual) action sequences [m/s].
        actions: (N, H, 3) the plans' feasible commands [m/s].
        positions: (N, H, 3) the plans' predicted positions after each step [m].
        last: the final update of each agent (utilities, weights, ESS, beta, KL spent).
    """

    A_bars: np.ndarray
    actions: np.ndarray
    positions: np.ndarray
    last: tuple[Update, ...]


def peers_of(positions: np.ndarray, i: int) -> np.ndarray:
    """(N-1, H, 3) predictions of every agent but ``i``, C-contiguous."""
    return np.ascontiguousarray(np.delete(positions, i, axis=0))


def iterated_best_response(
    states: np.ndarray,
    goals: np.ndarray,
    A_bars: np.ndarray,
    agents: Sequence[AgentParams],
    obstacles: Obstacles,
    limits: Limits,
    weights: UtilityWeights,
    rngs: Sequence[np.random.Generator],
    n_ibr: int = 3,
    n_up: int = 1,
    order: Order = "sequential",
    betas: Sequence[float | None] | None = None,
) -> IBRResult:
    """Algorithm 1 from the warm start ``A_bars``.

    Args:
        states: (N, 3) current positions [m]. goals: (N, 3) [m].
        A_bars: (N, H, 3) warm-start means [m/s] (Algorithm 1 starts from zeros).
        agents: N per-agent parameters. rngs: N generators, one per agent.
        n_ibr: N_IBR rounds (>= 1). n_up: N_UP updates per agent per round (>= 1).
        order: ``sequential`` or ``simultaneous`` (see module docstring).
        betas: each agent's beta to start from (an agent with a budget warm-starts its root
            find there); default each agent's ``beta``.
    """
    N = len(agents)
    if not (states.shape[0] == goals.shape[0] == A_bars.shape[0] == len(rngs) == N):
        raise ValueError(
            "iterated_best_response: states, goals, A_bars, agents and rngs differ in N"
        )
    if n_ibr < 1 or n_up < 1:
        raise ValueError(f"iterated_best_response: need n_ibr, n_up >= 1, got {n_ibr}, {n_up}")
    if order not in ORDERS:
        raise ValueError(f"iterated_best_response: order must be one of {ORDERS}, got {order!r}")
    A = np.array(A_bars, dtype=np.float64)
    H = A.shape[1]
    actions = np.empty((N, H, 3))
    positions = np.empty((N, H, 3))
    for i, ag in enumerate(agents):  # l.6: the peers' predictions roll out from their means
        actions[i], positions[i] = plan_rollout(
            states[i], A[i], ag.prior, goals[i], limits, ag.mean_update
        )
    last: list[Update | None] = [None] * N
    betas = [ag.beta if b is None else b for ag, b in zip(agents, betas or [None] * N, strict=True)]
    for _ in range(n_ibr):
        seen = positions if order == "sequential" else positions.copy()
        for i, ag in enumerate(agents):
            problem = AgentProblem(
                x0=states[i],
                goal=goals[i],
                obstacles=obstacles,
                limits=limits,
                weights=weights,
                peers=peers_of(seen, i) if N > 1 else np.zeros((0, H, 3)),
            )
            for _ in range(n_up):
                up = agent_update(A[i], problem, ag, rngs[i], beta=betas[i])
                A[i], betas[i] = up.result.A_bar, up.beta
            last[i] = up
            actions[i], positions[i] = plan_rollout(
                states[i], A[i], ag.prior, goals[i], limits, ag.mean_update
            )
    return IBRResult(A_bars=A, actions=actions, positions=positions, last=tuple(last))
