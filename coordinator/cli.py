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
`coordinator.opscli`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from runtime.session import DEFAULT_ENDPOINT
from scenario.files import ScenarioError, load_scenario, shipped_scenarios

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_PART_LOST = 3  # a process the run needs (the world) died; the summary covers what was flown
EXIT_INTERRUPTED = 130
OPS = (
    "status",
    "watch",
    "set-prior",
    "set-beta",
    "set-budget",
    "set-goal",
    "pause",
    "resume",
    "land",
    "estop",
    "record",
    "plot",
    "summary",
    "view",
)


@dataclass(frozen=True)
class LaunchConfig:
    """Options of `coordinator launch`.

    Attributes:
        scenario: shipped scenario name or TOML path.
        in_process: plan every agent in this process.
        json: print the summary as one JSON object instead of a table.
        plot: write a PNG of the trajectories here.
        seed, samples, prior, order, beta, steps: overrides of the scenario's values.
        progress: show a progress bar on stderr.
    """

    scenario: str
    in_process: bool = False
    json: bool = False
    plot: Path | None = None
    seed: int | None = None
    samples: int | None = None
    prior: str | None = None
    order: str | None = None
    beta: float | None = None
    steps: int | None = None
    progress: bool = False
    lockstep: bool = False
    listen: str = DEFAULT_ENDPOINT
    record: Path | None = None
    sitl: bool = False
    kl_budget_bits: float | None = None
    secure: bool = False
    keys: Path | None = None
    view: bool = False
    view_save: Path | None = None


class CliError(Exception):
    """Raised for bad command-line input; the message is printed and the exit code is 2."""


def launch(cfg: LaunchConfig) -> int:
    """Run `coordinator launch`; return the exit code."""
    if not cfg.in_process and cfg.order == "sequential":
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
    if cfg.plot is not None and not cfg.plot.parent.is_dir():
        raise CliError(f"--plot: folder {str(cfg.plot.parent)!r} does not exist")
    try:
        scenario = load_scenario(cfg.scenario).with_overrides(
            seed=cfg.seed,
            num_samples=cfg.samples,
            prior=cfg.prior,
            order=cfg.order,
            beta=cfg.beta,
            steps=cfg.steps,
            kl_budget_bits=cfg.kl_budget_bits,
        )
    except ScenarioError as e:
        raise CliError(str(e)) from None
    # The planner (and its compiled kernels) load only when a run needs them.
    from coordinator.inprocess import RunInterruptedError, run_in_process
    from coordinator.summary import format_summary
    from runtime.process import stop_on_signals

    try:
        with stop_on_signals() as stop, contextlib.ExitStack() as stack:
            if cfg.in_process:
                _, summary = run_in_process(scenario, progress=cfg.progress, stop=stop)
            else:
                from coordinator.launch import DistributedRun, LaunchError, run_distributed

                keys = stack.enter_context(_run_keys(cfg, scenario.ids))
                run = DistributedRun(
                    scenario_arg=cfg.scenario,
                    scenario=scenario.with_overrides(order="simultaneous"),
                    lockstep=cfg.lockstep,
                    endpoint=cfg.listen,
                    seed=cfg.seed,
                    samples=cfg.samples,
                    prior=cfg.prior,
                    beta=cfg.beta,
                    steps=cfg.steps,
                    progress=cfg.progress,
                    record=cfg.record,
                    sitl=cfg.sitl,
                    kl_budget_bits=cfg.kl_budget_bits,
                    keys_dir=keys,
                    view=cfg.view,
                    view_save=cfg.view_save,
                )
                try:
                    _, summary = run_distributed(run, stop)
                except LaunchError as e:
                    raise CliError(str(e)) from None
    except (RunInterruptedError, KeyboardInterrupt) as e:
        print(f"coordinator: {str(e) or 'interrupted'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if cfg.plot is not None:
        from coordinator.plot import plot_summary

        plot_summary(scenario, summary, cfg.plot)
    if cfg.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary))
        if cfg.plot is not None:
            print(f"plot written to {cfg.plot}")
    return EXIT_PART_LOST if summary.get("part_lost") else EXIT_OK


@contextlib.contextmanager
def _run_keys(cfg: LaunchConfig, agents: list[str]) -> Iterator[Path | None]:
    """The key set of a secured launch: ``--keys DIR`` (which must hold every agent), or a
    fresh one in a private temp folder, removed when the run ends; None when not secured."""
    if not cfg.secure:
        yield None
        return
    from coordinator.keys import KeysError, init_keys, load_keys

    try:
        if cfg.keys is not None:
            missing = sorted(set(agents) - set(load_keys(cfg.keys).agents))
            if missing:
                raise CliError(
                    f"--keys {cfg.keys}: no identity for {', '.join(missing)} "
                    f"(coordinator keys add {cfg.keys} --agents {','.join(missing)})"
                )
            yield cfg.keys
            return
        with tempfile.TemporaryDirectory(prefix="ibr-keys-") as tmp:
            folder = Path(tmp) / "keys"
            init_keys(folder, agents)
            yield folder
    except KeysError as e:
        raise CliError(str(e)) from None


def run_bus(endpoint: str, keys_dir: Path | None = None) -> int:
    """`coordinator bus`: host the router until SIGINT or SIGTERM; with ``keys_dir``, secured:
    clients must present a certificate of that key set's CA, and the ACL gives each identity
    only its own rights (docs/security.md)."""
    from runtime.process import stop_on_signals
    from runtime.session import BusConfigError, open_session, router_config

    agents: tuple[str, ...] = ()
    if keys_dir is not None:
        from coordinator.keys import KeysError, load_keys

        try:
            agents = tuple(load_keys(keys_dir).agents)
        except KeysError as e:
            raise CliError(str(e)) from None
    try:
        bus = router_config(endpoint, keys_dir=keys_dir, agent_ids=agents)
        with stop_on_signals() as stop, open_session(bus):
            how = f"secured (mutual TLS, ACL for {', '.join(agents)})" if keys_dir else "plain"
            print(
                f"bus: Zenoh router listening on {', '.join(bus.listen)}, {how}; Ctrl-C stops it",
                file=sys.stderr,
            )
            stop.wait()
    except BusConfigError as e:
        raise CliError(str(e)) from None
    return EXIT_OK


def run_keys(args: argparse.Namespace) -> int:
    """`coordinator keys init DIR --agents ...` and `coordinator keys add DIR --agents ...`."""
    from coordinator.keys import KeysError, add_agents, init_keys

    agents = [a for a in (args.agents or "").split(",") if a]
    try:
        if args.action == "init":
            ks = init_keys(args.dir, agents, hosts=args.host or (), force=args.force)
        else:
            if not agents:
                raise CliError("keys add: give --agents cf3,cf4,...")
            ks = add_agents(args.dir, agents, force=args.force)
    except KeysError as e:
        raise CliError(str(e)) from None
    print(f"{args.dir}: CA and identities {', '.join(sorted(ks.identities))}")
    return EXIT_OK


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="coordinator", description="Operate a team of bounded-rational drones."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    la = sub.add_parser(
        "launch",
        help="fly a scenario in simulation and print a summary",
        description="Fly a scenario in simulation and print a summary.",
    )
    la.add_argument(
        "scenario", metavar="SCENARIO", help="shipped scenario name or path to a TOML file"
    )
    la.add_argument("--in-process", action="store_true", help="plan every agent in this process")
    la.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    la.add_argument("--plot", type=Path, metavar="PNG", help="write the trajectories to this PNG")
    la.add_argument("--seed", type=int, help="run seed (overrides the scenario)")
    la.add_argument("--samples", type=int, metavar="D", help="samples per update for every agent")
    la.add_argument(
        "--prior", metavar="SPEC", help="prior for every agent, e.g. 'gaussian:sigma=0.5'"
    )
    la.add_argument("--order", choices=["sequential", "simultaneous"], help="IBR order")
    la.add_argument("--beta", type=float, help="rationality level for every agent")
    la.add_argument(
        "--kl-budget-bits",
        type=float,
        metavar="K",
        help="an information budget [bits] for every agent instead of a fixed beta",
    )
    la.add_argument("--steps", type=int, metavar="T", help="most executed steps")
    la.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    la.add_argument(
        "--lockstep",
        action="store_true",
        help="distributed: the world waits for every agent's plan each tick (reproducible)",
    )
    la.add_argument(
        "--view", action="store_true", help="distributed: show the run in the rerun viewer"
    )
    la.add_argument("--view-save", type=Path, metavar="RRD", help="distributed: save the view")
    la.add_argument(
        "--secure",
        action="store_true",
        help="distributed: a secured bus (mutual TLS, ACL); fresh keys unless --keys",
    )
    la.add_argument(
        "--keys", type=Path, metavar="DIR", help="with --secure: this key set (coordinator keys)"
    )
    la.add_argument(
        "--sitl",
        action="store_true",
        help="fly simulated Crazyflies through cflib and the deploy bridge (docs/deploy.md)",
    )
    la.add_argument(
        "--listen",
        default=DEFAULT_ENDPOINT,
        metavar="ENDPOINT",
        help=f"distributed: where the embedded bus listens (default {DEFAULT_ENDPOINT})",
    )
    bus = sub.add_parser(
        "bus",
        help="run the embedded bus (a Zenoh router) until Ctrl-C",
        description="Run the embedded bus for agents and worlds started by hand.",
    )
    bus.add_argument(
        "--listen", default=DEFAULT_ENDPOINT, metavar="ENDPOINT", help="where to listen"
    )
    bus.add_argument(
        "--keys", type=Path, metavar="DIR", help="secure it: mutual TLS and the ACL of this key set"
    )
    keys = sub.add_parser(
        "keys",
        help="make the certificates of a secured bus",
        description="A CA and one certificate and key per identity (coordinator, world, "
        "deploy, router, each agent); keys are readable by their owner only.",
    )
    keys.add_argument("action", choices=["init", "add"], help="init a key set, or add agents")
    keys.add_argument("dir", type=Path, metavar="DIR")
    keys.add_argument("--agents", metavar="IDS", help="agent ids, comma-separated: cf1,cf2,...")
    keys.add_argument(
        "--host",
        action="append",
        metavar="HOST",
        help="init: a host name or IP the router is reached at (besides 127.0.0.1), repeatable",
    )
    keys.add_argument("--force", action="store_true", help="replace existing files")
    la.add_argument(
        "--record", type=Path, metavar="MCAP", help="distributed: record every bus message"
    )
    from runtime.session import add_bus_arguments

    st = sub.add_parser("status", help="the team: every agent, its prior, goal, plan age, ...")
    st.add_argument("--json", action="store_true", help="one JSON object")
    add_bus_arguments(st, identity="coordinator")
    wa = sub.add_parser("watch", help="status, refreshed every second until Ctrl-C")
    wa.add_argument("--period-s", type=float, default=1.0, help="refresh period")
    add_bus_arguments(wa, identity="coordinator")
    for name, help_text in (
        ("set-prior", "swap an agent's prior at runtime"),
        ("set-beta", "change an agent's rationality level (a fixed beta: drops a budget)"),
        ("set-budget", "give an agent an information budget [bits] instead of a fixed beta"),
        ("set-goal", "change an agent's goal"),
        ("pause", "hold position and stop planning"),
        ("resume", "plan again"),
        ("land", "descend and stop"),
        ("estop", "emergency stop, at once"),
    ):
        c = sub.add_parser(name, help=help_text, description=help_text)
        c.add_argument("agent", nargs="?", metavar="AGENT", help="agent id (or --all)")
        c.add_argument(
            "--all",
            action="store_true",
            help="every agent"
            + (", every Crazyflie and the world" if name == "estop" else "")
            + (" and every Crazyflie" if name == "land" else ""),
        )
        if name == "set-prior":
            c.add_argument(
                "spec", metavar="SPEC", help="prior spec, e.g. informed:model=p.onnx,sigma=0.5"
            )
        if name == "set-beta":
            c.add_argument("beta", type=float, metavar="BETA")
        if name == "set-budget":
            c.add_argument("bits", type=float, metavar="BITS")
        if name == "set-goal":
            c.add_argument("goal", type=float, nargs=3, metavar=("X", "Y", "Z"))
        # An agent answers set-prior once it has loaded and checked the prior: the first
        # informed prior in an agent imports onnxruntime and loads its kernels (1-3 s on a
        # loaded 2-core machine). Every other command is answered at once.
        wait = 10.0 if name == "set-prior" else 3.0
        c.add_argument(
            "--timeout-s", type=float, default=wait, help=f"wait this long for the acks ({wait:g})"
        )
        add_bus_arguments(c, identity="coordinator")
    vw = sub.add_parser("view", help="the run in 3D in the rerun viewer, or an .rrd file of it")
    vw.add_argument("--save", type=Path, metavar="FILE", help="write the view to this .rrd file")
    vw.add_argument(
        "--spawn",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="open the rerun viewer (default: when stdout is a terminal)",
    )
    vw.add_argument(
        "--duration-s", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)"
    )
    vw.add_argument("--port", type=int, default=9876, help="the viewer's port on 127.0.0.1")
    add_bus_arguments(vw, identity="coordinator")
    rec = sub.add_parser("record", help="record every bus message to an MCAP file until Ctrl-C")
    rec.add_argument("file", type=Path, metavar="FILE")
    rec.add_argument("--duration-s", type=float, help="stop after this long")
    add_bus_arguments(rec, identity="coordinator")
    pl = sub.add_parser("plot", help="draw the trajectories of a recording or a run record")
    pl.add_argument("file", type=Path, metavar="FILE", help="an MCAP recording or run.json")
    pl.add_argument("--out", type=Path, help="PNG to write (default: FILE with .png)")
    pl.add_argument("--scenario", help="run record: its scenario file, when not a shipped one")
    sm = sub.add_parser("summary", help="the summary of a world's run record (run.json)")
    sm.add_argument("file", type=Path, metavar="FILE", help="sim-world --record's run.json")
    sm.add_argument("--scenario", help="its scenario file, when not a shipped one")
    sm.add_argument("--json", action="store_true", help="one JSON object")
    sub.add_parser("scenarios", help="list the shipped scenarios")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `coordinator` console script."""
    try:
        return _main(argv)
    except BrokenPipeError:  # `coordinator status | head`: the reader left; so do we, quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


def _main(argv: Sequence[str] | None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "bus":
            return run_bus(args.listen, args.keys)
        if args.command == "keys":
            return run_keys(args)
        if args.command in OPS:
            from coordinator.opscli import run_op

            return run_op(args)
        if args.command == "scenarios":
            for name in shipped_scenarios():
                print(f"{name:<14} {load_scenario(name).description}")
            return EXIT_OK
        cfg = LaunchConfig(
            scenario=args.scenario,
            in_process=args.in_process,
            json=args.json,
            plot=args.plot,
            seed=args.seed,
            samples=args.samples,
            prior=args.prior,
            order=args.order,
            beta=args.beta,
            steps=args.steps,
            progress=sys.stderr.isatty() if args.progress is None else args.progress,
            lockstep=args.lockstep,
            listen=args.listen,
            record=args.record,
            sitl=args.sitl,
            kl_budget_bits=args.kl_budget_bits,
            secure=args.secure,
            keys=args.keys,
            view=args.view,
            view_save=args.view_save,
        )
        return launch(cfg)
    except CliError as e:
        print(f"coordinator: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("coordinator: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
