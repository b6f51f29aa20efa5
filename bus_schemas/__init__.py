"""The contract every process shares: identifiers now; message types and key expressions next.

This package imports nothing of the project's.
"""

from bus_schemas.ids import AGENT_ID_PATTERN, InvalidAgentIdError, validate_agent_id

__all__ = ["AGENT_ID_PATTERN", "InvalidAgentIdError", "validate_agent_id"]
