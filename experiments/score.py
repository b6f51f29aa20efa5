"""The paper's normalized score, defined once (§V-A):

    score = (J(pi) - J(rand)) / (J(expert) - J(rand))

- ``J`` of a run is the utility of the executed trajectory: the planner's step reward (Eq. 1)
  summed over exactly T executed steps (paper: T = 80), averaged over the agents scored. Runs are
  flown for the full T (no early stop at the goal), so every J sums the same number of steps.
- ``rand`` is a uniform-random policy: each step, each agent commands a velocity drawn uniformly
  from the box ``[-a_max, a_max]^3`` (then speed-clipped), from the same seeded generators.
- ``expert`` is the planner with the uniform prior and a much larger budget:
  ``EXPERT_SAMPLES`` samples per update, everything else as the scenario says.
- Each J is averaged over the seeded runs first; the score is the ratio of those means, with a
  bootstrap confidence interval over the seeds.

A score of 0 is no better than random, 1 is as good as the expert.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agent.planner.best_response import MeanUpdate
from agent.planner.dynamics import clip_speed
from agent.planner.episode import run_episode
from agent.planner.seeds import agent_rng
from scenario.files import Scenario
from scenario.groundtruth import executed_utilities

EXPERT_SAMPLES = 2000
EXPERT_PRIOR = "uniform"


def full_length(scenario: Scenario) -> Scenario:
    """The scenario flown for exactly its T steps (no early stop), as scoring needs."""
    return dataclasses.replace(
        scenario, episode=dataclasses.replace(scenario.episode, stop_at_goal=False)
    )


def expert_of(scenario: Scenario) -> Scenario:
    """The expert: the same scenario with the uniform prior and ``EXPERT_SAMPLES`` samples."""
    return scenario.with_overrides(num_samples=EXPERT_SAMPLES, prior=EXPERT_PRIOR)


def run_utility(
    scenario: Scenario, positions: np.ndarray, agents: Sequence[int] | None = None
) -> float:
    """J of an executed (T+1, N, 3) trajectory: mean over ``agents`` (default all) of the summed
    step rewards, each agent with the others' executed positions as peers."""
    J = executed_utilities(
        positions, scenario.goals(), scenario.obstacles, scenario.weights, agents
    )
    return float(J.mean())


def fly(scenario: Scenario, seed: int, *, mean_update: MeanUpdate = "residual") -> np.ndarray:
    """Positions (T+1, N, 3) of the planner flying the full-length scenario with ``seed``.

    ``mean_update`` selects how a learned policy enters the mean (`best_response`); only the
    ablation that measures the choice changes it.
    """
    s = full_length(scenario.with_overrides(seed=seed))
    agents = [dataclasses.replace(a.load_params(), mean_update=mean_update) for a in s.agents]
    res = run_episode(
        s.ids, s.starts(), s.goals(), agents, s.obstacles, s.limits, s.weights, s.episode
    )
    return res.positions


def fly_random(scenario: Scenario, seed: int) -> np.ndarray:
    """Positions (T+1, N, 3) of the uniform-random policy for the scenario's T steps."""
    lim = scenario.limits
    x = scenario.starts().astype(np.float64)
    traj = [x.copy()]
    for t in range(scenario.episode.steps):
        a = np.array(
            [
                agent_rng(seed, i, t).uniform(-lim.speed_max_mps, lim.speed_max_mps, 3)
                for i in scenario.ids
            ]
        )
        x = x + lim.dt_s * clip_speed(a, lim)
        traj.append(x.copy())
    return np.array(traj)


@dataclass(frozen=True)
class Score:
    """A normalized score over seeded runs.

    Attributes:
        score: the ratio of mean J's. ci_low, ci_high: 95% bootstrap interval over the seeds.
        J_pi, J_rand, J_expert: (n_seeds,) per-seed J of each policy.
        seeds: the seeds.
    """

    score: float
    ci_low: float
    ci_high: float
    J_pi: np.ndarray
    J_rand: np.ndarray
    J_expert: np.ndarray
    seeds: tuple[int, ...]


def normalized(
    J_pi: np.ndarray,
    J_rand: np.ndarray,
    J_expert: np.ndarray,
    *,
    seeds: Sequence[int],
    n_boot: int = 2000,
    boot_seed: int = 0,
) -> Score:
    """The score and its bootstrap interval from per-seed J's (resampling seeds jointly)."""
    J_pi, J_rand, J_expert = (np.asarray(v, dtype=np.float64) for v in (J_pi, J_rand, J_expert))

    def ratio(p, r, e):
        span = e.mean(axis=-1) - r.mean(axis=-1)
        return (p.mean(axis=-1) - r.mean(axis=-1)) / np.where(span == 0, np.nan, span)

    rng = np.random.default_rng(boot_seed)
    idx = rng.integers(0, len(J_pi), size=(n_boot, len(J_pi)))
    boots = ratio(J_pi[idx], J_rand[idx], J_expert[idx])
    lo, hi = np.nanpercentile(boots, [2.5, 97.5])
    return Score(
        score=float(ratio(J_pi, J_rand, J_expert)),
        ci_low=float(lo),
        ci_high=float(hi),
        J_pi=J_pi,
        J_rand=J_rand,
        J_expert=J_expert,
        seeds=tuple(seeds),
    )


def score_policy(
    scenario: Scenario,
    seeds: Sequence[int],
    *,
    agents: Sequence[int] | None = None,
    baselines: tuple[np.ndarray, np.ndarray] | None = None,
    mean_update: MeanUpdate = "residual",
) -> Score:
    """Fly ``scenario`` (its priors, budgets and betas as given) on each seed and score it.

    Args:
        agents: score only these agent indices (a subgroup); default all.
        baselines: precomputed per-seed ``(J_rand, J_expert)``, to reuse across a sweep.
    """
    J_pi = np.array(
        [run_utility(scenario, fly(scenario, s, mean_update=mean_update), agents) for s in seeds]
    )
    J_rand, J_exp = (
        baselines if baselines is not None else baseline_utilities(scenario, seeds, agents=agents)
    )
    return normalized(J_pi, J_rand, J_exp, seeds=seeds)


def baseline_utilities(
    scenario: Scenario, seeds: Sequence[int], *, agents: Sequence[int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-seed J of the random policy and of the expert for ``scenario``."""
    J_rand = np.array([run_utility(scenario, fly_random(scenario, s), agents) for s in seeds])
    J_exp = np.array([run_utility(scenario, fly(expert_of(scenario), s), agents) for s in seeds])
    return J_rand, J_exp
