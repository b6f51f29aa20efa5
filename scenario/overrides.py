"""Command-line overrides of a scenario's values, one frozen value: `coordinator launch` and
`sim-world` take the same flags from it, and `Scenario.with_overrides` applies it in one place.

The fields' docstrings are the flags' help (tyro); the values are checked where they are applied
(`Scenario.with_overrides`), and a bad one names its flag.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import tyro

_AS_IS = "(default: the scenario's)"


@dataclass(frozen=True)
class Overrides:
    """overrides of the scenario's values, for every agent"""

    seed: Annotated[int | None, tyro.conf.arg(help_behavior_hint=_AS_IS, metavar="N")] = None
    """run seed"""
    samples: Annotated[int | None, tyro.conf.arg(help_behavior_hint=_AS_IS, metavar="D")] = None
    """samples per update for every agent"""
    prior: Annotated[str | None, tyro.conf.arg(help_behavior_hint=_AS_IS, metavar="SPEC")] = None
    """prior for every agent, e.g. 'gaussian:sigma=0.5'"""
    order: Annotated[
        str | None, tyro.conf.arg(help_behavior_hint=_AS_IS, metavar="sequential|simultaneous")
    ] = None
    """IBR order"""
    beta: Annotated[float | None, tyro.conf.arg(help_behavior_hint=_AS_IS, metavar="B")] = None
    """rationality level for every agent (a fixed beta: drops a budget)"""
    steps: Annotated[int | None, tyro.conf.arg(help_behavior_hint=_AS_IS, metavar="T")] = None
    """most executed steps"""
    kl_budget_bits: Annotated[
        float | None, tyro.conf.arg(help_behavior_hint=_AS_IS, metavar="K")
    ] = None
    """an information budget [bits] for every agent instead of a fixed beta"""
    stop_at_goal: tyro.conf.Suppress[bool | None] = None
    """end the episode when every drone is at its goal (None: as the scenario says)"""


OverridesArg = Annotated[Overrides, tyro.conf.OmitArgPrefixes]
"""A config dataclass's field of overrides, spelt ``--seed``, ``--samples`` ... (no prefix)."""
