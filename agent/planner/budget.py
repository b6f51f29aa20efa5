"""Rationality as an information budget: pick beta so that an update spends K bits (Eq. 3).

The paper bounds how far a bounded-rational agent may move from its default policy q by a
budget of K bits (Eq. 3, ``KL(pi || q) <= K``) and then, by the Lagrangian, trades it for a
rationality level beta fixed by hand (Eq. 5, ``pi ∝ q exp(beta U)``). Here the budget is the
parameter: every update solves for the beta whose importance weights spend K bits.

**The estimator.** An update only sees D samples of q, so the policy it can form is the
empirical reweighting ``pi_hat = sum_d w_d delta(A_d)`` of the empirical prior
``q_hat = (1/D) sum_d delta(A_d)``. Its divergence is

    KL_hat = sum_d w_d log2(D w_d)                                           [bits]
           = (beta E_w[U] - ln mean_d exp(beta U_d)) / ln 2

(the second line substitutes ``w_d = exp(beta U_d) / sum exp(beta U)``). Properties:

- range ``[0, log2 D]``: 0 exactly for uniform weights (beta = 0, or all utilities equal),
  ``log2 D`` only for a single sample with all the weight (beta -> inf, a unique best sample);
- ``KL_hat <= log2(D / ESS)``: KL is the Rényi divergence of order 1, ``log2(D sum w^2)`` the one
  of order 2, and Rényi divergences grow with the order. A budget of K bits therefore caps the
  effective sample size at ``D 2^-K`` (K = 1: half the samples, K = 4: a sixteenth);
- bias: it is the plug-in (self-normalised importance sampling) estimate of the true
  ``KL(pi || q)`` of the tilt. Where the true KL is small against ``log2 D`` the bias is
  O(1/D). Where it is not, the estimate is biased low and saturates: D samples can never
  describe a policy more than ``log2 D`` bits from q, and the heavy tail of ``exp(beta U)`` is
  under-sampled well before that. Mean estimate on a Gaussian tilt (U = x, x ~ N(0, 1) under q,
  whose true KL is ``beta^2 / (2 ln 2)`` bits; 2000 draws per cell):

  | true KL | D = 10 | D = 30 | D = 100 | D = 400 |
  |---:|---:|---:|---:|---:|
  | 0.5 | 0.40 | 0.47 | 0.49 | 0.50 |
  | 1 | 0.70 | 0.86 | 0.96 | 0.99 |
  | 2 | 1.14 | 1.52 | 1.75 | 1.91 |
  | 4 | 1.64 | 2.28 | 2.88 | 3.39 |

  So at small D a budget of K bits buys a policy that is really more than K bits from q.
  ``KL_hat = K`` is what an update can measure, and it is what the root find solves.

**Monotone in beta.** Write ``f(beta) = beta E_w[U] - ln mean exp(beta U)`` (nats); w is an
exponential-family tilt of the uniform weights with natural parameter beta, so
``d/dbeta ln mean exp(beta U) = E_w[U]`` and ``d/dbeta E_w[U] = Var_w(U)``. Hence

    f'(beta) = E_w[U] + beta Var_w(U) - E_w[U] = beta Var_w(U) >= 0,

strictly positive for beta > 0 unless all utilities are equal (every w_d > 0 for finite beta).
The same argument holds for the true KL of the tilt of q. ``f`` rises like
``beta^2 Var(U) / 2`` at small beta and levels off at ``ln(D / m)``, m the number of samples that
share the best utility.

**The root find.** Solve ``h(t) = ln f(e^t) - ln K = 0`` for ``t = ln beta``: in these
coordinates the small-beta regime is a straight line of slope 2 (one Newton step from anywhere
on it), the tolerance ``|f - K| <= rtol K`` is a band of constant width, and the five decades of
``[beta_min, beta_max]`` are a short interval. The derivative is closed-form,
``h'(t) = beta^2 Var_w(U) / f``, and comes out of the same pass over the D utilities as f
(sums of ``e``, ``e u``, ``e u^2`` with ``e = exp(beta u)``), so a Newton step costs one pass of D
exponentials. Newton is safeguarded by the bracket of evaluated points: a step that would leave
it, or that did not halve ``|h|``, is replaced by bisection in ``t`` (the geometric mean in
beta); an end of ``[beta_min, beta_max]`` is evaluated only when the iteration reaches for it,
so a clipped budget is detected there and a reachable one never pays for the ends. Start: the
caller's ``beta_init`` (the previous update's beta: consecutive updates see similar utilities),
else the second-order guess ``beta = sqrt(2 K / Var(U))``, exact as K -> 0 and left of the root
whenever the utilities' left tail is heavier than the right (collisions), from where Newton on
the concave-looking ``h`` climbs without overshooting. Typically 2 to 4 passes.

**Edge cases** (every returned beta lies in ``[beta_min, beta_max]``):

- budget 0: ``beta_min`` (the least rational end). Its weights differ from the prior's by
  ``(beta_min std(U))^2 / 2`` nats: 1e-5 to 1e-4 bits at the default and the documented
  utility spreads (more when some samples collide). The reported KL is what ``beta_min``
  really spends.
- budget below what ``beta_min`` already spends: ``beta_min`` (the floor wins, reported).
- budget above what ``beta_max`` can spend (always for ``K >= log2 D``): ``beta_max``, whose
  weights are the argmax up to near-ties; the reported KL is the (smaller) spend.
- all utilities equal: the weights are uniform for every beta, KL = 0, and no budget > 0 can be
  spent. ``beta_max`` is returned: the constraint is slack, so its multiplier ``1 / beta`` is 0
  (KKT), and it is the limit of nearly equal utilities, whose root runs off to ``beta_max``.
  The weights, and so the update, are the same whatever beta is.
- NaN or infinite utilities are refused with a ValueError before the root find starts (the
  kernel's first pass over U checks them and returns at once; nothing else is computed).

**The range.** ``beta`` means something only against the scale of U (docs/planner.md,
`agent.planner.utility`): with the default weights the samples of one update differ by tens of
units in free space, and one step in a safety zone costs 200 to 400. ``BETA_MIN = 1e-4`` gives
log-weight spreads of a few thousandths of a nat: the prior, for every practical purpose (even a
sample that collides on all 20 steps keeps ``exp(-0.8)`` of the best weight). ``BETA_MAX = 10``
makes one unit of utility (0.1 m of goal distance on one step) a factor ``exp(-10) = 5e-5``:
the argmax, beyond which nothing the planner can use changes. The paper's 0.03 to 0.1 sits in
the middle of the range on a log scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from agent.planner.best_response import AgentProblem, BestResponseResult, sample_utilities
from agent.planner.weights import importance_weights
from agent.priors.base import Prior

BETA_MIN = 1e-4
"""Default least rationality level: the prior's weights, for the documented reward scale."""
BETA_MAX = 10.0
"""Default greatest rationality level: the argmax, for the documented reward scale."""
RTOL = 0.01
"""Default tolerance of the root find: ``|KL - K| <= RTOL K``."""
MAX_ITER = 20
"""Default most passes over the utilities the root find makes."""
MAX_BUDGET_BITS = 64.0
"""No D a computer can hold spends more: ``log2 D <= 64``."""

_LN2 = math.log(2.0)
# Samples more than 40 nats below the best one (weight ratio exp(-40) = 4e-18) add nothing to
# sums that are >= 1 (the best sample adds exactly 1): their exponential is taken as 0.
_EXP_CUTOFF = -40.0

CONVERGED, AT_BETA_MIN, AT_BETA_MAX, NO_SPREAD, MAX_ITERATIONS, NOT_FINITE = 0, 1, 2, 3, 4, 5
_LIMIT = {
    CONVERGED: "",
    AT_BETA_MIN: "beta_min",
    AT_BETA_MAX: "beta_max",
    NO_SPREAD: "no_spread",
    MAX_ITERATIONS: "max_iterations",
}


def check_budget(bits: float, name: str = "budget_bits") -> float:
    """A budget of information [bits]: a finite number in ``[0, MAX_BUDGET_BITS]``.

    Returns:
        The budget as a float.

    Raises:
        ValueError: naming the parameter and what arrived.
    """
    if type(bits) is float and 0.0 <= bits <= MAX_BUDGET_BITS:  # the common case, fast
        return bits
    if isinstance(bits, bool) or not isinstance(bits, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a number of bits, got {bits!r}")
    b = float(bits)
    if math.isnan(b):
        raise ValueError(f"{name} must be a number of bits, got NaN")
    if math.isinf(b):
        raise ValueError(f"{name} must be finite, got {b}")
    if b < 0:
        raise ValueError(f"{name} must be >= 0 bits, got {b:g}")
    if b > MAX_BUDGET_BITS:
        raise ValueError(
            f"{name} must be <= {MAX_BUDGET_BITS:g} bits (log2 D for any D that fits in memory), "
            f"got {b:g}"
        )
    return b


def check_beta_range(beta_min: float, beta_max: float) -> tuple[float, float]:
    """``0 < beta_min <= beta_max < inf``; raises ValueError naming what arrived."""
    lo, hi = float(beta_min), float(beta_max)
    if not (0 < lo < math.inf):
        raise ValueError(f"beta_min must be finite and > 0, got {beta_min}")
    if not (lo <= hi < math.inf):
        raise ValueError(f"beta_max must be finite and >= beta_min = {lo:g}, got {beta_max}")
    return lo, hi


def kl_bits(w: np.ndarray) -> float:
    """The KL divergence of the weighted samples from the prior's: ``sum_d w_d log2(D w_d)``.

    The plug-in estimate of ``KL(pi || q)`` (see the module docstring for its range and bias);
    samples with zero weight add nothing (the limit of ``x log x``).

    Args:
        w: (D,) normalised importance weights (non-negative, summing to 1), as
            `importance_weights` returns them.

    Returns:
        The estimate in bits, in ``[0, log2 D]``.
    """
    w = np.asarray(w, dtype=np.float64)
    if w.ndim != 1 or w.shape[0] < 1:
        raise ValueError(f"kl_bits: w must be a non-empty (D,) array, got shape {w.shape}")
    D = w.shape[0]
    p = w[w > 0]
    kl = float(np.dot(p, np.log(D * p))) / _LN2
    return min(max(kl, 0.0), math.log2(D))


# 1/k! for k = 15 .. 0: the Taylor series of exp, evaluated by Horner's rule in `_exp_tail`.
_C15, _C14, _C13, _C12, _C11, _C10, _C9, _C8, _C7, _C6, _C5, _C4, _C3, _C2, _C1, _C0 = (
    1.0 / math.factorial(k) for k in range(15, -1, -1)
)


@nb.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _exp_tail(x):
    """``exp(x)`` for ``x <= 0``, as ``exp(x / 64)^64``; 0 below ``_EXP_CUTOFF``.

    Only multiplies and adds, so the loop over the samples vectorises (libm's exp does not, and
    it was two thirds of the root find's time). ``x / 64`` lies in ``[-0.625, 0]``, where the
    degree-15 Taylor polynomial is exact to 3e-17; the six squarings multiply the relative error
    by 64: measured max 1.7e-14 on ``[-40, 0]``.
    """
    y = max(x, _EXP_CUTOFF) * 0.015625
    p = _C15
    p = p * y + _C14
    p = p * y + _C13
    p = p * y + _C12
    p = p * y + _C11
    p = p * y + _C10
    p = p * y + _C9
    p = p * y + _C8
    p = p * y + _C7
    p = p * y + _C6
    p = p * y + _C5
    p = p * y + _C4
    p = p * y + _C3
    p = p * y + _C2
    p = p * y + _C1
    p = p * y + _C0
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p if x > _EXP_CUTOFF else 0.0


@nb.njit(cache=True, fastmath=True, nogil=True, error_model="numpy")
def _tilt(U, U_max, beta):
    """KL [nats] of the weights ``exp(beta U)`` from uniform, and their variance of U.

    One pass over the (D,) finite utilities U, shifted by their maximum so that every exponent
    is <= 0 and the best sample adds exactly 1 to ``S``.

    Returns:
        ``(f, Var_w(U))`` with ``f = beta E_w[U] - ln mean exp(beta U)``, clipped at 0.
    """
    D = U.shape[0]
    S = 0.0
    S1 = 0.0
    S2 = 0.0
    for d in range(D):
        u = U[d] - U_max
        e = _exp_tail(beta * u)  # Eq. 5: w_d = e / S
        S += e
        S1 += e * u
        S2 += e * u * u
    m1 = S1 / S
    var = max(S2 / S - m1 * m1, 0.0)
    f = beta * m1 - np.log(S / D)  # sum_d w_d ln(D w_d)
    return max(f, 0.0), var


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _solve(U, K, beta_min, beta_max, beta_init, rtol, max_iter):
    """Find beta in [beta_min, beta_max] with KL_hat(beta) = K nats (see the module docstring).

    Args:
        U: (D,) float64 utilities, read in place (any NaN or inf: status NOT_FINITE, nothing
            else done). K: budget [nats], >= 0.
        beta_init: first iterate, or <= 0 for the second-order guess.

    Returns:
        ``(beta, f, passes, status)``: beta, the KL it spends [nats], passes over U made, and
        the status code.
    """
    D = U.shape[0]
    U_max = U[0]
    U_min = U[0]
    for d in range(D):  # the refusal of NaN and inf happens here, before any iteration
        if not np.isfinite(U[d]):
            return np.nan, np.nan, 0, NOT_FINITE
        U_max = max(U_max, U[d])
        U_min = min(U_min, U[d])
    if K <= 0.0:
        f, _ = _tilt(U, U_max, beta_min)
        return beta_min, f, 1, AT_BETA_MIN
    if U_max == U_min:
        return beta_max, 0.0, 0, NO_SPREAD
    t_min = np.log(beta_min)
    t_max = np.log(beta_max)
    if beta_init > 0.0:
        t = np.log(beta_init)
    else:  # second order: KL ~ beta^2 Var(U) / 2
        s1 = 0.0
        s2 = 0.0
        for d in range(D):
            u = U[d] - U_max
            s1 += u
            s2 += u * u
        var_q = max(s2 / D - (s1 / D) ** 2, 1e-300)
        t = 0.5 * np.log(2.0 * K / var_q)
    lnK = np.log(K)
    if K >= np.log(D):  # no weights spend more than ln D: go straight to the top
        t = t_max
    t = min(max(t, t_min), t_max)
    lo, hi = t_min, t_max  # the bracket; its ends count only once evaluated
    lo_seen = False
    hi_seen = False
    best_t, best_f, best_err = t, 0.0, np.inf
    h_prev = np.inf
    for it in range(max_iter):
        beta = beta_max if t >= t_max else (beta_min if t <= t_min else np.exp(t))
        f, var = _tilt(U, U_max, beta)
        if abs(f - K) <= rtol * K:
            return beta, f, it + 1, CONVERGED
        h = np.log(f) - lnK if f > 0.0 else -np.inf
        if abs(h) < best_err:
            best_t, best_f, best_err = t, f, abs(h)
        if h < 0.0:
            if t >= t_max:
                return beta_max, f, it + 1, AT_BETA_MAX
            lo, lo_seen = t, True
        else:
            if t <= t_min:
                return beta_min, f, it + 1, AT_BETA_MIN
            hi, hi_seen = t, True
        # Newton on h(t) = ln f - ln K, h'(t) = beta^2 Var_w(U) / f.
        slope = beta * beta * var / f if f > 0.0 else 0.0
        if slope > 0.0 and np.isfinite(h):
            t_new = t - h / slope
        else:
            t_new = np.inf if h < 0.0 else -np.inf
        slow = abs(h) > 0.5 * h_prev and lo_seen and hi_seen
        h_prev = abs(h)
        if t_new >= hi:
            t_new = 0.5 * (lo + hi) if hi_seen else t_max  # reach for beta_max once
        elif t_new <= lo:
            t_new = 0.5 * (lo + hi) if lo_seen else t_min  # reach for beta_min once
        elif slow:
            t_new = 0.5 * (lo + hi)
        t = t_new
    return min(max(np.exp(best_t), beta_min), beta_max), best_f, max_iter, MAX_ITERATIONS


def _as_utilities(U: np.ndarray) -> np.ndarray:
    U = np.ascontiguousarray(U, dtype=np.float64)
    if U.ndim != 1 or U.shape[0] < 1:
        raise ValueError(f"utilities must be a non-empty (D,) array, got shape {U.shape}")
    return U


def _run(U: np.ndarray, K: float, lo: float, hi: float, b0: float, rtol: float, max_iter: int):
    """The kernel, with its refusal of non-finite utilities turned into a ValueError."""
    beta, f, passes, status = _solve(U, K, lo, hi, b0, rtol, max_iter)
    if status == NOT_FINITE:
        bad = int(np.count_nonzero(~np.isfinite(U)))
        raise ValueError(
            f"utilities must be finite, got {bad} NaN or infinite of {U.shape[0]} samples"
        )
    return float(beta), float(f) / _LN2, int(passes), int(status)


def _check_options(
    budget_bits: float,
    beta_min: float,
    beta_max: float,
    beta_init: float | None,
    rtol: float,
    max_iter: int,
) -> tuple[float, float, float, float]:
    """Validated ``(K [nats], beta_min, beta_max, beta_init or -1)``."""
    K = check_budget(budget_bits)
    lo, hi = check_beta_range(beta_min, beta_max)
    if not 0 < rtol < 1:
        raise ValueError(f"rtol must be in (0, 1), got {rtol}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    if beta_init is not None and not (0 < beta_init < math.inf):
        raise ValueError(f"beta_init must be finite and > 0, got {beta_init}")
    return K * _LN2, lo, hi, -1.0 if beta_init is None else float(beta_init)


def beta_for_budget(
    U: np.ndarray,
    budget_bits: float,
    *,
    beta_min: float = BETA_MIN,
    beta_max: float = BETA_MAX,
    beta_init: float | None = None,
    rtol: float = RTOL,
    max_iter: int = MAX_ITER,
) -> tuple[float, float]:
    """The beta whose weights ``w ∝ exp(beta U)`` spend the budget: ``KL_hat(beta) = K`` (Eq. 3).

    Args:
        U: (D,) finite utilities of the samples (read, not copied, when float64 contiguous).
        budget_bits: K, the information the update may spend [bits] (`check_budget`).
        beta_min, beta_max: the range beta is clipped to, ``0 < beta_min <= beta_max``.
        beta_init: first iterate (e.g. the previous update's beta); None: a second-order guess.
        rtol: stop when ``|KL_hat - K| <= rtol K``.
        max_iter: most passes over U (each one D exponentials).

    Returns:
        ``(beta, kl_bits)``: the rationality level and the KL its weights spend [bits]; within
        ``rtol`` of K when K is reachable in the range, else the clipped end's spend (module
        docstring, edge cases).

    Raises:
        ValueError: a bad budget, range or option, or NaN / infinite utilities.
    """
    K, lo, hi, b0 = _check_options(budget_bits, beta_min, beta_max, beta_init, rtol, max_iter)
    beta, kl, _, _ = _run(_as_utilities(U), K, lo, hi, b0, rtol, max_iter)
    return beta, kl


@dataclass(frozen=True)
class BudgetResponseResult(BestResponseResult):
    """`BestResponseResult` of an update whose beta the budget chose.

    Attributes:
        beta: the rationality level the root find picked.
        kl_bits: KL_hat its weights spend [bits] (`kl_bits` of ``weights``).
        passes: passes over the D utilities the root find made.
        limit: why beta stopped where it did when not at the budget: ``""`` (it spends the
            budget), ``beta_min``, ``beta_max``, ``no_spread`` (all utilities equal) or
            ``max_iterations``.
    """

    beta: float
    kl_bits: float
    passes: int
    limit: str


def residual_mean_update(
    A_bar: np.ndarray, dA: np.ndarray, w: np.ndarray, bound_mps: float
) -> np.ndarray:
    """The residual mean update of `best_response`, reproduced operation for operation.

    Args:
        A_bar: (H, 3) float64 current mean [m/s]. dA: (H, 3, D) the perturbations [m/s].
        w: (D,) normalised weights. bound_mps: the new mean's largest step norm [m/s].

    Returns:
        (H, 3) the new mean: ``A_bar + sum_d w_d dA_d`` (Eq. 6) with each step's norm bounded.
    """
    new = A_bar + dA @ w  # Eq. 6: sum_d w_d (A_bar + dA_d), from the unclipped samples
    n = np.linalg.norm(new, axis=1, keepdims=True)
    return np.where(n > bound_mps, new * (bound_mps / np.maximum(n, 1e-300)), new)


def mean_bound_mps(prior: Prior, problem: AgentProblem) -> float:
    """The bound `best_response` puts on the residual mean's step norm [m/s]: a residual may
    need to cancel a full-speed policy action and replace it by another one."""
    return problem.limits.speed_max_mps * (2.0 if prior.closed_loop else 1.0)


def best_response_with_budget(
    A_bar: np.ndarray,
    problem: AgentProblem,
    prior: Prior,
    budget_bits: float,
    D: int,
    rng: np.random.Generator,
    *,
    beta_min: float = BETA_MIN,
    beta_max: float = BETA_MAX,
    beta_init: float | None = None,
    rtol: float = RTOL,
    max_iter: int = MAX_ITER,
) -> BudgetResponseResult:
    """One update like `best_response` (Eq. 6, residual mean) with beta chosen by the budget.

    The D utilities are computed once; only the weights depend on beta, so the root find
    (`beta_for_budget`) reuses them, and the mean update is `best_response`'s. With
    ``beta_min == beta_max == b`` the result equals ``best_response(..., beta=b, ...)`` bit for
    bit (same draws from ``rng``). Only the residual mean (`best_response`'s default) is
    offered: ``literal`` is a measurement mode of `best_response` (docs/informed-prior.md).

    Args:
        A_bar: (H, 3) current mean [m/s].
        problem, prior, D, rng: as for `best_response`.
        budget_bits: K [bits], see `check_budget`.
        beta_min, beta_max, beta_init, rtol, max_iter: as for `beta_for_budget`; pass the
            previous update's ``beta`` as ``beta_init`` to warm-start.

    Returns:
        The new mean, the diagnostics of `best_response`, and the chosen beta and its spend.
    """
    if D < 1:
        raise ValueError(f"best_response_with_budget: D must be >= 1, got {D}")
    K, lo, hi, b0 = _check_options(budget_bits, beta_min, beta_max, beta_init, rtol, max_iter)
    A_bar = np.ascontiguousarray(A_bar, dtype=np.float64)
    H = A_bar.shape[0]
    dA = prior.perturbations(rng, D, H)
    U = sample_utilities(A_bar, dA, problem, prior)  # Algorithm 1 l.8-16, once
    beta, kl, passes, status = _run(U, K, lo, hi, b0, rtol, max_iter)
    w, ess = importance_weights(U, beta)  # Eq. 5
    new = residual_mean_update(A_bar, dA, w, mean_bound_mps(prior, problem))
    return BudgetResponseResult(
        A_bar=new,
        utilities=U,
        weights=w,
        ess=ess,
        beta=beta,
        kl_bits=kl,
        passes=passes,
        limit=_LIMIT[status],
    )
