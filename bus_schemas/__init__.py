"""The contract every process shares: message types, their codec, key expressions and agent
ids. It imports nothing of the project's but the limits (`ibr_limits`); the plumbing that
opens a session and receives messages is `runtime`."""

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
