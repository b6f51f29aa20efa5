"""Scenarios: the world as written down, and how a flight in it is judged.

- `scenario.files`: TOML scenario files and their validated loader (`load_scenario`), with the
  shipped scenarios in ``scenario/shipped/``.
- `scenario.worldmap`: the `WorldMap` message the world process serves, built from a scenario.
- `scenario.groundtruth`: clearances, collisions and per-agent run metrics of executed flights.

Used by the world process, the coordinator, the experiments and the training environment;
never by the agent process, which builds itself from the world's map alone.
"""

from scenario.files import (
    AgentConfig,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)
from scenario.groundtruth import TrajectoryMetrics, World, evaluate_trajectory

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
