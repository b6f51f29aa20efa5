"""The operator subcommands of `coordinator`: status, watch, the agent commands, record, plot.

Exit codes: 0 done (every ack ok), 1 the bus, the world or an agent could not be reached, or a
command was refused (the reason is printed), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from bus_schemas.process import stop_on_signals
from bus_schemas.session import BusConfigError, bus_from_args, open_session
from coordinator.ops import (
    OpError,
    OpInputError,
    build_command,
    collect_status,
    format_status,
    send_command,
    set_prior_command,
)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _err(msg: str, code: int) -> int:
    print(f"coordinator: error: {msg}", file=sys.stderr)
    return code


def _session(args: argparse.Namespace):
    bus = bus_from_args(args)
    try:
        return open_session(bus)
    except BusConfigError as e:
        raise OpError(
            f"cannot reach the bus at {', '.join(bus.connect) or bus.listen}: is a run going "
            f"(coordinator launch), or pass --connect ENDPOINT? ({e})"
        ) from None


def run_op(args: argparse.Namespace) -> int:
    try:
        if args.command == "plot":
            return _plot(args)
        if args.command in (
            "set-prior",
            "set-beta",
            "set-goal",
            "pause",
            "resume",
            "land",
            "estop",
        ):
            if bool(args.agent) == bool(args.all):
                return _err(f"{args.command}: give one AGENT or --all", EXIT_USAGE)
            if args.timeout_s <= 0:
                return _err("--timeout-s must be > 0", EXIT_USAGE)
        with _session(args) as session:
            if args.command == "status":
                snap = collect_status(session)
                if snap["world"] is None and not snap["agents"]:
                    return _err("no world and no agents on the bus", EXIT_FAILED)
                print(json.dumps(snap) if args.json else format_status(snap))
                return (
                    EXIT_OK
                    if snap["world"] is not None
                    else _err("no world on the bus", EXIT_FAILED)
                )
            if args.command == "watch":
                return _watch(session, args.period_s)
            if args.command == "record":
                return _record(session, args)
            return _command(session, args)
    except OpInputError as e:
        return _err(str(e), EXIT_USAGE)
    except OpError as e:
        return _err(str(e), EXIT_FAILED)
    except BusConfigError as e:
        return _err(str(e), EXIT_USAGE)


def _command(session, args: argparse.Namespace) -> int:
    target = "*" if args.all else args.agent
    from bus_schemas.ids import InvalidAgentIdError, validate_agent_id

    if target != "*":
        try:
            validate_agent_id(target)
        except InvalidAgentIdError as e:
            return _err(str(e), EXIT_USAGE)
    if args.command == "set-prior":
        cmd = set_prior_command(target, args.spec)
    elif args.command == "set-beta":
        if not (math.isfinite(args.beta) and args.beta >= 0):
            return _err(f"BETA must be a finite number >= 0, got {args.beta}", EXIT_USAGE)
        cmd = build_command("set-beta", target, beta=args.beta)
    elif args.command == "set-goal":
        if not all(math.isfinite(g) for g in args.goal):
            return _err(f"the goal must be finite, got {args.goal}", EXIT_USAGE)
        cmd = build_command("set-goal", target, goal=tuple(args.goal))
    else:
        cmd = build_command(args.command, target)
    acks = send_command(session, cmd, timeout_s=args.timeout_s)
    failed = False
    for ack in sorted(acks, key=lambda a: a.agent_id):
        mark = "ok" if ack.ok else "REFUSED"
        prior = f" (prior {ack.prior_id})" if args.command == "set-prior" and ack.prior_id else ""
        print(f"{ack.agent_id}: {mark}: {ack.message}{prior}")
        failed |= not ack.ok
    return EXIT_FAILED if failed else EXIT_OK


def _watch(session, period_s: float) -> int:
    with stop_on_signals() as stop:
        while not stop.is_set():
            snap = collect_status(session, wait_s=min(1.0, period_s))
            sys.stdout.write("\x1b[2J\x1b[H" if sys.stdout.isatty() else "\n")
            print(time.strftime("%H:%M:%S"), format_status(snap), sep="\n", flush=True)
            stop.wait(period_s)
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


def _plot(args: argparse.Namespace) -> int:
    from agent.mapview import map_obstacles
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
