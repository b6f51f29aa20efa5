"""The contract every process shares: message types, their codec, key expressions, agent ids,
and the helper that opens a Zenoh session. It imports nothing else of the project's."""

from bus_schemas.ids import AGENT_ID_PATTERN, InvalidAgentIdError, validate_agent_id
from bus_schemas.messages import (
    SCHEMA_VERSION,
    AgentEntry,
    AgentStatus,
    Array,
    Command,
    CommandAck,
    DroneState,
    Plan,
    SchemaError,
    WorldMap,
    WorldState,
    decode,
    encode,
)

__all__ = [
    "AGENT_ID_PATTERN",
    "SCHEMA_VERSION",
    "AgentEntry",
    "AgentStatus",
    "Array",
    "Command",
    "CommandAck",
    "DroneState",
    "InvalidAgentIdError",
    "Plan",
    "SchemaError",
    "WorldMap",
    "WorldState",
    "decode",
    "encode",
    "validate_agent_id",
]
