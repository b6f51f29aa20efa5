"""Single-integrator dynamics of paper §V-A: ``p[k+1] = p[k] + dt * a[k]``.

The action ``a`` is a velocity command [m/s] whose norm (the speed) is clipped to
``[a_min, a_max]`` (paper: 0 and 1 m/s) before it is integrated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Limits:
    """Time step and speed limits of the single integrator.

    Attributes:
        dt_s: time step [s].
        speed_min_mps: a_min, the smallest speed a non-zero command is raised to [m/s].
        speed_max_mps: a_max, the largest speed [m/s].
    """

    dt_s: float = 0.2
    speed_min_mps: float = 0.0
    speed_max_mps: float = 1.0

    def __post_init__(self) -> None:
        if not self.dt_s > 0:
            raise ValueError(f"Limits: dt_s must be > 0, got {self.dt_s}")
        if not 0 <= self.speed_min_mps <= self.speed_max_mps:
            raise ValueError(
                "Limits: need 0 <= speed_min_mps <= speed_max_mps, got "
                f"{self.speed_min_mps} and {self.speed_max_mps}"
            )
        if not self.speed_max_mps > 0:
            raise ValueError(f"Limits: speed_max_mps must be > 0, got {self.speed_max_mps}")


def clip_speed(actions: np.ndarray, limits: Limits) -> np.ndarray:
    """Clip the norm of each velocity command to ``[a_min, a_max]``.

    A zero command stays zero (it has no direction to raise it along).

    Args:
        actions: (..., 3) velocity commands [m/s].

    Returns:
        (..., 3) feasible commands, a new array.
    """
    a = np.asarray(actions, dtype=np.float64)
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(
            n > limits.speed_max_mps,
            limits.speed_max_mps / n,
            np.where((n < limits.speed_min_mps) & (n > 0), limits.speed_min_mps / n, 1.0),
        )
    return a * scale


def rollout(x0: np.ndarray, actions: np.ndarray, limits: Limits) -> np.ndarray:
    """Integrate open-loop commands from ``x0``.

    Args:
        x0: (3,) start position [m].
        actions: (..., H, 3) commands [m/s]; they are speed-clipped first.

    Returns:
        (..., H, 3) positions after each step, ``p[1] .. p[H]`` [m].
    """
    a = clip_speed(actions, limits)
    return np.asarray(x0, dtype=np.float64) + limits.dt_s * np.cumsum(a, axis=-2)
