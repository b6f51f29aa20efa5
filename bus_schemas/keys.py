"""Every key expression of the bus, built in one place.

    ibr/world/map                 queryable: the `WorldMap`
    ibr/world/state               `WorldState`, every tick
    ibr/world/cmd                 queryable: `Command` to the world
    ibr/agent/<id>/plan           `Plan`
    ibr/agent/<id>/status         `AgentStatus`
    ibr/agent/<id>/cmd            queryable: `Command` to the agent
    ibr/agent/<id>/alive          liveliness token
    ibr/deploy/cmd                queryable: `Command` (estop, land) to the Crazyflie bridge
    ibr/deploy/status             `DeployStatus`: each Crazyflie's phase, battery, link, supervisor

Agent ids are validated (`bus_schemas.ids`) before they become part of a key.
"""

from __future__ import annotations

from bus_schemas.ids import InvalidAgentIdError, validate_agent_id

PREFIX = "ibr"
WORLD_MAP = f"{PREFIX}/world/map"
WORLD_STATE = f"{PREFIX}/world/state"
WORLD_CMD = f"{PREFIX}/world/cmd"
ALL_PLANS = f"{PREFIX}/agent/*/plan"
ALL_STATUS = f"{PREFIX}/agent/*/status"
ALL_ALIVE = f"{PREFIX}/agent/*/alive"
ALL_AGENT_CMDS = f"{PREFIX}/agent/*/cmd"
DEPLOY_CMD = f"{PREFIX}/deploy/cmd"
DEPLOY_STATUS = f"{PREFIX}/deploy/status"
DEPLOY_ALIVE = f"{PREFIX}/deploy/alive"


def plan(agent_id: str) -> str:
    return f"{PREFIX}/agent/{validate_agent_id(agent_id)}/plan"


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
    if len(parts) != 4 or parts[0] != PREFIX or parts[1] != "agent":
        raise InvalidAgentIdError(f"key {key!r} is not an agent key ({PREFIX}/agent/<id>/...)")
    return validate_agent_id(parts[2])
