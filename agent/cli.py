"""`agent`: one bounded-rational planning process per drone.

    agent --id cf1 [--scenario swap-gap] [--beta B] [--prior SPEC] [--goal X Y Z] [--seed N]
          [--samples D] [bus flags]

The agent fetches the world map by query and builds itself from it: its start, goal, beta,
prior and D, the world's obstacles, the dynamics and the run's seed all come from the map (the
command-line values override the map's for this agent). It reads no scenario file: ``--scenario``
names the scenario the world on the bus must be flying, as the world's map names it. The loop
itself is `agent.node`'s. SIGINT or SIGTERM stops it within a second.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated

import tyro

from agent.node import LoopConfig, run_agent
from agent.settings import AgentOverrides, AgentStartError
from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
from runtime.process import stop_on_signals
from runtime.session import BusConfigError, BusFlags, BusFlagsArg


@dataclass(frozen=True)
class NodeConfig:
    """Options of `agent`; each field's docstring is its --help text."""

    id: Annotated[str, tyro.conf.arg(metavar="ID")]
    """this agent's id, as in the world's map"""
    scenario: Annotated[
        str | None, tyro.conf.arg(metavar="NAME", help_behavior_hint="(default: any)")
    ] = None
    """refuse a world that flies another scenario (its name, as in the world's map)"""
    overrides: Annotated[AgentOverrides, tyro.conf.OmitArgPrefixes] = field(
        default_factory=AgentOverrides
    )
    loop: Annotated[LoopConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=LoopConfig)
    bus: BusFlagsArg = field(default_factory=BusFlags)
    verbose: Annotated[bool, tyro.conf.arg(aliases=("-v",))] = False
    """log more"""

    def __post_init__(self) -> None:
        """Refuses a bad id or a scenario file before the bus is asked anything.

        Raises:
            InvalidAgentIdError, ValueError: naming the flag and what arrived.
        """
        validate_agent_id(self.id)
        if self.scenario is not None and self.scenario.endswith(".toml"):
            raise ValueError(
                f"--scenario {self.scenario}: expected a scenario's name, as the world's map "
                "says it, got a file (agents read no scenario file)"
            )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `agent` console script: exit 0 when stopped or done, 2 when the
    agent cannot start (a bad flag, no world map, not in the map)."""
    cfg = tyro.cli(
        NodeConfig,
        args=argv,
        prog="agent",
        description=__doc__,
        config=(tyro.conf.FlagCreatePairsOff,),
    )
    logging.basicConfig(
        level=logging.INFO if cfg.verbose else logging.WARNING,
        format=f"%(asctime)s agent {cfg.id} %(levelname)s %(message)s",
    )
    try:
        bus = cfg.bus.to_bus(identity=cfg.id)
        with stop_on_signals() as stop:
            run_agent(
                cfg.id,
                bus,
                stop,
                overrides=cfg.overrides,
                loop=cfg.loop,
                scenario=cfg.scenario,
            )
    except (AgentStartError, BusConfigError, InvalidAgentIdError) as e:
        print(f"agent: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
