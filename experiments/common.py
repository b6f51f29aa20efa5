"""What every experiment shares: its configuration, its result and claims, and the sweep
helpers that score a scenario with each prior."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.priors.spec import parse_prior_spec
from experiments.score import score_policy
from scenario.files import Scenario

INFORMED = "informed:sigma=0.5"
UNIFORM = "uniform"


@dataclass(frozen=True)
class RunConfig:
    """How big to run: ``quick`` shrinks every sweep; ``seeds`` seeded episodes per point."""

    quick: bool = False
    seeds: int = 10
    out: Path = Path("experiments/out")


@dataclass
class Claim:
    """One of the paper's claims (or, ``kind = "ours"``, one of ours beyond it): what the paper
    says, what we measured, whether it holds."""

    text: str
    paper: str
    ours: str
    holds: bool
    kind: str = "paper"


@dataclass
class Result:
    name: str
    title: str
    columns: list[str]
    rows: list[dict[str, Any]] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    seconds: float = 0.0


def with_priors(s: Scenario, priors: dict[int, str]) -> Scenario:
    """``s`` with the priors of the given agent indices replaced."""
    agents = list(s.agents)
    for i, spec in priors.items():
        agents[i] = dataclasses.replace(agents[i], prior=parse_prior_spec(spec))
    return dataclasses.replace(s, agents=tuple(agents))


def uniform_vs_informed(base: Scenario, seeds: list[int], baselines, **row: Any) -> dict[str, Any]:
    """``row`` plus the scores (and 95% intervals) of ``base`` flown with each prior."""
    for label, spec in (("uniform", UNIFORM), ("informed", INFORMED)):
        r = score_policy(base.with_overrides(prior=spec), seeds, baselines=baselines)
        row[label], row[f"{label}_ci"] = r.score, [r.ci_low, r.ci_high]
    return row


def seeds_of(cfg: RunConfig) -> list[int]:
    return list(range(cfg.seeds))
