"""Seeded toy problems with known answers, shared by the planner tests."""

import numpy as np

from agent.planner import AgentProblem, Limits, Obstacles, UtilityWeights
from agent.priors.base import Prior

OPEN = Obstacles(bounds=[0, 0, 0, 10, 10, 4])
LIMITS = Limits(dt_s=0.2, speed_min_mps=0.0, speed_max_mps=1.0)
WEIGHTS = UtilityWeights()


def open_problem(x0=(1.0, 1.0, 1.0), goal=(5.0, 1.0, 1.0), peers=None, obstacles=OPEN):
    kw = {} if peers is None else {"peers": np.ascontiguousarray(peers, dtype=float)}
    return AgentProblem(
        x0=np.array(x0, float),
        goal=np.array(goal, float),
        obstacles=obstacles,
        limits=LIMITS,
        weights=WEIGHTS,
        **kw,
    )


class GoalSeekingPrior(Prior):
    """A real closed-loop prior for tests: fly at ``gain`` times the offset to the goal."""

    kind = "goal-seeking"
    closed_loop = True

    def __init__(self, gain: float = 1.0, sigma: float = 0.3):
        super().__init__(eps_mps=0.0)
        self.gain, self.sigma = gain, sigma

    @property
    def prior_id(self) -> str:
        return f"goal-seeking:gain={self.gain:g}"

    @property
    def spread_mps(self) -> float:
        return self.sigma

    def perturbations(self, rng, D, H):
        return rng.normal(0.0, self.sigma, size=(H, 3, D))

    def act(self, states, goal):
        return self.gain * (np.asarray(goal) - np.asarray(states))
