"""Goal-conditioned navigation for one drone, with the planner's own dynamics (Gymnasium API).

The world is the obstacle-free ``train`` scenario: its bounds, ``dt`` and speed limits. Each
episode draws a start and a goal uniformly inside the bounds (at least ``min_start_goal_m``
apart, ``margin_m`` from the walls).

Observation: (9,) float32, the layout of `agent.priors.layout` divided by ``obs_scale_m`` (so
that its entries are of order one for the network). Action: (3,) float32 in [-1, 1]; times
``speed_max_mps`` it is the velocity command, whose norm the dynamics then clip.

Reward per step: ``progress_weight`` times the decrease of the distance to the goal, minus
``step_cost``; ``goal_bonus`` on reaching the goal (within ``goal_tolerance_m``), which ends the
episode. Leaving the bounds is prevented by clamping the position to them (there are no
obstacles to learn about: the planner handles those).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from agent.planner.dynamics import Limits, clip_speed
from agent.priors.layout import observation
from scenario.files import load_scenario


@dataclass(frozen=True)
class EnvConfig:
    """Parameters of the training environment; the defaults come from the ``train`` scenario.

    Attributes:
        bounds: (6,) flyable volume [m]. limits: dt and speed limits.
        obs_scale_m: observations are divided by this [m].
        goal_tolerance_m: reaching radius [m]. max_steps: truncation.
        margin_m: starts and goals keep this far from the walls [m].
        min_start_goal_m: smallest start-goal distance [m].
        progress_weight, step_cost, goal_bonus: reward terms.
    """

    bounds: tuple[float, ...] = (0.0, 0.0, 0.0, 10.0, 10.0, 4.0)
    limits: Limits = field(default_factory=Limits)
    obs_scale_m: float = 5.0
    goal_tolerance_m: float = 0.3
    max_steps: int = 150
    margin_m: float = 0.5
    min_start_goal_m: float = 1.0
    progress_weight: float = 1.0
    step_cost: float = 0.01
    goal_bonus: float = 1.0

    @classmethod
    def from_train_scenario(cls) -> EnvConfig:
        s = load_scenario("train")
        return cls(
            bounds=tuple(float(b) for b in s.obstacles.bounds),
            limits=s.limits,
            goal_tolerance_m=s.episode.goal_tolerance_m,
        )


class GoalReachEnv(gym.Env):
    """One drone, one goal, no obstacles. Keyword-only API, as Gymnasium's."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, *, config: EnvConfig | None = None) -> None:
        self.config = config or EnvConfig.from_train_scenario()
        c = self.config
        self._lo = np.array(c.bounds[:3])
        self._hi = np.array(c.bounds[3:])
        span = self._hi - self._lo
        low = np.concatenate([self._lo, self._lo, -span]) / c.obs_scale_m
        high = np.concatenate([self._hi, self._hi, span]) / c.obs_scale_m
        self.observation_space = gym.spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._p = np.zeros(3)
        self._g = np.zeros(3)
        self._t = 0

    def _obs(self) -> np.ndarray:
        return observation(self._p[None], self._g)[0] / np.float32(self.config.obs_scale_m)

    def _sample_point(self) -> np.ndarray:
        m = self.config.margin_m
        return self.np_random.uniform(self._lo + m, self._hi - m)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._p = self._sample_point()
        self._g = self._sample_point()
        while np.linalg.norm(self._g - self._p) < self.config.min_start_goal_m:
            self._g = self._sample_point()
        self._t = 0
        return self._obs(), {"goal": self._g.copy(), "position": self._p.copy()}

    def step(self, action: np.ndarray):
        c = self.config
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * c.limits.speed_max_mps
        d_before = np.linalg.norm(self._g - self._p)
        self._p = np.clip(self._p + c.limits.dt_s * clip_speed(a, c.limits), self._lo, self._hi)
        d_after = np.linalg.norm(self._g - self._p)
        self._t += 1
        reached = bool(d_after <= c.goal_tolerance_m)
        reward = (
            c.progress_weight * (d_before - d_after)
            - c.step_cost
            + (c.goal_bonus if reached else 0.0)
        )
        truncated = self._t >= c.max_steps and not reached
        info = {"goal": self._g.copy(), "position": self._p.copy(), "reached": reached}
        return self._obs(), float(reward), reached, truncated, info
