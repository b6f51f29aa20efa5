"""`coordinator launch --in-process`: every agent planned in this process, with the shared core."""

from __future__ import annotations

import threading
import time
from typing import Any

from tqdm import tqdm

from agent.planner.episode import EpisodeResult, run_episode
from coordinator.summary import summarize
from scenario.files import Scenario


class RunInterruptedError(Exception):
    """Raised when a stop was requested (SIGINT or SIGTERM) during a run."""

    def __init__(self, steps: int) -> None:
        super().__init__(f"interrupted after {steps} steps")
        self.steps = steps


def run_in_process(
    scenario: Scenario, *, progress: bool = False, stop: threading.Event | None = None
) -> tuple[EpisodeResult, dict[str, Any]]:
    """Fly the scenario with Algorithm 1 in one process; return the result and its summary.

    Raises:
        RunInterruptedError: ``stop`` was set; the run ended after the step in progress.
    """
    agents = [a.load_params() for a in scenario.agents]

    def on_step(t: int, _x: object) -> None:
        bar.update(1)
        if stop is not None and stop.is_set():
            raise RunInterruptedError(t)

    bar = tqdm(
        total=scenario.episode.steps,
        desc=scenario.name,
        unit="step",
        disable=not progress,
        leave=False,
    )
    t0 = time.perf_counter()
    try:
        result = run_episode(
            scenario.ids,
            scenario.starts(),
            scenario.goals(),
            agents,
            scenario.obstacles,
            scenario.limits,
            scenario.weights,
            scenario.episode,
            on_step=on_step,
        )
    finally:
        bar.close()
    return result, summarize(
        scenario, result, mode="in-process", wall_time_s=time.perf_counter() - t0
    )
