"""sigma=auto: the ESS-band controller of the prior's spread."""

import functools
import itertools
import math

import numpy as np
import pytest

from agent.planner import AgentProblem, agent_rng, best_response, plan_rollout, shift_plan
from agent.planner.exploration import BAND, RATE, SIGMA_HI_MPS, SIGMA_LO_MPS, next_sigma
from agent.priors.informed import InformedPrior, default_model_path, load_policy_model
from scenario.files import load_scenario

# --- the controller ------------------------------------------------------------------------


def test_few_effective_samples_narrow_flat_weights_widen_the_band_holds():
    D = 30
    assert next_sigma(0.5, 2.0, D) == pytest.approx(0.5 / RATE)  # ESS/D 0.07 < 0.1
    assert next_sigma(0.5, 20.0, D) == pytest.approx(0.5 * RATE)  # ESS/D 0.67 > 0.5
    assert next_sigma(0.5, 9.0, D) == 0.5  # 0.3: inside
    assert next_sigma(0.5, 3.0, D) == 0.5  # the band's edges are inside
    assert next_sigma(0.5, 15.0, D) == 0.5


def test_the_spread_stays_in_its_range():
    assert next_sigma(SIGMA_LO_MPS, 1.0, 30) == SIGMA_LO_MPS
    assert next_sigma(SIGMA_HI_MPS, 30.0, 30) == SIGMA_HI_MPS
    assert next_sigma(5.0, 9.0, 30) == SIGMA_HI_MPS  # a spread from outside is clipped in
    assert next_sigma(0.01, 9.0, 30) == SIGMA_LO_MPS
    assert next_sigma(0.3, 30.0, 30, lo=0.2, hi=0.35, rate=2.0) == 0.35


def test_it_is_deterministic_and_monotone_in_ess():
    D = 400
    out = [next_sigma(0.4, ess, D) for ess in np.linspace(1.0, D, 200)]
    assert out == [next_sigma(0.4, ess, D) for ess in np.linspace(1.0, D, 200)]
    assert all(b >= a for a, b in itertools.pairwise(out))
    assert set(out) == {0.4 / RATE, 0.4, 0.4 * RATE}


@pytest.mark.parametrize(
    "args, kwargs, message",
    [
        ((0.0, 5.0, 30), {}, "sigma must be finite and > 0 m/s, got 0.0"),
        ((math.nan, 5.0, 30), {}, "sigma must be finite and > 0 m/s, got nan"),
        ((0.5, 0.5, 30), {}, r"ess must be in \[1, D = 30\], got 0.5"),
        ((0.5, 31.0, 30), {}, r"ess must be in \[1, D = 30\], got 31.0"),
        ((0.5, 5.0, 0), {}, "D must be an integer >= 1, got 0"),
        ((0.5, 5.0, 3.0), {}, "D must be an integer >= 1, got 3.0"),
        ((0.5, 5.0, 30), {"lo": 0.0}, "lo must be finite and > 0 m/s, got 0.0"),
        ((0.5, 5.0, 30), {"hi": 0.05}, "hi must be finite and >= lo = 0.1 m/s, got 0.05"),
        ((0.5, 5.0, 30), {"band": (0.5, 0.1)}, r"band must satisfy 0 < low < high <= 1"),
        ((0.5, 5.0, 30), {"band": (0.0, 0.5)}, r"band must satisfy 0 < low < high <= 1"),
        ((0.5, 5.0, 30), {"band": 0.3}, "band must be two fractions of D, got 0.3"),
        ((0.5, 5.0, 30), {"rate": 1.0}, "rate must be finite and > 1, got 1.0"),
    ],
)
def test_bad_arguments_raise_naming_them(args, kwargs, message):
    with pytest.raises(ValueError, match=message):
        next_sigma(*args, **kwargs)


def test_uniform_weights_with_rounding_are_accepted():
    w = np.full(400, 1 / 400)
    ess = 1.0 / float(w @ w)  # may exceed 400 in the last bits
    assert next_sigma(0.5, ess, 400) == pytest.approx(0.5 * RATE)


def plant(sigma: float, scale: float = 0.3) -> float:
    """A model world: ESS / D falls as the spread grows (wider samples, more unequal weights)."""
    return math.exp(-sigma / scale)


@pytest.mark.parametrize("start", [SIGMA_LO_MPS, 0.5, SIGMA_HI_MPS])
def test_on_a_model_world_it_enters_the_band_and_stays(start):
    D, sigma, fractions = 1000, start, []
    for _ in range(40):
        r = plant(sigma)
        fractions.append(r)
        sigma = next_sigma(sigma, max(1.0, r * D), D)
    # In band for sigma in [0.3 ln 2, 0.3 ln 10] = [0.21, 0.69], wider than one step of 1.25.
    first = next(i for i, r in enumerate(fractions) if BAND[0] <= r <= BAND[1])
    assert first <= 8
    assert all(BAND[0] <= r <= BAND[1] for r in fractions[first:])


def test_a_band_above_what_the_budget_allows_walks_sigma_down_to_lo():
    # With a budget of K bits ESS / D <= 2^-K: at K = 4, 0.0625 < the band's 0.1.
    D, sigma = 400, 0.5
    for _ in range(30):
        ess = max(1.0, min(plant(sigma), 2.0**-4) * D)
        sigma = next_sigma(sigma, ess, D)
    assert sigma == SIGMA_LO_MPS


# --- env1 with the shipped informed prior ----------------------------------------------------


@functools.cache
def shipped_model():
    return load_policy_model(default_model_path())


def informed(sigma: float) -> InformedPrior:
    """An informed prior with the shipped model (loaded once) and the given noise spread."""
    return InformedPrior(model=shipped_model(), sigma_mps=sigma)


def fly_env1(seed: int, sigma0: float, auto: bool, ticks: int = 40) -> dict:
    """env1's agent, beta, D and updates per tick, flown ``ticks`` steps with the informed prior;
    with ``auto`` its sigma follows `next_sigma` after every update."""
    sc = load_scenario("env1")
    ag, lim, ep = sc.agents[0], sc.limits, sc.episode
    x, goal = np.array(ag.start, float), np.array(ag.goal, float)
    A, sigma = np.zeros((ep.horizon_steps, 3)), sigma0
    sigmas, fractions = [], []
    for t in range(ticks):
        rng = agent_rng(seed, ag.id, t)
        problem = AgentProblem(
            x0=x, goal=goal, obstacles=sc.obstacles, limits=lim, weights=sc.weights
        )
        for _ in range(ep.n_ibr * ep.n_up):
            prior = informed(sigma)
            res = best_response(A, problem, prior, ag.beta, ag.num_samples, rng)
            A = res.A_bar
            sigmas.append(sigma)
            fractions.append(res.ess / ag.num_samples)
            if auto:
                sigma = next_sigma(sigma, res.ess, ag.num_samples)
        actions, _ = plan_rollout(x, A, prior, goal, lim)
        x = x + lim.dt_s * actions[0]
        A = shift_plan(A)
    return {
        "sigma": np.array(sigmas),
        "ess_frac": np.array(fractions),
        "distance_m": float(np.linalg.norm(x - goal)),
    }


WARMUP = 30  # updates (10 ticks) before the band is judged
SEEDS = range(5)


def in_band(run) -> float:
    f = run["ess_frac"][WARMUP:]
    return float(np.mean((f >= BAND[0]) & (f <= BAND[1])))


@pytest.fixture(scope="module")
def env1_runs():
    """40 ticks (the transit: the goal is 50 full-speed steps away) x 3 updates, 5 seeds, with
    sigma=auto from both ends and the middle, and with fixed sigma at the ends: about 1 s."""
    return {
        (auto, s0): [fly_env1(seed, s0, auto) for seed in SEEDS]
        for auto, s0 in [(True, 0.1), (True, 0.5), (True, 1.0), (False, 0.1), (False, 1.0)]
    }


@pytest.mark.parametrize("sigma0", [0.1, 0.5, 1.0])
def test_sigma_auto_stays_in_bounds_and_settles_in_the_ess_band_on_env1(env1_runs, sigma0):
    # Measured (5 seeds): 81-89% of the updates after the warm-up in the band; sigma settles
    # between 0.26 and 0.78, around the hand-tuned 0.5 from either end.
    for run in env1_runs[True, sigma0]:
        assert np.all((run["sigma"] >= SIGMA_LO_MPS) & (run["sigma"] <= SIGMA_HI_MPS))
        assert in_band(run) >= 0.7
        assert BAND[0] <= np.median(run["ess_frac"][WARMUP:]) <= BAND[1]
        settled = np.median(run["sigma"][WARMUP:])
        assert SIGMA_LO_MPS < settled < SIGMA_HI_MPS  # not pinned at either clip


def test_sigma_auto_beats_either_end_of_the_range_on_env1(env1_runs):
    # Fixed at the ends the band is missed most of the time (measured: 0.34 of updates at 0.1,
    # where the weights are too flat, 0.38 at 1.0, where a few samples carry them), and at
    # 0.1 the drone lags (stuck behind the policy's own plan): 3.6 m from the goal after 40
    # ticks, against 2.5 m with sigma=auto.
    auto = [in_band(r) for s0 in (0.1, 0.5, 1.0) for r in env1_runs[True, s0]]
    for s0 in (0.1, 1.0):
        fixed = [in_band(r) for r in env1_runs[False, s0]]
        assert np.mean(auto) > np.mean(fixed) + 0.3
    lag_fixed = np.mean([r["distance_m"] for r in env1_runs[False, 0.1]])
    lag_auto = np.mean([r["distance_m"] for s0 in (0.1, 0.5, 1.0) for r in env1_runs[True, s0]])
    assert lag_auto < lag_fixed - 0.5
