"""`coordinator launch --in-process`: every agent planned in this process, with the shared core."""

from __future__ import annotations

import time
from typing import Any

from tqdm import tqdm

from agent.planner.episode import EpisodeResult, run_episode
from coordinator.summary import summarize
from sim_world.scenario import Scenario


def run_in_process(
    scenario: Scenario, *, progress: bool = False
) -> tuple[EpisodeResult, dict[str, Any]]:
    """Fly the scenario with Algorithm 1 in one process; return the result and its summary."""
    agents = [a.params() for a in scenario.agents]
    bar = tqdm(total=scenario.episode.steps, desc=scenario.name, unit="step",
               disable=not progress, leave=False)  # fmt: skip
    t0 = time.perf_counter()
    try:
        result = run_episode(
            scenario.ids, scenario.starts(), scenario.goals(), agents, scenario.obstacles,
            scenario.limits, scenario.weights, scenario.episode,
            on_step=lambda t, _x: bar.update(1),
        )  # fmt: skip
    finally:
        bar.close()
    return result, summarize(scenario, result, mode="in-process", wall_time_s=time.perf_counter() - t0)
