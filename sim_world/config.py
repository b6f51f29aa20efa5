"""The world process's options: `sim-world`'s command line is generated from `WorldConfig` (its
fields' docstrings are the help), and `WorldRun` reads the same value."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from runtime.poses import DEFAULT_MAX_ACCEL_MPS2, DEFAULT_MAX_SPEED_MPS
from runtime.session import BusFlags, BusFlagsArg
from scenario.overrides import Overrides, OverridesArg

Plain = tyro.conf.FlagCreatePairsOff  # a boolean is a plain --flag
_AS_IS = "(default: as the scenario says)"


class WorldConfigError(ValueError):
    """Raised when `sim-world`'s options contradict each other or a value is out of range; the
    message names the flag."""


@dataclass(frozen=True)
class WorldConfig:
    """Options of `sim-world`."""

    scenario: Annotated[str, tyro.conf.arg(metavar="NAME|FILE")]
    """shipped scenario name or TOML path (`coordinator launch` gives the scenario it resolved)"""
    clock: Literal["free", "lockstep"] = "free"
    """free: ticks follow the wall clock; lockstep: wait for every agent's plan each tick"""
    record: Annotated[Path | None, tyro.conf.arg(metavar="FILE")] = None
    """write the run record (JSON) here"""
    deadline_s: float = 10.0
    """lockstep: wait per tick at most"""
    start_timeout_s: float = 60.0
    """wait for the agents"""
    overrides: OverridesArg = dataclasses.field(default_factory=Overrides)
    stop_at_goal: Annotated[bool, Plain, tyro.conf.arg(help_behavior_hint=_AS_IS)] = False
    """end the episode when every drone is at its goal"""
    no_stop_at_goal: Annotated[bool, Plain, tyro.conf.arg(help_behavior_hint=_AS_IS)] = False
    """keep the drones flying (holding at their goals) for all T steps"""
    mode: Annotated[Literal["sim", "mocap"], tyro.conf.arg(name="world-mode")] = "sim"
    """sim: simulate the drones; mocap: relay motion-capture poses"""
    mocap_type: str = "mock"
    """motioncapture backend: mock, vicon, optitrack, qualisys, vrpn, ..."""
    mocap_host: str = ""
    """backend host, or for mock its rigid bodies: 'cf1(x,y,z,qx,qy,qz,qw);...'"""
    mocap_config: Annotated[Path | None, tyro.conf.arg(metavar="YAML")] = None
    """mocap: Crazyswarm2's motion_capture.yaml (type, hostname; docs/crazyswarm2.md)"""
    tracking_lost_s: float = 0.3
    """mocap: a pose older than this is lost"""
    state_rate_hz: Annotated[
        float | None,
        tyro.conf.arg(metavar="HZ", help_behavior_hint="(default: 100 in mocap mode, once a tick)"),
    ] = None
    """free clock: publish states this often, whatever the planner's step (a Crazyflie's
    estimator wants its pose at 100 Hz; in sim mode the drones move only at ticks)"""
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS
    """mocap: a pose implying a faster drone is dropped as a glitch"""
    max_accel_mps2: float = DEFAULT_MAX_ACCEL_MPS2
    """mocap: likewise for the acceleration"""
    verbose: Annotated[bool, Plain, tyro.conf.arg(aliases=("-v",))] = False
    """log more"""
    bus: BusFlagsArg = dataclasses.field(default_factory=BusFlags)

    def resolved_overrides(self) -> Overrides:
        """The overrides, with ``--stop-at-goal`` or ``--no-stop-at-goal`` folded in."""
        if not (self.stop_at_goal or self.no_stop_at_goal):
            return self.overrides
        return dataclasses.replace(self.overrides, stop_at_goal=self.stop_at_goal)

    def check(self) -> None:
        """Raises `WorldConfigError` naming the flag when options contradict each other or a
        value is out of range (what argparse's checks did)."""
        if self.stop_at_goal and self.no_stop_at_goal:
            raise WorldConfigError("give --stop-at-goal or --no-stop-at-goal, not both")
        if self.mocap_config is not None and not self.mocap_config.is_file():
            raise WorldConfigError(f"--mocap-config: {self.mocap_config}: no such file")
        if self.mode == "mocap" and self.clock == "lockstep":
            raise WorldConfigError(
                "--clock lockstep waits for plans; real drones do not wait: use --clock free"
            )
        for flag, value in (
            ("--max-speed-mps", self.max_speed_mps),
            ("--max-accel-mps2", self.max_accel_mps2),
        ):
            if not (math.isfinite(value) and value > 0):
                raise WorldConfigError(f"{flag} must be a finite number > 0, got {value}")
        if self.state_rate_hz is not None and not 1.0 <= self.state_rate_hz <= 1000.0:
            raise WorldConfigError(f"--state-rate-hz must be in 1..1000, got {self.state_rate_hz}")
        if self.record is not None and not self.record.parent.is_dir():
            raise WorldConfigError(f"--record: folder {str(self.record.parent)!r} does not exist")
