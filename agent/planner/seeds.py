"""Seeds derived from (run seed, agent id, tick), so any process can recreate any agent's draws."""

from __future__ import annotations

import zlib

import numpy as np


def agent_rng(seed: int, agent_id: str, tick: int) -> np.random.Generator:
    """The Generator agent ``agent_id`` uses for its planning at ``tick`` of run ``seed``.

    The agent id enters through CRC-32 of its UTF-8 bytes, which is stable across processes
    and Python versions (unlike ``hash``).
    """
    if seed < 0 or tick < 0:
        raise ValueError(f"agent_rng: seed and tick must be >= 0, got {seed} and {tick}")
    return np.random.default_rng([seed, zlib.crc32(agent_id.encode()), tick])
