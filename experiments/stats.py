"""Estimates with bootstrap intervals over seeds, and the rule that judges a claim by them.

Every number the experiments report is a mean over seeded runs with a 95% percentile-bootstrap
interval (the seeds resampled with replacement, 2000 times, from a fixed generator). A claim
that one quantity exceeds another **holds** only when the two intervals do not overlap in the
claimed direction; when they overlap it is **not separated** (the table says so, whatever the
point estimates say); when they separate the other way it is **contradicted**.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np

N_BOOT = 2000
BOOT_SEED = 0

Verdict = Literal["holds", "not separated", "contradicted"]


@dataclass(frozen=True)
class Estimate:
    """A mean over seeds and its 95% bootstrap interval (NaN when nothing was measured)."""

    value: float
    low: float
    high: float

    def __format__(self, spec: str) -> str:
        spec = spec or ".2f"
        if not np.isfinite(self.value):
            return "-"
        return f"{self.value:{spec}} [{self.low:{spec}}, {self.high:{spec}}]"

    def as_list(self) -> list[float]:
        return [self.value, self.low, self.high]


def bootstrap(
    per_seed: Iterable[float],
    stat: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    n_boot: int = N_BOOT,
    boot_seed: int = BOOT_SEED,
) -> Estimate:
    """The mean (or ``stat``, applied along the last axis) of per-seed values, with its interval.

    NaN entries (a seed where the quantity does not exist, e.g. the time to goal of a team that
    never arrived) are left out of the mean; an all-NaN input gives a NaN estimate.
    """
    v = np.asarray(list(per_seed), dtype=np.float64)
    if stat is None:

        def stat(x: np.ndarray) -> np.ndarray:
            with _quiet():
                return np.nanmean(x, axis=-1)

    if v.size == 0 or np.isnan(v).all():
        return Estimate(float("nan"), float("nan"), float("nan"))
    rng = np.random.default_rng(boot_seed)
    idx = rng.integers(0, len(v), size=(n_boot, len(v)))
    with _quiet():
        lo, hi = np.nanpercentile(stat(v[idx]), [2.5, 97.5])
    return Estimate(float(stat(v)), float(lo), float(hi))


def compare(a: Estimate, b: Estimate, *, higher_is_better: bool = True) -> Verdict:
    """Whether ``a`` beats ``b``, judged on their intervals (see the module docstring)."""
    if not (np.isfinite(a.value) and np.isfinite(b.value)):
        return "not separated"
    if not higher_is_better:
        a, b = Estimate(-a.value, -a.high, -a.low), Estimate(-b.value, -b.high, -b.low)
    if a.low > b.high:
        return "holds"
    if a.high < b.low:
        return "contradicted"
    return "not separated"


def above(a: Estimate, threshold: float) -> Verdict:
    """Whether ``a`` exceeds a fixed ``threshold`` (its whole interval above it)."""
    if a.low > threshold:
        return "holds"
    if a.high < threshold:
        return "contradicted"
    return "not separated"


def all_of(verdicts: Iterable[Verdict]) -> Verdict:
    """A claim made of several parts holds when every part holds; one contradicted part
    contradicts it."""
    vs = list(verdicts)
    if "contradicted" in vs:
        return "contradicted"
    return "holds" if all(v == "holds" for v in vs) else "not separated"


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence NumPy's warnings about all-NaN slices inside bootstrap resamples."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield
