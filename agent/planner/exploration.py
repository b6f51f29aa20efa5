"""Exploration that tunes itself (``sigma=auto``): steer the prior's spread by the weights' ESS.

The spread of the prior's draw (sigma, `Prior.spread_mps`: the informed prior's exploration
noise epsilon, a Gaussian prior's standard deviation) decides how far apart the D samples of one
update land, and so how far apart their utilities are. At a given beta (Eq. 5) that fixes the
effective sample size ``ESS = 1 / sum_d w_d^2`` of the importance weights (Eq. 6):

- ESS / D small: a handful of samples carry all the weight. The samples are spread too widely
  for the utility landscape, and the mean chases single noisy samples. Narrow sigma.
- ESS / D near 1: the weights are nearly flat, the samples are too alike to tell apart, and the
  update barely moves the mean (it averages the prior's draw back to zero). Widen sigma.

`next_sigma` is the controller: a dead band ``band = (0.1, 0.5)`` of ESS / D in which sigma is
left alone, one multiplicative step ``rate`` out of it, and a clip to ``[lo, hi]``. Multiplicative
because sigma is a scale (the hand-tuned values span a decade); a dead band and a fixed step so
that it is deterministic, settles instead of hunting, and moves at most a factor ``rate`` per
update; clipped because outside ``[lo, hi]`` the measured scores say the planner is worse
whatever the ESS says.

Where the numbers come from (docs/planner.md, docs/results.md):

- The band. Over whole env1 episodes the runs that reached the goal had ESS / D of 0.35 to 0.39
  (beta 0.03, D 10 and 30) and 0.10 (beta 0.1, D 30); the failures had 0.04 (beta 1) and 0.01
  (five agents, beta 1). So 0.1 is the lowest ESS fraction seen to work and 0.5 leaves room above
  the best runs before the weights count as flat.
- The range ``[SIGMA_LO_MPS, SIGMA_HI_MPS] = [0.1, 1.0]`` m/s. Hand tuning of the informed
  prior's sigma (A3: Env3, D = 10, normalised score over 10 seeds) found 0.05: 0.50, 0.1: 0.64,
  0.25: 0.57, 0.5: 0.71, 0.75: 0.72, 1.0: 0.53, 1.5: 0.36; the paper chose 0.5. Below 0.1 the
  samples hug the policy and the planner cannot leave it where it is wrong (stuck); above 1.0
  the noise exceeds the 1 m/s speed limit and scores fall fast. The controller searches only
  the range where hand tuning found usable values, and 0.5, the hand-tuned best, is a good start.
  In env1 (informed prior, beta 0.1, D 30; tests/agent/planner/test_exploration.py) a fixed 0.1
  leaves the weights too flat (median ESS / D 0.56) and the drone lags 1 m behind, a fixed 1.0
  lets a few samples carry them (0.08); ``sigma=auto`` from 0.1, 0.5 or 1.0 keeps 81-89% of the
  updates in the band and settles between 0.26 and 0.78.
- The step ``RATE = 1.25``: from 0.5 either end of the range is 3 to 8 updates away (one to
  three ticks at the scenarios' 3 updates per tick), and a step changes ESS / D by much less
  than the band's factor of 5, so one step cannot jump across the band.

With an information budget (`agent.planner.budget`) the ESS is capped by ``D 2^-K``: a band whose
lower edge is above ``2^-K`` (K > 3.3 bits for 0.1) cannot be reached, and the controller would
walk sigma down to ``lo``. Use one or the other, or a band below ``2^-K``.
"""

from __future__ import annotations

import math

SIGMA_LO_MPS = 0.1
"""Default smallest spread [m/s]: below it the samples hug the prior (docs/results.md, A3)."""
SIGMA_HI_MPS = 1.0
"""Default largest spread [m/s]: above it the noise exceeds the speed limit and scores fall."""
BAND = (0.1, 0.5)
"""Default dead band of ESS / D."""
RATE = 1.25
"""Default multiplicative step."""


def check_controller(
    lo: float, hi: float, band: tuple[float, float], rate: float
) -> tuple[float, float, float, float, float]:
    """The controller's parameters, validated: ``(lo, hi, band_lo, band_hi, rate)``.

    Raises:
        ValueError: naming the parameter and what arrived.
    """
    lo, hi, rate = float(lo), float(hi), float(rate)
    if not 0 < lo < math.inf:
        raise ValueError(f"lo must be finite and > 0 m/s, got {lo}")
    if not lo <= hi < math.inf:
        raise ValueError(f"hi must be finite and >= lo = {lo:g} m/s, got {hi}")
    try:
        b0, b1 = (float(b) for b in band)
    except (TypeError, ValueError):
        raise ValueError(f"band must be two fractions of D, got {band!r}") from None
    if not 0 < b0 < b1 <= 1:
        raise ValueError(f"band must satisfy 0 < low < high <= 1, got {band!r}")
    if not 1 < rate < math.inf:
        raise ValueError(f"rate must be finite and > 1, got {rate}")
    return lo, hi, b0, b1, rate


def next_sigma(
    sigma: float,
    ess: float,
    D: int,
    *,
    lo: float = SIGMA_LO_MPS,
    hi: float = SIGMA_HI_MPS,
    band: tuple[float, float] = BAND,
    rate: float = RATE,
) -> float:
    """The spread for the next update, from this update's effective sample size.

    Args:
        sigma: the spread this update used [m/s], > 0.
        ess: the update's effective sample size, in [1, D].
        D: the number of samples, >= 1.
        lo, hi: the range the spread is clipped to [m/s], ``0 < lo <= hi``.
        band: ``(low, high)`` dead band of ESS / D, ``0 < low < high <= 1``.
        rate: multiplicative step, > 1.

    Returns:
        ``sigma / rate`` when ESS / D < low, ``sigma * rate`` when ESS / D > high, else sigma;
        clipped to ``[lo, hi]`` [m/s].

    Raises:
        ValueError: naming the parameter and what arrived.
    """
    lo, hi, b0, b1, rate = check_controller(lo, hi, band, rate)
    sigma = float(sigma)
    if not 0 < sigma < math.inf:
        raise ValueError(f"sigma must be finite and > 0 m/s, got {sigma}")
    if isinstance(D, bool) or not isinstance(D, int) or D < 1:
        raise ValueError(f"D must be an integer >= 1, got {D!r}")
    ess = float(ess)
    # 1 / sum(w^2) may exceed D by rounding when the weights are uniform.
    if not 1 - 1e-9 <= ess <= D * (1 + 1e-9):
        raise ValueError(f"ess must be in [1, D = {D}], got {ess}")
    r = ess / D
    if r < b0:
        sigma /= rate  # a few samples carry the weight: spread them less
    elif r > b1:
        sigma *= rate  # the weights are nearly flat: spread the samples more
    return min(max(sigma, lo), hi)
