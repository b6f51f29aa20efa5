"""The operator subcommands of `coordinator`: status, watch, the agent commands, record, plot.

Exit codes: 0 done (every ack ok), 1 the bus, the world or an agent could not be reached, or a
command was refused (the reason is printed), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from bus_schemas.messages import Command
from coordinator.ops import (
    OpError,
    OpInputError,
    build_command,
    collect_status,
    format_status,
    send_command,
    set_prior_command,
)
from runtime.process import stop_on_signals
from runtime.session import BusConfig, BusConfigError, bus_from_args, open_session

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _err(msg: str, code: int) -> int:
    print(f"coordinator: error: {msg}", file=sys.stderr)
    return code


def _session(bus: BusConfig):
    try:
        return open_session(bus)
    except BusConfigError as e:
        raise OpError(
            f"cannot reach the bus at {', '.join(bus.connect) or bus.listen}: is a run going "
            f"(coordinator launch), or pass --connect ENDPOINT? ({e})"
        ) from None


COMMANDS = ("set-prior", "set-beta", "set-budget", "set-goal", "pause", "resume", "land", "estop")


def run_op(args: argparse.Namespace) -> int:
    try:
        if args.command == "plot":
            return _plot(args)
        if args.command == "summary":
            return _summary(args)
        cmd = None
        if args.command in COMMANDS:
            cmd = _build(args)  # bad input is refused before the bus is asked anything
        bus = bus_from_args(args, identity="coordinator")
        with _session(bus) as session:
            if args.command == "status":
                snap = collect_status(session)
                snap["bus"] = {
                    "secured": bus.secured,
                    "identity": bus.identity,
                    "endpoints": list(bus.connect or bus.listen),
                }
                if snap["world"] is None and not snap["agents"]:
                    return _err("no world and no agents on the bus", EXIT_FAILED)
                print(json.dumps(snap) if args.json else format_status(snap))
                return (
                    EXIT_OK
                    if snap["world"] is not None
                    else _err("no world on the bus", EXIT_FAILED)
                )
            if args.command == "watch":
                from coordinator.watch import run_watch

                with stop_on_signals() as stop:
                    return run_watch(session, args.period_s, stop)
            if args.command == "view":
                return _view(session, args)
            if args.command == "record":
                return _record(session, args)
            return _send(session, cmd, args)
    except OpInputError as e:
        return _err(str(e), EXIT_USAGE)
    except OpError as e:
        return _err(str(e), EXIT_FAILED)
    except BusConfigError as e:
        return _err(str(e), EXIT_USAGE)


def _build(args: argparse.Namespace) -> Command:
    """The command the arguments ask for, checked.

    Raises:
        OpInputError: the target, a value or a model file is bad.
    """
    from bus_schemas.ids import InvalidAgentIdError, validate_agent_id
    from ibr_limits import LimitError, check_beta, check_point

    if bool(args.agent) == bool(args.all):
        raise OpInputError(f"{args.command}: give one AGENT or --all")
    if not args.timeout_s > 0:
        raise OpInputError("--timeout-s must be > 0")
    target = "*" if args.all else args.agent
    try:
        if target != "*":
            validate_agent_id(target)
        if args.command == "set-prior":
            return set_prior_command(target, args.spec)
        if args.command == "set-beta":
            return build_command("set-beta", target, beta=check_beta(args.beta, "BETA"))
        if args.command == "set-budget":
            from agent.planner.budget import check_budget

            return build_command("set-budget", target, budget_bits=check_budget(args.bits, "BITS"))
        if args.command == "set-goal":
            return build_command("set-goal", target, goal=check_point(args.goal, "the goal"))
    except (InvalidAgentIdError, LimitError) as e:
        raise OpInputError(str(e)) from None
    except ValueError as e:  # a budget
        raise OpInputError(str(e)) from None
    return build_command(args.command, target)


def _send(session, cmd: Command, args: argparse.Namespace) -> int:
    acks = send_command(session, cmd, timeout_s=args.timeout_s)
    failed = False
    for ack in sorted(acks, key=lambda a: a.agent_id):
        mark = "ok" if ack.ok else "REFUSED"
        prior = f" (prior {ack.prior_id})" if args.command == "set-prior" and ack.prior_id else ""
        print(f"{ack.agent_id}: {mark}: {ack.message}{prior}")
        failed |= not ack.ok
    return EXIT_FAILED if failed else EXIT_OK


def _view(session, args: argparse.Namespace) -> int:
    spawn = sys.stdout.isatty() if args.spawn is None else args.spawn
    if args.save is not None and not args.save.parent.is_dir():
        return _err(f"{args.save.parent}: no such folder", EXIT_USAGE)
    if not spawn and args.save is None:
        return _err("view: nothing to show: give --save FILE or --spawn", EXIT_USAGE)
    if args.duration_s is not None and not args.duration_s > 0:
        return _err("--duration-s must be > 0", EXIT_USAGE)
    try:
        from coordinator.view import ViewError, run_view
    except ImportError:
        return _err("coordinator view needs rerun-sdk: pip install -e '.[view]'", EXIT_USAGE)
    with stop_on_signals() as stop:
        try:
            st = run_view(
                session,
                save=args.save,
                spawn=spawn,
                stop=stop,
                duration_s=args.duration_s,
                port=args.port,
            )
        except ViewError as e:
            return _err(str(e), EXIT_FAILED)
    print(
        f"view: {st.world_states} world states, {st.plans} plans, {st.bad_total} bad, "
        f"{st.dropped} dropped" + (f"; saved to {args.save}" if args.save else "")
    )
    return EXIT_OK


def _record(session, args: argparse.Namespace) -> int:
    from coordinator.record import Recorder

    if not args.file.parent.is_dir():
        return _err(f"{args.file.parent}: no such folder", EXIT_USAGE)
    with stop_on_signals() as stop:
        rec = Recorder(session, args.file)
        print(f"recording to {args.file}; Ctrl-C stops", file=sys.stderr)
        stop.wait(args.duration_s)
        rec.close()
    print(f"{args.file}: {rec.written} messages, {rec.dropped} dropped")
    return EXIT_OK


def run_record_summary(path: Path, scenario_arg: str | None) -> tuple[Any, dict]:
    """The scenario and the summary of a world's run record (``sim-world --record``).

    Raises:
        OpInputError: the file is not a run record, or its scenario cannot be found.
    """
    from coordinator.launch import record_to_result
    from coordinator.summary import summarize
    from scenario.files import ScenarioError, load_scenario

    try:
        record = json.loads(path.read_text())
        name, ids = record["scenario"], record["ids"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise OpInputError(f"{path}: not a run record ({type(e).__name__}: {e})") from None
    try:
        scenario = load_scenario(scenario_arg or name)
    except ScenarioError as e:
        raise OpInputError(
            f"{path}: its scenario {name!r}: {e} (pass --scenario FILE for a scenario file)"
        ) from None
    if scenario.ids != ids:
        raise OpInputError(f"{path}: flew {ids}, scenario {scenario.name} has {scenario.ids}")
    result = record_to_result(record, len(ids), scenario.episode.horizon_steps)
    summary = summarize(
        scenario,
        result,
        mode=f"record-{record.get('clock', '?')}",
        wall_time_s=float(record.get("wall_time_s", 0.0)),
        goals=record.get("goals"),
    )
    summary["end_reason"] = record.get("reason", "")
    summary["lost_agents"] = record.get("lost_at_step", {})
    summary["presence"] = record.get("presence", [])
    for a in summary["agents"]:
        a["changes"] = record.get("changes", {}).get(a["id"], [])
        now = record.get("in_force", {}).get(a["id"])
        if now is not None:
            a["prior"] = now["prior"]
            if now["beta"] is not None:
                a["beta"] = now["beta"]
    return scenario, summary


def _is_mcap(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8).startswith(b"\x89MCAP")
    except OSError:
        return False


def _summary(args: argparse.Namespace) -> int:
    from coordinator.summary import format_summary

    if _is_mcap(args.file):
        return _err(
            f"{args.file}: an MCAP recording: plot it (coordinator plot {args.file}); a summary "
            "needs the world's run record (sim-world --record run.json)",
            EXIT_USAGE,
        )
    _, summary = run_record_summary(args.file, args.scenario)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return EXIT_OK


def _plot(args: argparse.Namespace) -> int:
    if not _is_mcap(args.file) and args.file.suffix != ".mcap":  # a run record
        from coordinator.plot import plot_summary

        scenario, summary = run_record_summary(args.file, getattr(args, "scenario", None))
        out = args.out or args.file.with_suffix(".png")
        plot_summary(scenario, summary, out)
        print(f"plot written to {out}")
        return EXIT_OK
    from agent.planner.mapview import map_obstacles
    from coordinator.plot import plot_world
    from coordinator.record import RecordingError, read_trajectories

    try:
        world, ids, pos = read_trajectories(args.file)
    except RecordingError as e:
        return _err(str(e), EXIT_USAGE)
    import numpy as np

    from agent.planner.geometry import Obstacles

    if world is not None:
        obstacles = map_obstacles(world)
        goals = {a.id: a.goal for a in world.agents}
        goal_arr = np.array([goals.get(a, pos[-1, i]) for i, a in enumerate(ids)])
    else:
        lo, hi = pos.reshape(-1, 3).min(0) - 1, pos.reshape(-1, 3).max(0) + 1
        obstacles, goal_arr = Obstacles(bounds=np.r_[lo, hi]), pos[-1]
    out = args.out or args.file.with_suffix(".png")
    name = world.scenario if world else args.file.name
    plot_world(
        obstacles,
        goal_arr,
        pos,
        out,
        title=f"{name}: recorded trajectories ({len(pos)} ticks)",
        labels=ids,
    )
    print(f"plot written to {out}")
    return EXIT_OK
