"""Payloads for the bus tests: a valid plan, and garbage, each one a different way of being
wrong."""

import msgspec
import numpy as np

from bus_schemas.messages import Array, Plan, encode


def valid_plan(**kw):
    """A well-formed plan (H = 20) with ``kw`` changed."""
    base = dict(
        agent_id="cf1",
        seq=0,
        tick=0,
        dt_s=0.2,
        actions=Array.of(np.zeros((20, 3))),
        positions=Array.of(np.zeros((20, 3))),
        beta=0.1,
        prior_id="uniform",
        ibr_round=1,
    )
    base.update(kw)
    return Plan(**base)


def garbage_payloads() -> list[bytes]:
    good = encode(valid_plan())
    d = msgspec.msgpack.decode(good)
    return [
        b"",
        b"\xc1garbage",
        good[:-9],  # truncated
        msgspec.msgpack.encode({**d, "seq": "x"}),  # wrong type
        msgspec.msgpack.encode({**d, "v": 7}),  # unknown version
        encode(valid_plan(actions=Array.of(np.zeros((5, 3))))),  # wrong shape
        encode(valid_plan(positions=Array.of(np.full((20, 3), np.nan)))),  # NaN
        msgspec.msgpack.encode([1, 2, 3]),
        bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8)),
    ]
