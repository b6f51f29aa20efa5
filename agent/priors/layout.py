"""The observation and action layout a learned prior is trained and run with.

Observation, (N, 9) float32, world frame, metres::

    [px, py, pz,  gx, gy, gz,  gx - px, gy - py, gz - pz]

position p, goal g and the offset to the goal. Action, (N, 3) float32: a velocity command in m/s,
each component within ``[-action_scale_mps, action_scale_mps]``; the planner then clips its norm
to the speed limits like any other command.

An exported model takes the observation in metres (any normalisation used in training is folded
into its first layer) and returns the action in m/s.
"""

from __future__ import annotations

import numpy as np

OBS_LAYOUT = "px,py,pz,gx,gy,gz,gx-px,gy-py,gz-pz"
OBS_DIM = 9
ACT_DIM = 3


def observation(states: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Build observations for a batch of positions sharing one goal.

    Args:
        states: (N, 3) positions [m]. goal: (3,) goal [m].

    Returns:
        (N, 9) float32, C-contiguous.
    """
    s = np.asarray(states, dtype=np.float32).reshape(-1, 3)
    g = np.broadcast_to(np.asarray(goal, dtype=np.float32).reshape(1, 3), s.shape)
    return np.ascontiguousarray(np.concatenate([s, g, g - s], axis=1))
