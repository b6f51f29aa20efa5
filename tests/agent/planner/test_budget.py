"""The information budget (Eq. 3): the KL estimator, the root find for beta, the budgeted update."""

import itertools
import math

import numpy as np
import pytest

from agent.planner import (
    AgentProblem,
    agent_rng,
    best_response,
    importance_weights,
    plan_rollout,
    shift_plan,
    trajectory_utility,
)
from agent.planner.best_response import sample_utilities
from agent.planner.budget import (
    BETA_MAX,
    BETA_MIN,
    _run,
    best_response_with_budget,
    beta_for_budget,
    check_budget,
    kl_bits,
    mean_bound_mps,
    residual_mean_update,
)
from agent.priors import GaussianPrior, UniformPrior
from agent.priors.informed import InformedPrior
from scenario.files import load_scenario
from tests.agent.planner.toys import GoalSeekingPrior, open_problem

LN2 = math.log(2.0)


def direct_kl_bits(w) -> float:
    """The definition, term by term in Python floats: sum_d w_d log2(D w_d)."""
    D = len(w)
    return sum(float(x) * math.log2(D * float(x)) for x in w if x > 0)


def utility_zoo(seed: int) -> list[np.ndarray]:
    """Utilities of the shapes the planner produces, and some it should survive."""
    rng = np.random.default_rng(seed)
    out = []
    for D in (2, 5, 10, 30, 400):
        free = rng.normal(-500.0, 30.0, D)  # free space: tens of units apart
        hits = free - 200.0 * rng.integers(0, 20, D) * (rng.random(D) < 0.3)  # some collide
        ties = -10.0 * rng.integers(0, 3, D).astype(float)  # a few distinct values
        tiny = -1e7 + rng.normal(0.0, 1e-3, D)  # huge offset, tiny spread
        out += [free, hits, ties, tiny]
    return out


def reference_kl(U, beta) -> float:
    return kl_bits(importance_weights(U, beta)[0])


# --- the estimator ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_kl_bits_is_the_definition(seed):
    for U in utility_zoo(seed):
        for beta in (0.0, 1e-3, 0.03, 0.1, 1.0, 10.0):
            w, _ = importance_weights(U, beta)
            assert kl_bits(w) == pytest.approx(direct_kl_bits(w), rel=1e-12, abs=1e-12)


def test_kl_bits_spans_zero_to_log2_d():
    for D in (1, 2, 10, 400):
        assert kl_bits(np.full(D, 1.0 / D)) == pytest.approx(0.0, abs=1e-12)
        one_hot = np.zeros(D)
        one_hot[D // 2] = 1.0
        assert kl_bits(one_hot) == pytest.approx(math.log2(D), abs=1e-12)
    # Two of four samples share the weight: one bit.
    assert kl_bits(np.array([0.5, 0.0, 0.5, 0.0])) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_kl_is_at_most_log2_of_d_over_ess(seed):
    # Rényi divergences grow with their order: KL (order 1) <= log2(D sum w^2) (order 2).
    for U in utility_zoo(seed):
        for beta in (1e-3, 0.03, 0.3, 3.0):
            w, ess = importance_weights(U, beta)
            assert kl_bits(w) <= math.log2(len(U) / ess) + 1e-9


def test_kl_of_a_gaussian_tilt_matches_theory_at_large_d_and_is_low_at_small_d():
    # U = x, x ~ N(0, 1) under q: the tilt exp(beta x) q is N(beta, 1), KL = beta^2 / 2 nats.
    rng = np.random.default_rng(0)
    for true_bits in (0.5, 1.0, 2.0):
        beta = math.sqrt(2.0 * true_bits * LN2)
        assert reference_kl(rng.standard_normal(200_000), beta) == pytest.approx(
            true_bits, rel=0.03
        )
        # At D = 10 the plug-in estimate is biased low (module docstring's table).
        small = np.mean([reference_kl(rng.standard_normal(10), beta) for _ in range(500)])
        assert small < 0.9 * true_bits


def test_kernel_kl_agrees_with_the_weights_it_picks():
    for U in utility_zoo(7):
        for K in (0.1, 1.0, 3.0):
            beta, kl = beta_for_budget(U, K)
            assert kl == pytest.approx(reference_kl(U, beta), rel=1e-9, abs=1e-10)


# --- monotone in beta --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_kl_is_monotone_in_beta_with_slope_beta_var(seed):
    # Seeded property test (hypothesis is not installed): random utilities of every shape.
    betas = np.logspace(-5, 2, 80)
    for U in utility_zoo(seed):
        kl = np.array([reference_kl(U, b) for b in betas])
        assert np.all(np.diff(kl) >= -1e-12), "KL fell as beta rose"
        # d KL / d beta = beta Var_w(U) [nats], checked by central differences where it matters.
        for b in (1e-3, 0.03):
            w, _ = importance_weights(U, b)
            var = float(w @ (U - w @ U) ** 2)
            h = 1e-4 * b
            slope = (reference_kl(U, b + h) - reference_kl(U, b - h)) * LN2 / (2 * h)
            if b * var > 1e-6:
                assert slope == pytest.approx(b * var, rel=1e-3)


def test_the_weighted_utility_never_falls_as_the_budget_grows():
    # d E_w[U] / d beta = Var_w(U) >= 0 and beta grows with the budget: a bigger budget always
    # buys the update weights with a higher expected utility, on the same samples.
    for U in utility_zoo(3):
        values = []
        for K in (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0):
            beta, _ = beta_for_budget(U, K)
            w, _ = importance_weights(U, beta)
            values.append(float(w @ U))
        assert all(b >= a - 1e-9 * abs(a) for a, b in itertools.pairwise(values))


# --- the root find -------------------------------------------------------------------------


def test_the_root_find_hits_every_reachable_budget_within_1_percent():
    rng = np.random.default_rng(11)
    reachable = 0
    for seed in range(20):
        for U in utility_zoo(seed):
            lo, hi = reference_kl(U, BETA_MIN), reference_kl(U, BETA_MAX)
            for K in rng.uniform(0.0, 1.1 * math.log2(len(U)), 4):
                beta, kl, passes, status = _run(U, K * LN2, BETA_MIN, BETA_MAX, -1.0, 0.01, 20)
                assert BETA_MIN <= beta <= BETA_MAX
                if 1.01 * lo < K < 0.99 * hi:
                    reachable += 1
                    assert abs(kl - K) <= 0.01 * K, (len(U), K, beta, kl)
                    assert status == 0 and passes <= 20
    assert reachable > 500


def test_a_warm_start_saves_passes():
    U = utility_zoo(0)[-3]  # D = 400, some collisions
    beta, _ = beta_for_budget(U, 2.0)
    cold = _run(U, 2.0 * LN2, BETA_MIN, BETA_MAX, -1.0, 0.01, 20)
    warm = _run(U, 2.0 * LN2, BETA_MIN, BETA_MAX, 1.1 * beta, 0.01, 20)
    assert warm[2] < cold[2] <= 6


@pytest.mark.parametrize("D", [2, 10, 30, 400])
def test_budgets_beyond_log2_d_clip_to_beta_max_and_report_the_spend(D):
    U = np.random.default_rng(D).normal(-500.0, 30.0, D)
    for K in (math.log2(D), math.log2(D) + 0.5, 64.0):
        beta, kl = beta_for_budget(U, K)
        assert beta == BETA_MAX
        assert kl == pytest.approx(reference_kl(U, BETA_MAX), abs=1e-10)
        assert kl <= math.log2(D) + 1e-12


def test_budgets_below_what_beta_min_spends_clip_to_beta_min():
    U = np.random.default_rng(0).normal(-500.0, 3000.0, 50)  # a very wide spread
    floor = reference_kl(U, BETA_MIN)
    assert floor > 1e-3
    beta, kl = beta_for_budget(U, floor / 10)
    assert beta == BETA_MIN and kl == pytest.approx(floor, rel=1e-9)


def test_a_narrower_beta_range_clips_there():
    U = np.random.default_rng(0).normal(-500.0, 30.0, 100)
    assert beta_for_budget(U, 6.0, beta_max=0.05)[0] == 0.05
    assert beta_for_budget(U, 0.01, beta_min=0.05)[0] == 0.05


def test_budget_zero_gives_beta_min_and_its_weights():
    U = np.random.default_rng(0).normal(-500.0, 30.0, 400)
    beta, kl = beta_for_budget(U, 0.0)
    assert beta == BETA_MIN and 0.0 <= kl < 1e-4  # the prior, to 1e-4 bits
    problem, prior = open_problem(), UniformPrior()
    A = np.zeros((20, 3))
    got = best_response_with_budget(A, problem, prior, 0.0, 64, np.random.default_rng(5))
    ref = best_response(A, problem, prior, BETA_MIN, 64, np.random.default_rng(5))
    assert got.beta == BETA_MIN and got.limit == "beta_min"
    assert np.array_equal(got.weights, ref.weights) and np.array_equal(got.A_bar, ref.A_bar)


def test_equal_utilities_cannot_spend_a_budget():
    U = np.full(50, -321.0)
    assert beta_for_budget(U, 2.0) == (BETA_MAX, 0.0)  # slack constraint: multiplier 1/beta = 0
    assert beta_for_budget(U, 0.0) == (BETA_MIN, 0.0)
    assert beta_for_budget(np.array([-5.0]), 1.0) == (BETA_MAX, 0.0)  # D = 1: nothing to weigh


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_utilities_are_refused(bad):
    U = np.linspace(-600.0, -400.0, 10)
    U[3] = bad
    with pytest.raises(ValueError, match=r"utilities must be finite, got 1 NaN or infinite of 10"):
        beta_for_budget(U, 1.0)
    with pytest.raises(ValueError, match=r"non-empty \(D,\) array, got shape \(2, 5\)"):
        beta_for_budget(np.zeros((2, 5)), 1.0)


# --- validation ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bits, message",
    [
        (-0.5, "budget_bits must be >= 0 bits, got -0.5"),
        (float("nan"), "budget_bits must be a number of bits, got NaN"),
        (float("inf"), "budget_bits must be finite, got inf"),
        (float("-inf"), "budget_bits must be finite, got -inf"),
        (65, "budget_bits must be <= 64 bits .* got 65"),
        (1e9, "budget_bits must be <= 64 bits .* got 1e\\+09"),
        ("2", "budget_bits must be a number of bits, got '2'"),
        (None, "budget_bits must be a number of bits, got None"),
        (True, "budget_bits must be a number of bits, got True"),
    ],
)
def test_bad_budgets_raise_naming_the_parameter(bits, message):
    with pytest.raises(ValueError, match=message):
        check_budget(bits)
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    with pytest.raises(ValueError, match=message):
        best_response_with_budget(np.zeros((20, 3)), open_problem(), UniformPrior(), bits, 8, rng)
    assert rng.bit_generator.state == state, "a refused update must not draw"


def test_good_budgets_pass_through():
    assert check_budget(0) == 0.0 and check_budget(np.float32(2.5)) == 2.5
    assert check_budget(64.0) == 64.0 and check_budget(np.int64(3)) == 3.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"beta_min": 0.0}, "beta_min must be finite and > 0, got 0.0"),
        ({"beta_min": -1.0}, "beta_min must be finite and > 0, got -1.0"),
        ({"beta_max": 1e-5}, "beta_max must be finite and >= beta_min = 0.0001, got 1e-05"),
        ({"beta_max": float("inf")}, "beta_max must be finite"),
        ({"rtol": 0.0}, "rtol must be in"),
        ({"max_iter": 0}, "max_iter must be >= 1"),
        ({"beta_init": -0.1}, "beta_init must be finite and > 0"),
    ],
)
def test_bad_options_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        beta_for_budget(np.linspace(-1.0, 0.0, 10), 1.0, **kwargs)


# --- the budgeted update is best_response's ------------------------------------------------


def priors():
    return [
        UniformPrior(),
        GaussianPrior(sigma_mps=0.4, eps_mps=0.1),
        GoalSeekingPrior(gain=0.8, sigma=0.3),  # closed loop, stepped in Python
        InformedPrior(),  # closed loop, the fused compiled kernel
    ]


@pytest.mark.parametrize("prior", priors(), ids=lambda p: p.kind)
@pytest.mark.parametrize("beta", [0.0001, 0.03, 1.0])
def test_with_a_pinned_beta_the_update_is_best_response_bit_for_bit(prior, beta):
    peers = np.linspace([2.0, 1.2, 1.0], [3.0, 1.2, 1.0], 20)[None]
    problem = open_problem(peers=peers)
    A = np.random.default_rng(2).uniform(-0.3, 0.3, (20, 3))
    got = best_response_with_budget(
        A, problem, prior, 1.5, 48, np.random.default_rng(9), beta_min=beta, beta_max=beta
    )
    ref = best_response(A, problem, prior, beta, 48, np.random.default_rng(9))
    assert got.beta == beta
    assert np.array_equal(got.utilities, ref.utilities)
    assert np.array_equal(got.weights, ref.weights)
    assert np.array_equal(got.A_bar, ref.A_bar)
    assert got.ess == ref.ess
    assert got.kl_bits == pytest.approx(kl_bits(ref.weights), abs=1e-10)


@pytest.mark.parametrize("prior", priors()[:3], ids=lambda p: p.kind)
def test_the_mean_update_reproduces_best_responses(prior):
    problem = open_problem()
    A = np.full((20, 3), 0.7)  # near the bound, so the norm clip acts
    dA = prior.perturbations(np.random.default_rng(4), 32, 20)
    U = sample_utilities(A, dA, problem, prior)
    w, _ = importance_weights(U, 0.05)
    new = residual_mean_update(A, dA, w, mean_bound_mps(prior, problem))
    ref = best_response(A, problem, prior, 0.05, 32, np.random.default_rng(4))
    assert np.array_equal(new, ref.A_bar)


# --- receding-horizon runs in the shipped single-agent worlds --------------------------------

WORLDS = ("env1", "env2", "env3")
BUDGETS = (0.5, 1.0, 2.0, 4.0)
T_975 = {9: 2.262, 19: 2.093}  # Student t, two-sided 95%, by degrees of freedom


def fly(scenario, K: float, seed: int, D: int) -> dict:
    """One receding-horizon episode of the scenario's agent with a budget of K bits per update.

    The scenario's prior, horizon, T and updates per tick; the episode's generators
    (`agent_rng`), so runs with different K see the same draws (common random numbers).
    """
    ag = scenario.agents[0]
    prior = ag.load_params().prior
    lim, ep = scenario.limits, scenario.episode
    x, goal = np.array(ag.start, float), np.array(ag.goal, float)
    A, beta = np.zeros((ep.horizon_steps, 3)), None
    kl, passes, limits, path = [], [], [], []
    for t in range(ep.steps):
        rng = agent_rng(ep.seed + seed, ag.id, t)
        problem = AgentProblem(
            x0=x, goal=goal, obstacles=scenario.obstacles, limits=lim, weights=scenario.weights
        )
        for _ in range(ep.n_ibr * ep.n_up):
            res = best_response_with_budget(A, problem, prior, K, D, rng, beta_init=beta)
            A, beta = res.A_bar, res.beta
            kl.append(res.kl_bits)
            passes.append(res.passes)
            limits.append(res.limit)
        actions, _ = plan_rollout(x, A, prior, goal, lim)
        x = x + lim.dt_s * actions[0]
        path.append(x)
        A = shift_plan(A)
    J = float(trajectory_utility(np.array(path), goal, scenario.obstacles, scenario.weights))
    return {"kl": kl, "passes": passes, "limits": limits, "J": J}


def runs(D: int | None, seeds: int) -> dict:
    out = {}
    for world in WORLDS:
        sc = load_scenario(world)
        d = D or sc.agents[0].num_samples
        for K in BUDGETS:
            out[world, K] = [fly(sc, K, s, d) for s in range(seeds)]
    return out


@pytest.fixture(scope="module")
def shipped_runs():
    """The shipped D (30) and uniform prior, 80 steps, 20 seeds: about 5 s."""
    return runs(None, 20)


@pytest.fixture(scope="module")
def large_d_runs():
    """D = 400, 80 steps, 10 seeds: about 5 s."""
    return runs(400, 10)


def paired(results, world, a, b) -> tuple[float, float]:
    """Mean and standard error over seeds of J(b) - J(a) (same seeds, same draws)."""
    d = np.array(
        [rb["J"] - ra["J"] for ra, rb in zip(results[world, a], results[world, b], strict=True)]
    )
    return float(d.mean()), float(d.std(ddof=1) / math.sqrt(len(d)))


@pytest.mark.parametrize("fixture", ["shipped_runs", "large_d_runs"])
@pytest.mark.parametrize("world", WORLDS)
@pytest.mark.parametrize("K", BUDGETS)
def test_an_update_spends_its_budget_in_every_world(request, fixture, world, K):
    results = request.getfixturevalue(fixture)[world, K]
    kl = np.concatenate([r["kl"] for r in results])
    assert kl.mean() == pytest.approx(K, rel=0.10)
    assert max(max(r["passes"]) for r in results) <= 20


@pytest.mark.parametrize("world", WORLDS)
def test_a_bigger_budget_never_lowers_utility_at_d_400(large_d_runs, world):
    # 10 seeds, paired: a drop counts only if the 95% interval of the paired difference lies
    # wholly below 0, i.e. mean + t(9) * SE < 0. Measured: every pair within its interval.
    for a, b in itertools.pairwise(BUDGETS):
        mean, se = paired(large_d_runs, world, a, b)
        assert mean + T_975[9] * se >= 0, f"J({b} bits) - J({a} bits) = {mean:.1f} +- {se:.1f}"


@pytest.mark.parametrize("world", WORLDS)
def test_at_30_samples_a_bigger_budget_helps_up_to_2_bits(shipped_runs, world):
    # 20 seeds, the same criterion with t(19).
    for a, b in ((0.5, 1.0), (1.0, 2.0)):
        mean, se = paired(shipped_runs, world, a, b)
        assert mean + T_975[19] * se >= 0, f"J({b} bits) - J({a} bits) = {mean:.1f} +- {se:.1f}"


def test_known_difference_at_30_samples_4_bits_is_too_many(shipped_runs):
    # Not monotone: with D = 30 a budget of 4 bits caps the ESS at 30 / 16 < 2 samples, the
    # mean follows single noisy samples, and utility falls well below 2 bits' in every world
    # (measured: about -530, -430 and -860 per episode). At D = 400 the same 4 bits leave
    # ESS <= 25 and cost nothing (the test above).
    for world in WORLDS:
        mean, se = paired(shipped_runs, world, 2.0, 4.0)
        assert mean + T_975[19] * se < 0, f"{world}: J(4) - J(2) = {mean:.1f} +- {se:.1f}"
