"""The pure planning core: arrays and a ``numpy.random.Generator`` in, values out, no I/O.

Paper symbols used throughout: D samples, horizon H, rationality ``beta``, mean action
sequence ``A_bar`` (Eq. 6), N_IBR rounds and N_UP updates (Algorithm 1).
"""

from agent.planner.best_response import (
    AgentProblem,
    BestResponseResult,
    best_response,
    plan_rollout,
)
from agent.planner.dynamics import Limits, clip_speed, rollout
from agent.planner.episode import EpisodeConfig, EpisodeResult, run_episode, shift_plan
from agent.planner.geometry import Obstacles, bounds_distance, obstacle_distance
from agent.planner.ibr import ORDERS, AgentParams, IBRResult, iterated_best_response
from agent.planner.seeds import agent_rng
from agent.planner.utility import UtilityWeights, step_rewards, trajectory_utility
from agent.planner.weights import importance_weights

__all__ = [
    "ORDERS",
    "AgentParams",
    "AgentProblem",
    "BestResponseResult",
    "EpisodeConfig",
    "EpisodeResult",
    "IBRResult",
    "Limits",
    "Obstacles",
    "UtilityWeights",
    "agent_rng",
    "best_response",
    "bounds_distance",
    "clip_speed",
    "importance_weights",
    "iterated_best_response",
    "obstacle_distance",
    "plan_rollout",
    "rollout",
    "run_episode",
    "shift_plan",
    "step_rewards",
    "trajectory_utility",
]
