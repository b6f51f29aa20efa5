"""`sim-world`: the world process. It serves the map, steps the simulation every ``dt``, applies
each drone's latest plan and publishes the state every tick.

    sim-world --scenario swap-gap [--clock free|lockstep] [--record run.json] [bus flags]

Clocks:

- ``free`` (default, as in flight): ticks follow the wall clock; each drone executes its latest
  plan shifted by the plan's age (the step ``tick - plan.tick``); a drone without a fresh plan
  holds its position.
- ``lockstep`` (reproducible runs): before stepping, the world waits for every live agent's
  final plan for the current tick (IBR round N_IBR), up to ``--deadline-s``.

The episode ends when every drone is at its goal (if the scenario stops at the goal) or after T
steps. The run record (JSON) holds the trajectory and what happened on the way.

`coordinator launch` hands the world the scenario it resolved, as a file (`scenario.resolved`);
started by hand, the world takes the same overrides (``--seed``, ``--samples`` ...) and applies
them as the launcher does, with `Scenario.with_overrides`.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
from collections.abc import Sequence

import tyro

from runtime.process import stop_on_signals
from runtime.session import BusConfigError
from scenario.files import Scenario, ScenarioError, load_scenario
from sim_world.config import WorldConfig, WorldConfigError
from sim_world.episode import WorldRun
from sim_world.mocap import MocapError

__all__ = ["WorldConfig", "WorldRun", "main", "run_world"]  # the process's API, in one place

EXIT_OK, EXIT_USAGE, EXIT_INTERRUPTED = 0, 2, 130


def run_world(cfg: WorldConfig, scenario: Scenario, stop: threading.Event) -> dict:
    """Run the episode on the bus; return the run record."""
    return WorldRun(cfg, scenario, stop).run()


def parse_args(argv: Sequence[str] | None = None) -> WorldConfig:
    """`sim-world`'s command line, generated from `WorldConfig` (exits 2 on bad input)."""
    return tyro.cli(WorldConfig, args=argv, prog="sim-world", description=__doc__)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `sim-world` console script."""
    cfg = parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if cfg.verbose else logging.WARNING,
        format="%(asctime)s sim-world %(levelname)s %(message)s",
    )
    try:
        cfg.check()
        bus = cfg.bus.to_bus(identity="world")
        scenario = load_scenario(cfg.scenario).with_overrides(cfg.resolved_overrides())
        with stop_on_signals() as stop:
            record = WorldRun(cfg, scenario, stop, bus).run()
    except (WorldConfigError, ScenarioError, BusConfigError, MocapError) as e:
        print(f"sim-world: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    if cfg.record is not None:
        cfg.record.write_text(json.dumps(record))
    print(
        f"sim-world: {scenario.name} ended after {record['steps']} steps: {record['reason']}"
        + (
            f"; run record in {cfg.record} (coordinator summary {cfg.record})" if cfg.record else ""
        ),
        file=sys.stderr,
    )
    return EXIT_INTERRUPTED if record["reason"] == "interrupted" else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
