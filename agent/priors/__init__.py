"""Default policies q (paper Eq. 5) and the spec grammar that names them."""

from agent.priors.base import GaussianPrior, Prior, UniformPrior
from agent.priors.spec import PriorSpec, PriorSpecError, load_prior, parse_prior_spec

__all__ = [
    "GaussianPrior",
    "Prior",
    "PriorSpec",
    "PriorSpecError",
    "UniformPrior",
    "load_prior",
    "parse_prior_spec",
]
