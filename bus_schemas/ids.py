"""Agent identifiers. An id becomes one chunk of a Zenoh key expression, so it must not hold
``/``, ``*``, ``$``, ``#``, ``?`` or be empty; the rule here is stricter and simple to read."""

from __future__ import annotations

import re

AGENT_ID_PATTERN = r"^[A-Za-z][A-Za-z0-9_-]{0,31}$"
_AGENT_ID = re.compile(AGENT_ID_PATTERN)


class InvalidAgentIdError(ValueError):
    """Raised when a string is not a valid agent id."""


def validate_agent_id(agent_id: object) -> str:
    """Return ``agent_id`` if it is valid, else raise `InvalidAgentIdError` saying why.

    Valid: 1 to 32 characters, a letter first, then letters, digits, ``_`` or ``-``.
    """
    if not isinstance(agent_id, str):
        raise InvalidAgentIdError(f"agent id must be a string, got {agent_id!r}")
    if not _AGENT_ID.fullmatch(agent_id):
        raise InvalidAgentIdError(
            f"agent id {agent_id!r} is invalid: use 1-32 letters, digits, '_' or '-', "
            "starting with a letter"
        )
    return agent_id
