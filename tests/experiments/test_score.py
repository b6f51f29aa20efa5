"""The normalized score, and the paper's first claim: Informed-BR beats Uniform-BR at D = 10."""

import numpy as np
import pytest

from experiments.score import baseline_utilities, fly_random, normalized, run_utility, score_policy
from scenario import load_scenario

SEEDS = list(range(10))


@pytest.fixture(scope="module")
def env1():
    s = load_scenario("env1").with_overrides(beta=0.03)  # paper §V-B: beta = 0.03, sigma = 0.5
    return s, baseline_utilities(s, SEEDS)


def test_the_score_maps_random_to_zero_and_expert_to_one(env1):
    _, (J_rand, J_exp) = env1
    assert J_exp.mean() > J_rand.mean() + 1000
    assert normalized(J_rand, J_rand, J_exp, seeds=SEEDS).score == pytest.approx(0.0)
    assert normalized(J_exp, J_rand, J_exp, seeds=SEEDS).score == pytest.approx(1.0)


def test_random_policy_is_seeded_and_full_length():
    s = load_scenario("env1")
    a, b = fly_random(s, 3), fly_random(s, 3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (s.episode.steps + 1, 1, 3)
    assert run_utility(s, a) == run_utility(s, b)


def test_informed_br_beats_uniform_br_at_ten_samples_in_env1(env1):
    s, baselines = env1
    informed = score_policy(
        s.with_overrides(num_samples=10, prior="informed:sigma=0.5"), SEEDS, baselines=baselines
    )
    uniform = score_policy(
        s.with_overrides(num_samples=10, prior="uniform"), SEEDS, baselines=baselines
    )
    assert informed.score > uniform.score + 0.1, (informed.score, uniform.score)
    assert informed.ci_low > uniform.ci_high  # not an overlap of the 95% intervals
    assert informed.score > 0.8  # paper: 84% at D = 10


def test_the_residual_mean_beats_algorithm_1_taken_literally(env1):
    # docs/informed-prior.md: averaging the policy's actions into the mean counts it twice.
    s, (J_rand, J_exp) = env1
    seeds = SEEDS[:5]
    base = s.with_overrides(num_samples=10, prior="informed:sigma=0.5")
    bl = (J_rand[:5], J_exp[:5])
    residual = score_policy(base, seeds, baselines=bl, mean_update="residual")
    literal = score_policy(base, seeds, baselines=bl, mean_update="literal")
    assert residual.score > literal.score + 0.2, (residual.score, literal.score)
