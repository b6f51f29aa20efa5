"""Evaluate a policy in the training environment: success rate and mean return."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.training.env import EnvConfig, GoalReachEnv

# (N, 9) observations in metres -> (N, 3) actions in m/s
PolicyFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Evaluation:
    """Attributes: episodes; success_rate in [0, 1]; mean_return; mean_steps (of successes)."""

    episodes: int
    success_rate: float
    mean_return: float
    mean_steps: float


def evaluate_policy(
    policy: PolicyFn, *, episodes: int = 200, seed: int = 12345, config: EnvConfig | None = None
) -> Evaluation:
    """Run ``episodes`` seeded episodes of `GoalReachEnv` with a deterministic policy.

    The policy sees observations in metres and returns velocities in m/s, as an exported model
    does; the environment's own scaling is undone here.
    """
    env = GoalReachEnv(config=config)
    c = env.config
    returns, steps, successes = [], [], 0
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, done, t = 0.0, False, 0
        while not done:
            a_mps = policy((obs * c.obs_scale_m)[None].astype(np.float32))[0]
            obs, r, terminated, truncated, info = env.step(a_mps / c.limits.speed_max_mps)
            total += r
            t += 1
            done = terminated or truncated
        successes += bool(info["reached"])
        if info["reached"]:
            steps.append(t)
        returns.append(total)
    return Evaluation(
        episodes=episodes,
        success_rate=successes / episodes,
        mean_return=float(np.mean(returns)),
        mean_steps=float(np.mean(steps)) if steps else float("nan"),
    )
