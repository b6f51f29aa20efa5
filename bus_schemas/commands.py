"""The operator's commands, in one table: the bus type (`bus_schemas.messages.CommandKind`), the
`coordinator` subcommands that send them and the agent's dispatch are all derived from it.

A row says who the command goes to, which `Command` field carries its value, whether it is a
safety command (sent even to a drone whose agent died, so without asking whether the agent is
alive), and at which priority it travels. The contract imports nothing of ours, so the priority
is named here and mapped to Zenoh's by the sender.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Target = Literal["agents", "deploy", "world"]
"""Who answers a command: the agents, the Crazyflie bridge (``deploy fly``), the world (which
takes a command for everyone only: an e-stop of everyone ends the episode)."""

Priority = Literal["real-time", "interactive-high"]
"""Zenoh's priority for the query (``zenoh.Priority.REAL_TIME``, ``INTERACTIVE_HIGH``)."""

Value = Literal["text", "number", "point"]
"""What the value on the command line is: a prior spec, one number, or x y z [m]."""

STATUS = "status"
SET_PRIOR = "set-prior"
SET_BETA = "set-beta"
SET_BUDGET = "set-budget"
SET_GOAL = "set-goal"
PAUSE = "pause"
RESUME = "resume"
LAND = "land"
ESTOP = "estop"


@dataclass(frozen=True)
class CommandSpec:
    """One row of the table.

    Attributes:
        kind: the command's name on the bus and on the command line.
        help: one line for ``coordinator KIND --help``.
        targets: who answers it, in the order it is sent (see `Target`).
        field: the `Command` field that carries its value (None: no value).
        value: how the command line spells that value; metavar: its names there.
        safety: sent to a drone whose agent is lost too (the bridge answers for it).
        priority: Zenoh's priority for it.
        ack_timeout_s: how long the sender waits for the acks by default.
        operator: a ``coordinator KIND`` subcommand (``status`` is asked by `coordinator status`
            through the agents' status topic instead).
    """

    kind: str
    help: str
    targets: tuple[Target, ...] = ("agents",)
    field: str | None = None
    value: Value | None = None
    metavar: tuple[str, ...] = ()
    safety: bool = False
    priority: Priority = "interactive-high"
    ack_timeout_s: float = 3.0
    operator: bool = True


COMMANDS: tuple[CommandSpec, ...] = (
    CommandSpec(STATUS, "an agent's mode and prior", operator=False),
    # An agent answers set-prior once it has loaded and checked the prior: the first informed
    # prior in an agent imports onnxruntime and loads its kernels (1-3 s on a loaded 2-core
    # machine). Every other command is answered at once.
    CommandSpec(
        SET_PRIOR,
        "swap an agent's prior at runtime",
        field="prior",
        value="text",
        metavar=("SPEC",),
        ack_timeout_s=10.0,
    ),
    CommandSpec(
        SET_BETA,
        "change an agent's rationality level (a fixed beta: drops a budget)",
        field="beta",
        value="number",
        metavar=("BETA",),
    ),
    CommandSpec(
        SET_BUDGET,
        "give an agent an information budget [bits] instead of a fixed beta",
        field="budget_bits",
        value="number",
        metavar=("BITS",),
    ),
    CommandSpec(
        SET_GOAL, "change an agent's goal", field="goal", value="point", metavar=("X", "Y", "Z")
    ),
    CommandSpec(PAUSE, "hold position and stop planning"),
    CommandSpec(RESUME, "plan again"),
    CommandSpec(LAND, "descend and stop", targets=("deploy", "agents"), safety=True),
    CommandSpec(
        ESTOP,
        "emergency stop, at once",
        targets=("deploy", "agents", "world"),
        safety=True,
        priority="real-time",
    ),
)

KINDS: tuple[str, ...] = tuple(c.kind for c in COMMANDS)
BY_KIND: dict[str, CommandSpec] = {c.kind: c for c in COMMANDS}
