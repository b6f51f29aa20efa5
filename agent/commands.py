"""Operator commands to a running agent: status, set-prior, set-beta, set-budget, set-goal,
pause, resume, land and estop, received on its ``ibr/agent/<id>/cmd`` queryable and answered with a
`CommandAck`.

The handler decodes and checks a command, then calls the agent's own controls (`Controls`):
``set_prior``, ``set_beta``, ``set_goal`` and ``set_mode``, each of which swaps one setting
between two planning updates. A new prior is loaded and checked here, on Zenoh's query thread,
not on the planning path. A refused change leaves everything as it was. An ONNX model comes
inside the command (the agent may be on another computer), with its SHA-256; the handler checks
the hash, stores the file in the agent's cache folder and loads it from there.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from agent.planner.budget import check_budget
from agent.priors.base import Prior
from agent.priors.spec import PriorSpecError, parse_prior_spec
from bus_schemas import keys
from bus_schemas.commands import (
    ESTOP,
    LAND,
    PAUSE,
    RESUME,
    SET_BETA,
    SET_BUDGET,
    SET_GOAL,
    SET_PRIOR,
    STATUS,
)
from bus_schemas.messages import Command, CommandAck
from ibr_limits import LimitError, check_beta, check_point
from runtime.process import BadMessages, answer_command

log = logging.getLogger("agent")


class CommandRefused(Exception):  # noqa: N818 - a refusal, reported in the ack, not an error
    """Raised inside the handler when a command cannot be applied; the message is the reason."""


class Controls(Protocol):
    """What the handler needs of an agent: its identity and its operator controls.

    Each ``set_*`` applies between two planning updates; ``set_goal`` and ``set_mode`` raise
    ValueError with the reason when the value or the transition is not allowed.
    """

    id: str
    bad: BadMessages
    model_cache: Path

    @property
    def prior(self) -> Prior: ...

    @property
    def mode(self) -> str: ...

    def set_prior(self, prior: Prior) -> str: ...

    def set_beta(self, beta: float) -> None: ...

    def set_budget(self, bits: float) -> None: ...

    def set_goal(self, goal: tuple[float, float, float]) -> None: ...

    def set_mode(self, mode: str) -> None: ...

    def publish_status(self) -> None: ...


class CommandHandler:
    """Applies commands to an agent through its `Controls`."""

    def __init__(self, agent: Controls) -> None:
        self.agent = agent
        # Every kind of bus_schemas.commands that goes to the agents (a test checks the table).
        self.handlers: dict[str, Callable[[Command], str]] = {
            STATUS: self._status,
            SET_PRIOR: self._set_prior,
            SET_BETA: self._set_beta,
            SET_BUDGET: self._set_budget,
            SET_GOAL: self._set_goal,
            PAUSE: self._pause,
            RESUME: self._resume,
            LAND: self._land,
            ESTOP: self._estop,
        }

    def on_query(self, query) -> None:
        a = self.agent
        ack = answer_command(query, keys.agent_cmd(a.id), a.id, a.bad, self.apply)
        if ack.ok:
            a.publish_status()  # `coordinator status` sees the change at once

    def apply(self, cmd: Command) -> CommandAck:
        a = self.agent
        if cmd.target not in (a.id, "*"):
            return CommandAck(
                cmd_id=cmd.cmd_id,
                agent_id=a.id,
                ok=False,
                message=f"command for {cmd.target!r}, this is {a.id!r}",
            )
        try:
            message = self.handlers[cmd.kind](cmd)
        except CommandRefused as e:
            log.warning("refused %s: %s", cmd.kind, e)
            ok, message = False, str(e)[:1000]
        else:
            log.info("applied %s: %s", cmd.kind, message)
            ok = True
        return CommandAck(
            cmd_id=cmd.cmd_id, agent_id=a.id, ok=ok, message=message, prior_id=a.prior.prior_id
        )

    # --- the commands --------------------------------------------------------------------------
    def _status(self, cmd: Command) -> str:
        return f"{self.agent.mode}, prior {self.agent.prior.prior_id}"

    def _set_prior(self, cmd: Command) -> str:
        if not cmd.prior:
            raise CommandRefused("set-prior needs a prior spec")
        try:
            spec = parse_prior_spec(cmd.prior)
            shown = str(spec)  # the operator's text: their file name, not this agent's copy
            if cmd.model is not None:
                if spec.kind != "informed":
                    raise CommandRefused(f"a model file came with a {spec.kind!r} prior")
                spec = spec.with_model(str(self._store_model(cmd)))
                shown += f" (model sha256 {str(cmd.model_sha256)[:12]})"
            prior = spec.load()  # loads and checks the model, off the planning path
        except PriorSpecError as e:
            raise CommandRefused(str(e)) from None
        old = self.agent.set_prior(prior)
        return f"prior {old} -> {shown}"

    def _store_model(self, cmd: Command) -> Path:
        assert cmd.model is not None
        digest = hashlib.sha256(cmd.model).hexdigest()
        if cmd.model_sha256 != digest:
            raise CommandRefused(
                f"model hash mismatch: the file hashes to {digest[:16]}..., "
                f"the command says {str(cmd.model_sha256)[:16]}..."
            )
        path = self.agent.model_cache / f"{digest}.onnx"
        path.write_bytes(cmd.model)
        return path

    def _set_beta(self, cmd: Command) -> str:
        try:
            beta = check_beta(cmd.beta)
        except LimitError as e:
            raise CommandRefused(str(e)) from None
        self.agent.set_beta(beta)
        return f"beta {beta:g}"

    def _set_budget(self, cmd: Command) -> str:
        try:
            bits = check_budget(cmd.budget_bits, "budget")
        except (TypeError, ValueError) as e:
            raise CommandRefused(str(e)) from None
        self.agent.set_budget(bits)
        return f"budget {bits:g} bits"

    def _set_goal(self, cmd: Command) -> str:
        if cmd.goal is None:
            raise CommandRefused("set-goal needs a goal")
        try:
            goal = check_point(cmd.goal, "goal")
            self.agent.set_goal(goal)
        except ValueError as e:  # LimitError too
            raise CommandRefused(str(e)) from None
        return f"goal {goal}"

    def _mode(self, mode: str) -> str:
        try:
            self.agent.set_mode(mode)
        except ValueError as e:
            raise CommandRefused(str(e)) from None
        return mode

    def _pause(self, cmd: Command) -> str:
        return self._mode("paused")

    def _resume(self, cmd: Command) -> str:
        return self._mode("planning")

    def _land(self, cmd: Command) -> str:
        return self._mode("landing")

    def _estop(self, cmd: Command) -> str:
        return self._mode("stopped")
