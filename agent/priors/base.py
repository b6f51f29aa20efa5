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

import numpy as np

from agent.priors import sampling


class Prior(ABC):
    """A default policy q for the importance sampler.

    Subclasses set ``closed_loop`` to True when `act` depends on the state; the core then rolls
    out step by step and calls `act` for every step of every sample.
    """

    closed_loop: bool = False

    def __init__(self, *, eps_mps: float = 0.0) -> None:
        if not eps_mps >= 0:
            raise ValueError(f"{type(self).__name__}: eps must be >= 0, got {eps_mps}")
        self.eps_mps = float(eps_mps)

    @property
    @abstractmethod
    def prior_id(self) -> str:
        """Canonical spec string that identifies this prior (it parses back to the same)."""

    @abstractmethod
    def _base_perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        """(H, 3, D) float64 C-contiguous perturbations before exploration noise (a new array)."""

    def perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        """Draw the perturbations dA for D samples over H steps.

        Returns:
            (H, 3, D) float64, C-contiguous [m/s]: the prior's own draw plus epsilon.
        """
        dA = self._base_perturbations(rng, D, H)
        if self.eps_mps > 0:
            dA += sampling.normal(rng, self.eps_mps, (H, 3, D))
        return dA

    def act(self, states: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Closed-loop action pi(s, g) for a batch of states.

        Args:
            states: (N, 3) positions [m]. goal: (3,) [m].

        Returns:
            (N, 3) velocity commands [m/s]; zeros for open-loop priors.
        """
        return np.zeros((np.shape(states)[0], 3))

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.prior_id}>"


def _fmt(x: float) -> str:
    return f"{x:g}"


class UniformPrior(Prior):
    """Uniform-BR's prior: each component of dA uniform in [-half_width, half_width] m/s."""

    def __init__(self, *, half_width_mps: float = 1.0, eps_mps: float = 0.0) -> None:
        super().__init__(eps_mps=eps_mps)
        if not half_width_mps > 0:
            raise ValueError(f"UniformPrior: half_width must be > 0, got {half_width_mps}")
        self.half_width_mps = float(half_width_mps)

    @property
    def prior_id(self) -> str:
        return f"uniform:half_width={_fmt(self.half_width_mps)},eps={_fmt(self.eps_mps)}"

    def _base_perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        return sampling.uniform(rng, self.half_width_mps, (H, 3, D))


class GaussianPrior(Prior):
    """Isotropic Gaussian prior: each component of dA ~ N(0, sigma^2) [m/s]."""

    def __init__(self, *, sigma_mps: float = 0.5, eps_mps: float = 0.0) -> None:
        super().__init__(eps_mps=eps_mps)
        if not sigma_mps > 0:
            raise ValueError(f"GaussianPrior: sigma must be > 0, got {sigma_mps}")
        self.sigma_mps = float(sigma_mps)

    @property
    def prior_id(self) -> str:
        return f"gaussian:sigma={_fmt(self.sigma_mps)},eps={_fmt(self.eps_mps)}"

    def _base_perturbations(self, rng: np.random.Generator, D: int, H: int) -> np.ndarray:
        return sampling.normal(rng, self.sigma_mps, (H, 3, D))
