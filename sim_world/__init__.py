"""Scenario files and the world model: obstacles, bounds, ground-truth collision detection."""

from sim_world.scenario import (
    AgentConfig,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)
from sim_world.world import TrajectoryMetrics, World, evaluate_trajectory

__all__ = [
    "AgentConfig",
    "Scenario",
    "ScenarioError",
    "TrajectoryMetrics",
    "World",
    "evaluate_trajectory",
    "load_scenario",
    "parse_scenario",
    "shipped_scenarios",
]
