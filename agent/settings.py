"""What an agent flies with: its entry in the world's map, with the command line's overrides.

An agent reads no scenario file. The world's map holds every agent's start, goal, beta, prior
and D, and the run's seed; the command line may override this agent's (`AgentOverrides`) and
name the scenario the world must be flying, which the map's name must match.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
import tyro

from agent.planner.budget import check_budget
from agent.priors.base import Prior
from agent.priors.spec import PriorSpecError, load_prior, parse_prior_spec
from bus_schemas.messages import AgentEntry, WorldMap
from ibr_limits import check_beta, check_point, check_samples, check_seed


def _or_the_maps(metavar: str) -> object:
    """An override's flag in --help: its ``metavar``, and left unset, the map's value."""
    return tyro.conf.arg(metavar=metavar, help_behavior_hint="(default: the map's)")


class AgentStartError(RuntimeError):
    """Raised when the agent cannot start: unknown id, no world map, bad overrides."""


@dataclass(frozen=True)
class AgentOverrides:
    """overrides of the world map's values for this agent (unset: the map's)"""

    beta: Annotated[float | None, _or_the_maps("BETA")] = None
    """rationality level (overrides the map; alone, it drops the map's budget)"""
    kl_budget_bits: Annotated[float | None, _or_the_maps("K")] = None
    """an information budget [bits] instead of a fixed beta (docs/planner.md)"""
    prior: Annotated[str | None, _or_the_maps("SPEC")] = None
    """prior spec, e.g. informed:sigma=0.5"""
    goal: Annotated[tuple[float, float, float] | None, _or_the_maps("X Y Z")] = None
    """goal [m]"""
    seed: Annotated[int | None, _or_the_maps("SEED")] = None
    """run seed (overrides the map)"""
    samples: Annotated[int | None, _or_the_maps("D")] = None
    """samples per update"""

    def __post_init__(self) -> None:
        """Refuses a value out of range before the bus is asked anything; the message names
        the flag.

        Raises:
            LimitError, PriorSpecError, ValueError: a value out of range, a prior spec that
                does not parse (its model loads with the map, `settings_from_map`).
        """
        if self.beta is not None:
            check_beta(self.beta, "--beta")
        if self.kl_budget_bits is not None:
            check_budget(self.kl_budget_bits, "--kl-budget-bits")
        if self.prior is not None:
            try:
                parse_prior_spec(self.prior)
            except PriorSpecError as e:
                raise PriorSpecError(f"--prior: {e}") from None
        if self.goal is not None:
            check_point(self.goal, "--goal")
        if self.seed is not None:
            check_seed(self.seed, "--seed")
        if self.samples is not None:
            check_samples(self.samples, "--samples")


@dataclass(frozen=True)
class AgentSettings:
    """What this agent flies with: the map's entry for it with the command line's overrides.

    Attributes:
        agent_id: this agent's id, as in the map. beta: rationality level. prior: the loaded
            prior. goal: (3,) [m]. num_samples: D. seed: the run seed its generators derive
            from. kl_budget_bits: an information budget [bits] instead of the fixed beta.
    """

    agent_id: str
    beta: float
    prior: Prior
    goal: np.ndarray
    num_samples: int
    seed: int
    kl_budget_bits: float | None = None


def settings_from_map(
    agent_id: str,
    world: WorldMap,
    overrides: AgentOverrides = AgentOverrides(),
    *,
    scenario: str | None = None,
) -> AgentSettings:
    """Agent ``agent_id``'s settings: its entry in ``world`` with ``overrides``; loads the prior.

    ``scenario``: the name of the scenario the world must be flying (None: any).

    Raises:
        AgentStartError: the agent is not in the map, the world flies another scenario, or the
            prior cannot be loaded.
    """
    if scenario is not None and scenario != world.scenario:
        raise AgentStartError(
            f"--scenario {scenario}: the world on the bus flies {world.scenario!r}"
        )
    entries: dict[str, AgentEntry] = {a.id: a for a in world.agents}
    mine = entries.get(agent_id)
    if mine is None:
        raise AgentStartError(
            f"agent {agent_id!r} is not in the world's map ({world.scenario}; agents: "
            f"{', '.join(entries)})"
        )
    o = overrides
    spec, flag = (mine.prior, "the map's prior") if o.prior is None else (o.prior, "--prior")
    try:
        prior = load_prior(spec)
    except PriorSpecError as e:
        raise AgentStartError(f"{flag}: {e}") from None
    budget = mine.kl_budget_bits if o.kl_budget_bits is None else o.kl_budget_bits
    if o.beta is not None and o.kl_budget_bits is None:
        budget = None  # --beta asks for a fixed beta
    return AgentSettings(
        agent_id=agent_id,
        beta=mine.beta if o.beta is None else o.beta,
        prior=prior,
        goal=np.array(mine.goal if o.goal is None else o.goal, dtype=np.float64),
        num_samples=mine.num_samples if o.samples is None else o.samples,
        seed=world.seed if o.seed is None else o.seed,
        kl_budget_bits=budget,
    )
