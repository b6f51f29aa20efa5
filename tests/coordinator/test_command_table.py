"""The table of command kinds (`bus_schemas.commands`) is the one list: the bus type, the
coordinator's subcommands and the agent's dispatch are all derived from it."""

import typing

import pytest

from agent.commands import CommandHandler
from bus_schemas import keys
from bus_schemas.commands import BY_KIND, COMMANDS, KINDS
from bus_schemas.messages import Command, CommandKind
from coordinator.cli import SUBCOMMANDS, main, parse_args
from coordinator.ops import command_keys
from coordinator.opscli import AGENT_COMMANDS, build


def test_the_bus_type_is_the_table():
    assert typing.get_args(CommandKind) == KINDS


def test_every_operator_kind_is_a_subcommand_and_nothing_else_is_sent():
    assert list(AGENT_COMMANDS) == [c.kind for c in COMMANDS if c.operator]
    assert set(AGENT_COMMANDS) <= set(SUBCOMMANDS)


def test_the_agent_handles_every_kind_that_goes_to_the_agents():
    class Agent:
        id = "cf1"

    handled = set(CommandHandler(Agent()).handlers)
    assert handled == {c.kind for c in COMMANDS if "agents" in c.targets}


@pytest.mark.parametrize(
    ("kind", "target", "expected"),
    [
        ("estop", "*", [keys.DEPLOY_CMD, keys.ALL_AGENT_CMDS, keys.WORLD_CMD]),
        ("estop", "cf1", [keys.DEPLOY_CMD, keys.agent_cmd("cf1")]),
        ("land", "*", [keys.DEPLOY_CMD, keys.ALL_AGENT_CMDS]),
        ("pause", "cf1", [keys.agent_cmd("cf1")]),
    ],
)
def test_a_command_goes_where_its_row_says(kind, target, expected):
    assert command_keys(Command(cmd_id=1, kind=kind, target=target)) == expected
    assert BY_KIND[kind].safety == (kind in ("estop", "land"))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["pause"], "give one AGENT or --all"),
        (["set-beta", "cf1"], "set-beta: give BETA"),
        (["set-beta", "--all", "x"], "BETA: 'x' is not a number"),
        (["set-goal", "cf1", "1", "2"], "set-goal: give X Y Z"),
        (["set-beta", "cf1", "-1"], "BETA"),
    ],
)
def test_bad_command_lines_exit_2_before_the_bus(argv, message, capsys):
    assert main([*argv, "--connect", "tcp/127.0.0.1:1"]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "fields"),
    [
        (["set-beta", "--all", "0.3"], {"target": "*", "beta": 0.3}),
        (["set-beta", "cf2", "0.3"], {"target": "cf2", "beta": 0.3}),
        (["set-goal", "--all", "1", "2", "3"], {"target": "*", "goal": (1.0, 2.0, 3.0)}),
        (["set-goal", "cf1", "8", "3", "1.5"], {"target": "cf1", "goal": (8.0, 3.0, 1.5)}),
        (["set-prior", "--all", "uniform"], {"target": "*", "prior": "uniform:half_width=1,eps=0"}),
        (["estop", "--all"], {"target": "*", "kind": "estop"}),
    ],
)
def test_command_lines_build_their_commands(argv, fields):
    cmd = build(parse_args(argv))
    assert {k: getattr(cmd, k) for k in fields} == fields
