"""Operator commands to a running agent: status, set-prior, set-beta, set-goal, pause, resume,
land and estop, received on its ``ibr/agent/<id>/cmd`` queryable and answered with a
`CommandAck`.

A new prior is built and checked here, on Zenoh's query thread, not on the planning path; it is
then swapped in under the node's control lock, which the planner takes once per update, so the
swap lands between two updates. A refused change leaves everything as it was. An ONNX model comes
inside the command (the agent may be on another computer), with its SHA-256; the agent checks
the hash, stores the file in its own cache folder and loads it from there.
"""

from __future__ import annotations

import hashlib
import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from agent.priors.spec import PriorSpec, PriorSpecError, parse_prior_spec
from bus_schemas import keys
from bus_schemas.messages import Command, CommandAck
from bus_schemas.process import answer_command

if TYPE_CHECKING:
    from agent.node import AgentNode

log = logging.getLogger("agent")


class CommandRefused(Exception):  # noqa: N818 - a refusal, reported in the ack, not an error
    """Raised inside the handler when a command cannot be applied; the message is the reason."""


class CommandHandler:
    """Applies commands to an `AgentNode`."""

    def __init__(self, node: AgentNode) -> None:
        self.node = node

    def on_query(self, query) -> None:
        node = self.node
        ack = answer_command(query, keys.agent_cmd(node.id), node.id, node.bad, self.apply)
        if ack.ok:
            node.publish_status()  # `coordinator status` sees the change at once

    def apply(self, cmd: Command) -> CommandAck:
        node = self.node
        if cmd.target not in (node.id, "*"):
            return CommandAck(
                cmd_id=cmd.cmd_id,
                agent_id=node.id,
                ok=False,
                message=f"command for {cmd.target!r}, this is {node.id!r}",
            )
        try:
            message = getattr(self, "_" + cmd.kind.replace("-", "_"))(cmd)
        except CommandRefused as e:
            log.warning("refused %s: %s", cmd.kind, e)
            return CommandAck(
                cmd_id=cmd.cmd_id,
                agent_id=node.id,
                ok=False,
                message=str(e)[:1000],
                prior_id=node.prior.prior_id,
            )
        log.info("applied %s: %s", cmd.kind, message)
        return CommandAck(
            cmd_id=cmd.cmd_id,
            agent_id=node.id,
            ok=True,
            message=message,
            prior_id=node.prior.prior_id,
        )

    # --- the commands --------------------------------------------------------------------------
    def _status(self, cmd: Command) -> str:
        return f"{self.node.mode}, prior {self.node.prior.prior_id}"

    def _set_prior(self, cmd: Command) -> str:
        node = self.node
        if not cmd.prior:
            raise CommandRefused("set-prior needs a prior spec")
        try:
            spec = parse_prior_spec_lazily(cmd.prior)
        except PriorSpecError as e:
            raise CommandRefused(str(e)) from None
        params = dict(spec.params)
        if cmd.model is not None:
            digest = hashlib.sha256(cmd.model).hexdigest()
            if cmd.model_sha256 != digest:
                raise CommandRefused(
                    f"model hash mismatch: the file hashes to {digest[:16]}..., "
                    f"the command says {str(cmd.model_sha256)[:16]}..."
                )
            if spec.kind != "informed":
                raise CommandRefused(f"a model file came with a {spec.kind!r} prior")
            path = node.model_cache / f"{digest}.onnx"
            path.write_bytes(cmd.model)
            params["model"] = str(path)
        try:
            prior = PriorSpec(
                spec.kind, tuple(params.items())
            ).build()  # loads and checks the model
        except (PriorSpecError, ValueError) as e:
            raise CommandRefused(str(e)) from None
        with node.ctl:
            old = node.prior.prior_id
            node.prior = prior
        return f"prior {old} -> {prior.prior_id}"

    def _set_beta(self, cmd: Command) -> str:
        if cmd.beta is None or not (math.isfinite(cmd.beta) and cmd.beta >= 0):
            raise CommandRefused(f"beta must be a finite number >= 0, got {cmd.beta}")
        with self.node.ctl:
            self.node.beta = float(cmd.beta)
        return f"beta {cmd.beta:g}"

    def _set_goal(self, cmd: Command) -> str:
        node = self.node
        if cmd.goal is None:
            raise CommandRefused("set-goal needs a goal")
        g = np.array(cmd.goal, dtype=np.float64)
        lo, hi = np.array(node.map.bounds[:3]), np.array(node.map.bounds[3:])
        r = node.map.drone_radius_m
        if not np.isfinite(g).all() or np.any(g - r < lo) or np.any(g + r > hi):
            raise CommandRefused(
                f"goal {tuple(g.tolist())} is outside the world's bounds "
                f"{tuple(lo.tolist())}..{tuple(hi.tolist())}"
            )
        with node.ctl:
            node.goal = g
        return f"goal {tuple(g.tolist())}"

    def _set_mode(self, mode: str, allowed_from: tuple[str, ...]) -> str:
        node = self.node
        with node.ctl:
            if node.mode not in allowed_from:
                raise CommandRefused(f"cannot go from {node.mode} to {mode}")
            node.mode = mode
        return mode

    def _pause(self, cmd: Command) -> str:
        return self._set_mode("paused", ("planning", "paused"))

    def _resume(self, cmd: Command) -> str:
        return self._set_mode("planning", ("paused", "planning"))

    def _land(self, cmd: Command) -> str:
        return self._set_mode("landing", ("planning", "paused", "landing"))

    def _estop(self, cmd: Command) -> str:
        return self._set_mode("stopped", ("planning", "paused", "landing", "stopped", "waiting"))


def parse_prior_spec_lazily(text: str) -> PriorSpec:
    """Parse a spec without building it: its model file travels in the command, and the path in
    the text is the operator's, which need not exist on this computer."""
    kind, _, rest = text.partition(":")
    if kind.strip() == "informed" and "model=" in rest:
        parts = [p for p in rest.split(",") if not p.strip().startswith("model=")]
        text = kind + (":" + ",".join(parts) if parts else "")
    return parse_prior_spec(text)
