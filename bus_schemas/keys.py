"""Every key expression of the bus, built in one place.

    ibr/world/map                 queryable: the `WorldMap`
    ibr/world/state               `WorldState`, every tick
    ibr/world/cmd                 queryable: `Command` to the world
    ibr/agent/<id>/plan[/<cell>]  `Plan`; with the coarse cell of the drone's position in the free
                                  clock, so that an agent subscribes to its neighbourhood only
    ibr/agent/<id>/status         `AgentStatus`
    ibr/agent/<id>/cmd            queryable: `Command` to the agent
    ibr/agent/<id>/alive          liveliness token
    ibr/deploy/cmd                queryable: `Command` (estop, land) to the Crazyflie bridge
    ibr/deploy/status             `DeployStatus`: each Crazyflie's phase, battery, link, supervisor

Agent ids are validated (`bus_schemas.ids`) before they become part of a key.
"""

from __future__ import annotations

import math

from bus_schemas.ids import InvalidAgentIdError, validate_agent_id

PREFIX = "ibr"
WORLD_MAP = f"{PREFIX}/world/map"
WORLD_STATE = f"{PREFIX}/world/state"
WORLD_CMD = f"{PREFIX}/world/cmd"
ALL_PLANS = f"{PREFIX}/agent/*/plan/**"  # every plan, with or without a cell
ALL_STATUS = f"{PREFIX}/agent/*/status"
ALL_ALIVE = f"{PREFIX}/agent/*/alive"
ALL_AGENT_CMDS = f"{PREFIX}/agent/*/cmd"
DEPLOY_CMD = f"{PREFIX}/deploy/cmd"
DEPLOY_STATUS = f"{PREFIX}/deploy/status"
DEPLOY_ALIVE = f"{PREFIX}/deploy/alive"
COMMAND_LOG = f"{PREFIX}/coordinator/cmd"  # each command sent, for recordings (no model bytes)


def plan(agent_id: str, cell: str | None = None) -> str:
    """The key of ``agent_id``'s plans, in ``cell`` (`cell_of`) when given."""
    base = f"{PREFIX}/agent/{validate_agent_id(agent_id)}/plan"
    return base if cell is None else f"{base}/{cell}"


def plans_of(agent_id: str) -> str:
    """Every plan key of ``agent_id``, in any cell (for access rules and subscriptions)."""
    return f"{plan(agent_id)}/**"


def plans_in(cell: str) -> str:
    """Every agent's plans published in ``cell``."""
    return f"{PREFIX}/agent/*/plan/{cell}"


def cell_of(x: float, y: float, size_m: float) -> str:
    """The coarse horizontal cell of a position [m]: ``c<i>_<j>`` with ``i = floor(x / size)``."""
    return f"c{math.floor(x / size_m)}_{math.floor(y / size_m)}"


def cells_around(x: float, y: float, size_m: float) -> list[str]:
    """The cell of (x, y) and its eight neighbours: with cells at least as wide as the reach,
    every drone within the reach of (x, y) publishes in one of them."""
    i, j = math.floor(x / size_m), math.floor(y / size_m)
    return [f"c{i + di}_{j + dj}" for di in (-1, 0, 1) for dj in (-1, 0, 1)]


def status(agent_id: str) -> str:
    return f"{PREFIX}/agent/{validate_agent_id(agent_id)}/status"


def alive(agent_id: str) -> str:
    return f"{PREFIX}/agent/{validate_agent_id(agent_id)}/alive"


def agent_cmd(agent_id: str) -> str:
    return f"{PREFIX}/agent/{validate_agent_id(agent_id)}/cmd"


def agent_of(key: str) -> str:
    """The agent id in an ``ibr/agent/<id>/...`` key.

    Raises:
        InvalidAgentIdError: the key is not an agent key or the id is invalid.
    """
    parts = str(key).split("/")
    plan_in_cell = len(parts) == 5 and parts[3] == "plan"
    if not (len(parts) == 4 or plan_in_cell) or parts[0] != PREFIX or parts[1] != "agent":
        raise InvalidAgentIdError(f"key {key!r} is not an agent key ({PREFIX}/agent/<id>/...)")
    return validate_agent_id(parts[2])


def canonical(key: str) -> str:
    """``key`` without a plan's cell: one name per agent's plans (recordings, logs)."""
    parts = str(key).split("/")
    return "/".join(parts[:4]) if len(parts) == 5 and parts[3] == "plan" else str(key)
