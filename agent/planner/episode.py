"""Receding-horizon episodes: plan (Algorithm 1), execute the first action, shift, repeat."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from agent.planner.dynamics import Limits
from agent.planner.geometry import Obstacles
from agent.planner.ibr import AgentParams, Order, iterated_best_response
from agent.planner.seeds import agent_rng
from agent.planner.utility import UtilityWeights


@dataclass(frozen=True)
class EpisodeConfig:
    """How an episode is run.

    Attributes:
        steps: T, the most executed steps (paper: 80).
        horizon_steps: H, the planning horizon.
        n_ibr: N_IBR rounds per tick. n_up: N_UP updates per agent per round.
        order: IBR order, ``sequential`` or ``simultaneous``.
        goal_tolerance_m: an agent within this distance of its goal has reached it.
        stop_at_goal: end the episode once every agent is within tolerance at once.
        seed: run seed; agent i plans tick t with ``agent_rng(seed, id_i, t)``.
        warm_start: start each tick's plan from the previous tick's, shifted by the executed
            step (the default; docs/planner.md). ``False`` starts every tick from a zero mean as
            Algorithm 1, line 1 says; the experiments measure the difference (ablation
            ``warm-start``).
        plan_fresh_ticks: distributed runs: a plan older than this many ticks is not executed
            (its drone holds) and counts as an obstacle to its peers (in-process plans are
            always of the current tick).
    """

    steps: int = 80
    horizon_steps: int = 20
    n_ibr: int = 3
    n_up: int = 1
    order: Order = "sequential"
    goal_tolerance_m: float = 0.3
    stop_at_goal: bool = True
    seed: int = 0
    plan_fresh_ticks: int = 3
    warm_start: bool = True


@dataclass(frozen=True)
class EpisodeResult:
    """What an episode did, for N agents over the executed steps T' <= T.

    Attributes:
        positions: (T'+1, N, 3) executed trajectory, starting at the start positions [m].
        actions: (T', N, 3) executed commands [m/s].
        ess: (T', N) effective sample size of each agent's last update at each tick.
        plans: (T', N, H, 3) each tick's predicted positions, for plots and replays [m].
        beta: (T', N) the beta of each agent's last update at each tick (its budget's choice
            when it has one). kl_bits: (T', N) the KL that update spent [bits].
        reached_step: (N,) first step at which each agent was within tolerance, -1 if never.
        steps: T'.
    """

    positions: np.ndarray
    actions: np.ndarray
    ess: np.ndarray
    plans: np.ndarray
    reached_step: np.ndarray
    steps: int
    beta: np.ndarray | None = None
    kl_bits: np.ndarray | None = None


def plan_at_age(seq: np.ndarray, age: int) -> np.ndarray:
    """What is left of a sequence planned ``age`` steps ago: its steps from ``age`` on, padded
    with its last step to the full length (all last steps once ``age >= H``).

    Both the world (executing a plan) and an agent (predicting a peer) use it; each decides
    itself whether a plan that old may still be used (``0 <= age < H``).

    Args:
        seq: (..., H, 3) actions or positions. age: steps since it was planned, >= 0.

    Returns:
        (..., H, 3), a new array.
    """
    if age < 0:
        raise ValueError(f"plan_at_age: age must be >= 0, got {age}")
    H = seq.shape[-2]
    return seq[..., np.minimum(np.arange(H) + age, H - 1), :]


def shift_plan(A_bar: np.ndarray) -> np.ndarray:
    """Warm start for the next tick: drop the executed step and repeat the last one.

    Args:
        A_bar: (..., H, 3) means.
    """
    return plan_at_age(A_bar, 1)


def run_episode(
    ids: Sequence[str],
    starts: np.ndarray,
    goals: np.ndarray,
    agents: Sequence[AgentParams],
    obstacles: Obstacles,
    limits: Limits,
    weights: UtilityWeights,
    config: EpisodeConfig,
    on_step: Callable[[int, np.ndarray], None] | None = None,
) -> EpisodeResult:
    """Fly a receding-horizon episode with every agent planning by Algorithm 1.

    Args:
        ids: N agent ids (they seed the per-agent generators).
        starts: (N, 3) start positions [m]. goals: (N, 3) goals [m].
        on_step: called as ``on_step(t, positions)`` after each executed step (progress).
    """
    N, H, T = len(ids), config.horizon_steps, config.steps
    x = np.array(starts, dtype=np.float64).reshape(N, 3)
    goals = np.asarray(goals, dtype=np.float64).reshape(N, 3)
    A = np.zeros((N, H, 3))  # Algorithm 1, l.1
    traj, acts, ess, plans, betas, kls = [x.copy()], [], [], [], [], []
    reached = np.full(N, -1)
    beta_now: list[float | None] = [None] * N  # a budget's root find starts where it ended
    for t in range(T):
        rngs = [agent_rng(config.seed, i, t) for i in ids]
        res = iterated_best_response(
            x,
            goals,
            A,
            agents,
            obstacles,
            limits,
            weights,
            rngs,
            n_ibr=config.n_ibr,
            n_up=config.n_up,
            order=config.order,
            betas=beta_now,
        )
        x = x + limits.dt_s * res.actions[:, 0]
        acts.append(res.actions[:, 0].copy())
        ess.append([u.result.ess for u in res.last])
        betas.append([u.beta for u in res.last])
        kls.append([u.kl_bits for u in res.last])
        beta_now = [u.beta if ag.kl_budget_bits is not None else None
                    for u, ag in zip(res.last, agents, strict=True)]  # fmt: skip
        plans.append(res.positions)
        traj.append(x.copy())
        A = shift_plan(res.A_bars) if config.warm_start else np.zeros_like(A)
        at_goal = np.linalg.norm(x - goals, axis=1) <= config.goal_tolerance_m
        reached[(reached < 0) & at_goal] = t + 1
        if on_step is not None:
            on_step(t + 1, x)
        if config.stop_at_goal and at_goal.all():
            break
    return EpisodeResult(
        positions=np.array(traj),
        actions=np.array(acts).reshape(-1, N, 3),
        ess=np.array(ess).reshape(-1, N),
        plans=np.array(plans).reshape(-1, N, H, 3),
        reached_step=reached,
        steps=len(acts),
        beta=np.array(betas).reshape(-1, N),
        kl_bits=np.array(kls).reshape(-1, N),
    )
