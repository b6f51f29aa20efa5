"""The `Prior` protocol (the default policy q of Eq. 5) and the uninformed kinds.

A prior gives, for every sample d and step k of a rollout, the perturbation that Algorithm 1
adds to the current mean (lines 11-12):

    a[k, d] = pi(s[k, d], g) + A_bar[k] + dA[k, d]

``pi`` is the closed-loop policy part (zero for the uninformed priors; the learned policy of
the informed prior) and ``dA`` is drawn up front: the uniform or Gaussian perturbation, plus
the exploration noise epsilon. The planner core asks only for these two things, so a new
prior plugs in without touching it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from agent.priors import sampling

if TYPE_CHECKING:
    from agent.planner.mlp_rollout import MLPPolicy


def check_spread(name: str, value: float, *, zero_ok: bool) -> None:
    """A prior's spread parameter [m/s]: finite and > 0 (or >= 0 with ``zero_ok``).

    Raises:
        ValueError: naming the parameter and what arrived.
    """
    ok = value >= 0 if zero_ok else value > 0
    if not (ok and np.isfinite(value)):
        raise ValueError(f"{name} must be {'>=' if zero_ok else '>'} 0, got {value}")


def check_uniform(half_width: float, eps: float) -> None:
    """The ranges of `UniformPrior`'s parameters."""
    check_spread("half_width", half_width, zero_ok=False)
    check_spread("eps", eps, zero_ok=True)


def check_gaussian(sigma: float, eps: float) -> None:
    """The ranges of `GaussianPrior`'s parameters."""
    check_spread("sigma", sigma, zero_ok=False)
    check_spread("eps", eps, zero_ok=True)


def check_informed(sigma: float) -> None:
    """The range of the informed prior's noise spread (the model is checked when it loads)."""
    check_spread("sigma", sigma, zero_ok=True)


class Prior(ABC):
    """A default policy q for the importance sampler.

    Everything the planner and the agent's status use is declared here:

    - ``kind``: the spec grammar's kind (``uniform``, ``gaussian``, ``informed``).
    - ``closed_loop``: True when `act` depends on the state; the core then rolls out step by step
      and calls `act` (or runs `compiled_policy`) for every step of every sample.
    - `prior_id`, `spread_mps`, `model_sha256`: what the status reports.
    - `perturbations`, `act`, `compiled_policy`, `adapt`: what the planner calls.
    """

    kind: ClassVar[str]
    closed_loop: ClassVar[bool] = False

    def __init__(self, *, eps_mps: float = 0.0) -> None:
        self.eps_mps = float(eps_mps)

    @property
    @abstractmethod
    def prior_id(self) -> str:
        """Canonical spec string that identifies this prior (it parses back to the same)."""

    @property
    @abstractmethod
    def spread_mps(self) -> float:
        """The scale of the prior's own draw [m/s]: the half width of a uniform prior, the
        standard deviation of a Gaussian one, the exploration noise of the informed prior."""

    @property
    def model_sha256(self) -> str | None:
        """SHA-256 (hex) of the policy model file, for priors that run one; else None."""
        return None

    @abstractmethod
    def perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        """Draw the perturbations dA for D samples over H steps.

        Returns:
            (H, 3, D) float64, C-contiguous, a new array [m/s]: the prior's own draw plus
            epsilon.
        """

    def _plus_eps(self, rng: np.random.Generator, dA: np.ndarray) -> np.ndarray:
        if self.eps_mps > 0:
            dA += sampling.normal(rng, self.eps_mps, dA.shape)
        return dA

    def act(self, states: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Closed-loop action pi(s, g) for a batch of states.

        Args:
            states: (N, 3) positions [m]. goal: (3,) [m].

        Returns:
            (N, 3) velocity commands [m/s]; zeros for open-loop priors.
        """
        return np.zeros((np.shape(states)[0], 3))

    def adapt(self, ess: float, D: int) -> None:
        """After an update: a prior whose spread tunes itself (``sigma=auto``) moves it by the
        update's effective sample size (`agent.planner.exploration.next_sigma`); the others
        keep theirs."""
        return None

    def reset(self) -> None:
        """Forget what `adapt` learned (a warm-up's update must not move the run's start)."""
        return None

    def compiled_policy(self, goal: np.ndarray) -> MLPPolicy | None:
        """The policy as the planner's fused rollout kernel runs it, steering to ``goal``, or
        None: then the planner calls `act` step by step (or, open loop, never)."""
        return None

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.prior_id}>"


def _fmt(x: float) -> str:
    return f"{x:g}"


class UniformPrior(Prior):
    """Uniform-BR's prior: each component of dA uniform in [-half_width, half_width] m/s."""

    kind = "uniform"

    def __init__(self, *, half_width_mps: float = 1.0, eps_mps: float = 0.0) -> None:
        try:
            check_uniform(half_width_mps, eps_mps)
        except ValueError as e:
            raise ValueError(f"UniformPrior: {e}") from None
        super().__init__(eps_mps=eps_mps)
        self.half_width_mps = float(half_width_mps)

    @property
    def prior_id(self) -> str:
        return f"uniform:half_width={_fmt(self.half_width_mps)},eps={_fmt(self.eps_mps)}"

    @property
    def spread_mps(self) -> float:
        return self.half_width_mps

    def perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        return self._plus_eps(rng, sampling.uniform(rng, self.half_width_mps, (H, 3, D)))


class GaussianPrior(Prior):
    """Isotropic Gaussian prior: each component of dA ~ N(0, sigma^2) [m/s]."""

    kind = "gaussian"

    def __init__(self, *, sigma_mps: float = 0.5, eps_mps: float = 0.0) -> None:
        try:
            check_gaussian(sigma_mps, eps_mps)
        except ValueError as e:
            raise ValueError(f"GaussianPrior: {e}") from None
        super().__init__(eps_mps=eps_mps)
        self.sigma_mps = float(sigma_mps)

    @property
    def prior_id(self) -> str:
        return f"gaussian:sigma={_fmt(self.sigma_mps)},eps={_fmt(self.eps_mps)}"

    @property
    def spread_mps(self) -> float:
        return self.sigma_mps

    def perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        return self._plus_eps(rng, sampling.normal(rng, self.sigma_mps, (H, 3, D)))
