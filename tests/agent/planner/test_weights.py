import numpy as np
import pytest

from agent.planner import best_response, importance_weights
from agent.priors import GaussianPrior, UniformPrior
from tests.agent.planner.toys import open_problem


@pytest.mark.parametrize("beta", [0.0, 0.03, 0.1, 1.0, 100.0])
def test_weights_are_a_distribution_with_the_best_sample_heaviest(beta):
    U = np.random.default_rng(1).normal(-500, 80, size=200)
    w, ess = importance_weights(U, beta)
    assert np.all(w >= 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    assert w.argmax() == U.argmax() or beta == 0.0
    assert 1.0 <= ess <= len(U) + 1e-9


def test_weights_stay_finite_for_huge_utilities():
    U = np.array([-1e9, -1e9 + 10, -2e9])
    w, ess = importance_weights(U, 10.0)
    assert np.all(np.isfinite(w)) and w[1] == pytest.approx(1.0)
    assert ess == pytest.approx(1.0)


def test_beta_zero_gives_uniform_weights_and_full_ess():
    w, ess = importance_weights(np.linspace(-900, -100, 50), 0.0)
    assert np.allclose(w, 1 / 50)
    assert ess == pytest.approx(50)


def test_beta_to_zero_returns_the_prior_mean():
    # Uniform weights average the perturbations; their mean, the prior's mean, is zero, so the
    # update leaves A_bar where it was up to Monte-Carlo error ~ half_width / sqrt(3 D).
    A_bar = np.tile([0.5, 0.2, 0.0], (20, 1))
    res = best_response(A_bar, open_problem(), UniformPrior(), 0.0, 20000, np.random.default_rng(0))
    assert res.ess == pytest.approx(20000)
    assert np.abs(res.A_bar - A_bar).max() < 0.03


def test_large_beta_approaches_the_best_sample():
    prior = GaussianPrior(sigma_mps=0.3)
    A_bar = np.zeros((20, 3))
    res = best_response(A_bar, open_problem(), prior, 1e4, 64, np.random.default_rng(3))
    # Re-draw the same perturbations from the same seed to find the best sample.
    dA = prior.perturbations(np.random.default_rng(3), 64, 20)
    best = A_bar + dA[:, :, res.utilities.argmax()]
    assert res.ess == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(res.A_bar, best, atol=1e-9)


def test_ess_falls_as_beta_rises():
    problem = open_problem()
    ess = [
        best_response(
            np.zeros((20, 3)), problem, UniformPrior(), b, 200, np.random.default_rng(0)
        ).ess
        for b in (0.0, 0.03, 0.1, 1.0)
    ]
    assert ess == sorted(ess, reverse=True)
    assert ess[0] == pytest.approx(200) and ess[-1] < 5
