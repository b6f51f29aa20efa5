"""`coordinator`: the command line for people.

    coordinator launch SCENARIO [--in-process | --lockstep | --sitl] [--json] [--plot out.png]
                       [--record run.mcap] [--seed N] [--samples D] [--prior SPEC]
                       [--order sequential|simultaneous] [--beta B] [--steps T]
    coordinator bus                                  # the embedded router, for runs by hand
    coordinator status | watch                       # the team on the bus
    coordinator set-prior | set-beta | set-budget | set-goal AGENT ...
    coordinator pause | resume | land | estop AGENT|--all
    coordinator record FILE | plot FILE | summary FILE
    coordinator scenarios

SCENARIO is a shipped scenario's name (``coordinator scenarios`` lists them) or a TOML file.
Exit codes of `launch`: 0 the run completed (whatever its outcome; read ``success``), 2 bad
input, 3 a part the run needs died (the world): the summary covers what was flown and its
``end_reason`` says when, 130 interrupted (Ctrl-C). The operator commands' codes are in
`coordinator.opscli`. Every subcommand's command line is generated (tyro) from its dataclass;
the agent commands' from the table of `bus_schemas.commands`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import json
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from coordinator.certificates import KeysError, add_agents, init_keys, load_keys
from coordinator.inprocess import RunInterruptedError, run_in_process
from coordinator.launch import (
    DistributedRun,
    LaunchError,
    launch_keys,
    run_distributed,
    sitl_mocap_args,
)
from coordinator.opscli import (
    AGENT_COMMANDS,
    ExportArgs,
    OpArgs,
    PlotArgs,
    RecordArgs,
    StatusArgs,
    SummaryArgs,
    ViewArgs,
    WatchArgs,
    run_op,
)
from coordinator.sitl import AGENT_NICE_SITL
from coordinator.summary import format_summary
from runtime.process import stop_on_signals
from runtime.security import tls_endpoint
from runtime.session import DEFAULT_ENDPOINT, BusConfigError, open_session, router_config
from scenario.files import Scenario, ScenarioError, load_scenario, shipped_scenarios
from scenario.overrides import Overrides, OverridesArg

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_PART_LOST = 3  # a process the run needs (the world) died; the summary covers what was flown
EXIT_INTERRUPTED = 130
Plain = tyro.conf.FlagCreatePairsOff  # a boolean is a plain --flag
Positional = tyro.conf.Positional


def _stderr_is_terminal() -> bool:
    return sys.stderr.isatty()


@dataclass(frozen=True)
class LaunchConfig:
    """fly a scenario in simulation and print a summary"""

    scenario: Annotated[str, Positional, tyro.conf.arg(metavar="SCENARIO")]
    """shipped scenario name or path to a TOML file"""
    in_process: Annotated[bool, Plain] = False
    """plan every agent in this process"""
    json: Annotated[bool, Plain] = False
    """print the summary as one JSON object"""
    plot: Annotated[Path | None, tyro.conf.arg(metavar="PNG")] = None
    """write the trajectories to this PNG"""
    overrides: OverridesArg = dataclasses.field(default_factory=Overrides)
    progress: Annotated[
        bool, tyro.conf.arg(help_behavior_hint="(default: when stderr is a terminal)")
    ] = dataclasses.field(default_factory=_stderr_is_terminal)
    """progress bar on stderr"""
    lockstep: Annotated[bool, Plain] = False
    """distributed: the world waits for every agent's plan each tick (reproducible)"""
    view: Annotated[bool, Plain] = False
    """distributed: show the run in the rerun viewer"""
    view_save: Annotated[Path | None, tyro.conf.arg(metavar="RRD")] = None
    """distributed: save the view"""
    secure: Annotated[bool, Plain] = False
    """distributed: a secured bus (mutual TLS, ACL); fresh keys unless --keys"""
    keys: Annotated[Path | None, tyro.conf.arg(metavar="DIR")] = None
    """with --secure: this key set (coordinator keys)"""
    sitl: Annotated[bool, Plain] = False
    """fly simulated Crazyflies through cflib and the deploy bridge (docs/deploy.md)"""
    sitl_mocap: Annotated[str, tyro.conf.arg(metavar="FLAGS")] = ""
    """with --sitl: the simulated motion capture's imperfections, as sim_crazyflie's --mocap-*
    flags after '=' (e.g. --sitl-mocap='--mocap-noise-m 0.005 --mocap-dropout 0.2')"""
    radios: int = 0
    """with --sitl: the drones on N simulated Crazyradios (cflib's radio driver, a shared packet
    budget: docs/deploy.md "Simulated radios"); 0: one udp:// link per drone"""
    radio_loss: Annotated[str, tyro.conf.arg(metavar="LOSS[,LOSS...]")] = ""
    """with --radios: the chance that a packet or its ack is lost on radio 0, 1, ... (e.g. 0.1:
    10% on radio 0 only)"""
    agent_nice: Annotated[int | None, tyro.conf.arg(metavar="N")] = None
    """distributed: the agents' CPU niceness, 0..19 (default: 10 with --sitl, so that the bridge
    and the simulated hardware go first on a small machine; else 0)"""
    listen: Annotated[str, tyro.conf.arg(metavar="ENDPOINT")] = DEFAULT_ENDPOINT
    """distributed: where the embedded bus listens"""
    record: Annotated[Path | None, tyro.conf.arg(metavar="MCAP")] = None
    """distributed: record every bus message"""
    run_dir: Annotated[Path | None, tyro.conf.arg(metavar="DIR")] = None
    """distributed: keep the run's files in this folder (each process's log, the resolved
    scenario; with --sitl the fleet file, the flight summary and the vehicles' events)"""
    no_stop_at_goal: Annotated[bool, Plain] = False
    """keep flying once every drone is at its goal (until --steps, land or estop): a live team to
    operate"""


@dataclass(frozen=True)
class BusArgs:
    """run the embedded bus (a Zenoh router) until Ctrl-C

    For agents and worlds started by hand.
    """

    listen: Annotated[str, tyro.conf.arg(metavar="ENDPOINT")] = DEFAULT_ENDPOINT
    """where to listen"""
    keys: Annotated[Path | None, tyro.conf.arg(metavar="DIR")] = None
    """secure it: mutual TLS and the ACL of this key set"""


@dataclass(frozen=True)
class KeysArgs:
    """make the certificates of a secured bus

    A CA and one certificate and key per identity (coordinator, world, deploy, router, each
    agent); keys are readable by their owner only.
    """

    action: Annotated[Literal["init", "add"], Positional]
    """init a key set, or add agents"""
    dir: Annotated[Path, Positional, tyro.conf.arg(metavar="DIR")]
    """the key set's folder"""
    agents: Annotated[str | None, tyro.conf.arg(metavar="IDS")] = None
    """agent ids, comma-separated: cf1,cf2,..."""
    host: Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="HOST")] = ()
    """init: a host name or IP the router is reached at (besides 127.0.0.1), repeatable"""
    force: Annotated[bool, Plain] = False
    """replace existing files"""


@dataclass(frozen=True)
class ScenariosArgs:
    """list the shipped scenarios"""


class CliError(Exception):
    """Raised for bad command-line input; the message is printed and the exit code is 2."""


def check_launch(cfg: LaunchConfig) -> None:
    """Refuse options that contradict each other, naming the flags.

    Raises:
        CliError: two options that do not go together, or a missing output folder.
    """
    if not cfg.in_process and cfg.overrides.order == "sequential":
        raise CliError(
            "--order sequential needs --in-process: agents in separate processes answer each "
            "other's previous plans (the simultaneous order)"
        )
    if cfg.in_process and cfg.record is not None:
        raise CliError("--record records the bus: drop --in-process")
    if cfg.in_process and cfg.lockstep:
        raise CliError(
            "--lockstep selects the distributed world's clock; drop it with --in-process"
        )
    if (cfg.view or cfg.view_save) and cfg.in_process:
        raise CliError("--view shows the bus of a distributed run: drop --in-process")
    if cfg.view_save is not None and not cfg.view_save.parent.is_dir():
        raise CliError(f"--view-save: folder {str(cfg.view_save.parent)!r} does not exist")
    if (cfg.secure or cfg.keys) and cfg.in_process:
        raise CliError("--secure secures the bus of a distributed run: drop --in-process")
    if cfg.keys is not None and not cfg.secure:
        raise CliError("--keys selects the key set of --secure: add --secure")
    if cfg.sitl and (cfg.in_process or cfg.lockstep):
        raise CliError(
            "--sitl flies simulated Crazyflies in real time: drop --in-process and --lockstep"
        )
    if cfg.run_dir is not None and cfg.in_process:
        raise CliError("--run-dir keeps the files of a distributed run: drop --in-process")
    agent_nice(cfg)
    if cfg.run_dir is not None and cfg.run_dir.exists() and not cfg.run_dir.is_dir():
        raise CliError(f"--run-dir: {str(cfg.run_dir)!r} is a file, not a folder")
    radio_losses(cfg)
    if cfg.sitl_mocap and not cfg.sitl:
        raise CliError("--sitl-mocap sets the simulated motion capture: add --sitl")
    try:
        sitl_mocap_args(cfg.sitl_mocap)
    except LaunchError as e:
        raise CliError(str(e)) from None
    if cfg.plot is not None and not cfg.plot.parent.is_dir():
        raise CliError(f"--plot: folder {str(cfg.plot.parent)!r} does not exist")
    needs = [(cfg.sitl, "--sitl", "cflib", "deploy"), (cfg.view or cfg.view_save, "--view", "rerun",
             "view")]  # fmt: skip
    for wanted, flag, module, extra in needs:
        if wanted and importlib.util.find_spec(module) is None:  # before anything starts
            raise CliError(f"{flag} needs {module}: pip install -e '.[{extra}]'")


def radio_losses(cfg: LaunchConfig) -> tuple[float, ...]:
    """The loss of each simulated radio (``--radio-loss``), checked with ``--radios``.

    Raises:
        CliError: ``--radios`` without ``--sitl`` or out of 0..16, a loss that is not a number
            within 0..1, or more losses than radios.
    """
    if cfg.radios and not cfg.sitl:
        raise CliError("--radios sets the simulated Crazyradios of --sitl: add --sitl")
    if not 0 <= cfg.radios <= 16:
        raise CliError(f"--radios must be within 0..16, got {cfg.radios}")
    if cfg.radio_loss and not cfg.radios:
        raise CliError("--radio-loss sets the loss of the simulated radios: add --radios N")
    try:
        losses = tuple(float(x) for x in cfg.radio_loss.split(",")) if cfg.radio_loss else ()
    except ValueError:
        raise CliError(f"--radio-loss: expected LOSS[,LOSS...], got {cfg.radio_loss!r}") from None
    if any(not 0.0 <= x < 1.0 for x in losses) or len(losses) > cfg.radios:
        raise CliError(
            f"--radio-loss: one loss within 0..1 (1 excluded) per radio, at most {cfg.radios}, "
            f"got {cfg.radio_loss!r}"
        )
    return losses


def agent_nice(cfg: LaunchConfig) -> int:
    """The agents' CPU niceness (``--agent-nice``; by default `AGENT_NICE_SITL` with --sitl).

    Raises:
        CliError: out of 0..19, or given to an in-process run.
    """
    if cfg.agent_nice is None:
        return AGENT_NICE_SITL if cfg.sitl else 0
    if cfg.in_process:
        raise CliError("--agent-nice sets the agent processes' priority: drop --in-process")
    if not 0 <= cfg.agent_nice <= 19:
        raise CliError(f"--agent-nice must be within 0..19, got {cfg.agent_nice}")
    return cfg.agent_nice


def resolve_scenario(cfg: LaunchConfig) -> Scenario:
    """The scenario the run flies: loaded once, with the overrides applied (and, distributed,
    the simultaneous order, which is the only one agents in separate processes can play).

    Raises:
        CliError: the scenario cannot be loaded or an override is bad.
    """
    try:
        overrides = cfg.overrides
        if cfg.no_stop_at_goal:
            overrides = dataclasses.replace(overrides, stop_at_goal=False)
        scenario = load_scenario(cfg.scenario).with_overrides(overrides)
    except ScenarioError as e:
        raise CliError(str(e)) from None
    return scenario if cfg.in_process else scenario.with_overrides(order="simultaneous")


def launch(cfg: LaunchConfig) -> int:
    """Run `coordinator launch`; return the exit code."""
    check_launch(cfg)
    scenario = resolve_scenario(cfg)
    try:
        with stop_on_signals() as stop, contextlib.ExitStack() as stack:
            if cfg.in_process:
                _, summary = run_in_process(scenario, progress=cfg.progress, stop=stop)
            else:
                run = DistributedRun(
                    scenario=scenario,
                    lockstep=cfg.lockstep,
                    endpoint=cfg.listen,
                    progress=cfg.progress,
                    record=cfg.record,
                    sitl=cfg.sitl,
                    sitl_mocap=sitl_mocap_args(cfg.sitl_mocap),
                    radios=cfg.radios,
                    radio_loss=radio_losses(cfg),
                    keys_dir=stack.enter_context(_run_keys(cfg, scenario.ids)),
                    view=cfg.view,
                    view_save=cfg.view_save,
                    run_dir=cfg.run_dir,
                    agent_nice=agent_nice(cfg),
                )
                if run.keys_dir is not None:
                    _say_how_to_reach(run, kept=cfg.keys is not None)
                try:
                    _, summary = run_distributed(run, stop)
                except LaunchError as e:
                    raise CliError(str(e)) from None
    except (RunInterruptedError, KeyboardInterrupt) as e:
        print(f"coordinator: {str(e) or 'interrupted'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if cfg.plot is not None:
        from coordinator.plot import plot_summary  # matplotlib (about 0.6 s): only to draw

        plot_summary(scenario, summary, cfg.plot)
    if cfg.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary))
        if cfg.plot is not None:
            print(f"plot written to {cfg.plot}")
        if cfg.view_save is not None:
            print(f"view saved to {cfg.view_save} (rerun {cfg.view_save})")
    if summary.get("part_lost"):
        return EXIT_PART_LOST
    return EXIT_INTERRUPTED if summary.get("end_reason") == "interrupted" else EXIT_OK


def _say_how_to_reach(run: DistributedRun, *, kept: bool) -> None:
    """On a secured launch, where its keys are and the exact commands that reach it: a plain
    `coordinator status` cannot (the bus is TLS only), and an operator who cannot e-stop the
    run must not find that out when it matters."""
    tls = tls_endpoint(run.endpoint)
    flags = f"--connect {tls} --keys {run.keys_dir}"
    where = "kept after the run" if kept else "removed when the run ends"
    print(
        f"coordinator: secured bus on {tls} (mutual TLS, the router's ACL); keys in "
        f"{run.keys_dir} ({where}). From another terminal:\n"
        f"  coordinator status {flags}\n"
        f"  coordinator estop --all {flags}",
        file=sys.stderr,
        flush=True,
    )


@contextlib.contextmanager
def _run_keys(cfg: LaunchConfig, agents: list[str]) -> Iterator[Path | None]:
    """`coordinator.launch.launch_keys` for the command line: its errors are bad input."""
    try:
        with launch_keys(cfg.secure, cfg.keys, agents) as folder:
            yield folder
    except LaunchError as e:
        raise CliError(str(e)) from None


def run_bus(args: BusArgs) -> int:
    """`coordinator bus`: host the router until SIGINT or SIGTERM; with ``--keys``, secured:
    clients must present a certificate of that key set's CA, and the ACL gives each identity
    only its own rights (docs/security.md)."""
    agents: tuple[str, ...] = ()
    if args.keys is not None:
        try:
            agents = tuple(load_keys(args.keys).agents)
        except KeysError as e:
            raise CliError(str(e)) from None
    try:
        bus = router_config(args.listen, keys_dir=args.keys, agent_ids=agents)
        with stop_on_signals() as stop, open_session(bus):
            how = f"secured (mutual TLS, ACL for {', '.join(agents)})" if args.keys else "plain"
            print(
                f"bus: Zenoh router listening on {', '.join(bus.listen)}, {how}; Ctrl-C stops it",
                file=sys.stderr,
            )
            stop.wait()
    except BusConfigError as e:
        raise CliError(str(e)) from None
    return EXIT_OK


def run_keys(args: KeysArgs) -> int:
    """`coordinator keys init DIR --agents ...` and `coordinator keys add DIR --agents ...`."""
    agents = [a for a in (args.agents or "").split(",") if a]
    try:
        if args.action == "init":
            ks = init_keys(args.dir, agents, hosts=args.host, force=args.force)
        else:
            if not agents:
                raise CliError("keys add: give --agents cf3,cf4,...")
            ks = add_agents(args.dir, agents, force=args.force)
    except KeysError as e:
        raise CliError(str(e)) from None
    print(f"{args.dir}: CA and identities {', '.join(sorted(ks.identities))}")
    return EXIT_OK


def run_scenarios(args: ScenariosArgs) -> int:
    """`coordinator scenarios`: each shipped scenario's name and description."""
    for name in shipped_scenarios():
        print(f"{name:<14} {load_scenario(name).description}")
    return EXIT_OK


SUBCOMMANDS: dict[str, type] = {
    "launch": LaunchConfig,
    "bus": BusArgs,
    "keys": KeysArgs,
    "status": StatusArgs,
    "watch": WatchArgs,
    **AGENT_COMMANDS,
    "view": ViewArgs,
    "record": RecordArgs,
    "plot": PlotArgs,
    "summary": SummaryArgs,
    "export": ExportArgs,
    "scenarios": ScenariosArgs,
}
"""``coordinator``'s subcommands, in the order ``--help`` lists them."""

RUNNERS = {LaunchConfig: launch, BusArgs: run_bus, KeysArgs: run_keys, ScenariosArgs: run_scenarios}


Args = LaunchConfig | BusArgs | KeysArgs | ScenariosArgs | OpArgs


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """The subcommand's arguments (a dataclass of `SUBCOMMANDS`); exits 2 on bad input."""
    return tyro.extras.subcommand_cli_from_dict(
        SUBCOMMANDS,
        args=argv,
        prog="coordinator",
        description="Operate a team of bounded-rational drones.",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `coordinator` console script."""
    try:
        return _main(argv)
    except BrokenPipeError:  # `coordinator status | head`: the reader left; so do we, quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


def _main(argv: Sequence[str] | None) -> int:
    args = parse_args(argv)
    try:
        runner = RUNNERS.get(type(args))
        return runner(args) if runner is not None else run_op(args)
    except CliError as e:
        print(f"coordinator: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("coordinator: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
