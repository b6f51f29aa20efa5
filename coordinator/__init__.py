"""The control plane for people: the `coordinator` command line and, for a lab's own scripts,
its Python API (`coordinator.team`): ``from coordinator import Team``.

The API's names load on first use, so that ``import coordinator.record`` (or the command line's
light subcommands) does not pay for the launcher."""

from __future__ import annotations

from typing import Any

API = (
    "Team",
    "Drone",
    "TeamStatus",
    "AgentRecord",
    "RunSummary",
    "AgentResult",
    "TeamError",
    "CommandRefusedError",
    "WaitTimeoutError",
)
__all__ = list(API)


def __getattr__(name: str) -> Any:
    if name in API:
        from coordinator import records, team  # the launcher and the planner load with them

        return getattr(records, name, None) or getattr(team, name)
    raise AttributeError(f"module 'coordinator' has no attribute {name!r}")
