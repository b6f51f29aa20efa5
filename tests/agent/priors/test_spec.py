import numpy as np
import pytest

from agent.priors import GaussianPrior, PriorSpecError, UniformPrior, load_prior, parse_prior_spec


@pytest.mark.parametrize(
    ("text", "cls", "prior_id"),
    [
        ("uniform", UniformPrior, "uniform:half_width=1,eps=0"),
        ("uniform:half_width=0.5", UniformPrior, "uniform:half_width=0.5,eps=0"),
        ("gaussian:sigma=0.5", GaussianPrior, "gaussian:sigma=0.5,eps=0"),
        (" gaussian : sigma = 0.25 , eps = 0.1 ", GaussianPrior, "gaussian:sigma=0.25,eps=0.1"),
        ({"kind": "gaussian", "sigma": 0.5}, GaussianPrior, "gaussian:sigma=0.5,eps=0"),
    ],
)
def test_specs_parse_and_round_trip(text, cls, prior_id):
    prior = load_prior(text)
    assert isinstance(prior, cls)
    assert prior.prior_id == prior_id == str(parse_prior_spec(text))
    assert str(parse_prior_spec(prior.prior_id)) == prior_id


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "expected KIND"),
        ("uniform:", "expected KIND"),
        ("levy", "unknown kind 'levy'"),
        ("gaussian:sigma", "expected NAME=VALUE, got 'sigma'"),
        ("gaussian:sigma=abc", "sigma must be a number, got 'abc'"),
        ("gaussian:sigma=-1", "sigma must be > 0"),
        ("gaussian:sigma=nan", "sigma must be finite"),
        ("gaussian:sigma=1,sigma=2", "'sigma' given twice"),
        ("uniform:sigma=1", "unknown parameter 'sigma' for uniform"),
        ("uniform:eps=-0.1", "eps must be >= 0"),
        ({"sigma": 1}, "needs a string 'kind'"),
        ({"kind": "gaussian", "sigma": True}, "sigma must be a number"),
        (3, "must be a string or a table"),
    ],
)
def test_bad_specs_get_clear_errors(text, message):
    with pytest.raises(PriorSpecError, match=message.replace("(", r"\(")):
        parse_prior_spec(text)


def test_uniform_perturbations_are_uniform_within_the_half_width():
    dA = UniformPrior(half_width_mps=0.8).perturbations(np.random.default_rng(0), 1001, 20)
    assert dA.shape == (20, 3, 1001) and dA.flags.c_contiguous
    assert dA.min() >= -0.8 and dA.max() < 0.8
    assert abs(dA.mean()) < 0.01
    assert dA.std() == pytest.approx(0.8 / np.sqrt(3), rel=0.02)
    # Odd sizes use every draw too.
    odd = UniformPrior().perturbations(np.random.default_rng(0), 7, 1)
    assert odd.shape == (1, 3, 7) and len(np.unique(odd)) == 21


def test_exploration_noise_adds_spread_to_any_prior():
    base = UniformPrior(half_width_mps=0.5).perturbations(np.random.default_rng(0), 4000, 10)
    noisy = UniformPrior(half_width_mps=0.5, eps_mps=0.3).perturbations(
        np.random.default_rng(0), 4000, 10
    )
    assert noisy.var() == pytest.approx(base.var() + 0.09, rel=0.05)
