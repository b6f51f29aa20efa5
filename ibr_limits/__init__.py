"""Every size cap and value range the project checks, written once.

The wire format (`bus_schemas.messages`), the scenario files (`scenario`), the prior loader
(`agent.priors.informed`) and every command line take their limits from here, so that what a
file may hold, what a CLI accepts and what the bus carries cannot drift apart. The ``check_*``
functions raise `LimitError` naming the parameter and what arrived.
"""

from __future__ import annotations

import math

MAX_MESSAGE_BYTES = 24 * 1024 * 1024  # one bus message; a set-prior carries a whole model
MAX_MODEL_BYTES = 16 * 1024 * 1024  # an ONNX prior, loaded from disk or sent by set-prior
MAX_TEXT = 1024  # ids, prior specs, reasons
MAX_AGENTS = 64
MAX_OBSTACLES = 4096  # spheres, and boxes, each
MAX_HORIZON = 1000  # H
MAX_SAMPLES = 1_000_000  # D
MAX_STEPS = 100_000  # T
MAX_ROUNDS = 1000  # N_IBR, and N_UP
MAX_SEED = 2**63 - 1
# A Crazyflie 2.x's motion limits, when a fleet file gives none (`fleetfile.DroneConfig` says why).
DEFAULT_MAX_SPEED_MPS = 3.0
DEFAULT_MAX_ACCEL_MPS2 = 20.0


class LimitError(ValueError):
    """Raised when a value is outside the range the project accepts; names the parameter."""


def check_beta(value: object, name: str = "beta") -> float:
    """``value`` as a rationality level: a finite number >= 0."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise LimitError(f"{name} must be a finite number >= 0, got {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise LimitError(f"{name} must be a finite number >= 0, got {value}")
    return float(value)


def check_int(value: object, name: str, lo: int, hi: int) -> int:
    """``value`` as an integer in ``lo..hi``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise LimitError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
    if not lo <= value <= hi:
        raise LimitError(f"{name} must be in {lo}..{hi}, got {value}")
    return value


def check_samples(value: object, name: str = "samples") -> int:
    """``value`` as D, the samples per update."""
    return check_int(value, name, 1, MAX_SAMPLES)


def check_seed(value: object, name: str = "seed") -> int:
    """``value`` as a run seed."""
    return check_int(value, name, 0, MAX_SEED)


def check_steps(value: object, name: str = "steps") -> int:
    """``value`` as T, the most executed steps."""
    return check_int(value, name, 1, MAX_STEPS)


def check_point(value: object, name: str) -> tuple[float, float, float]:
    """``value`` as a finite point (x, y, z) [m]."""
    try:
        x, y, z = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise LimitError(f"{name} must be three numbers, got {value!r}") from None
    if not all(math.isfinite(v) for v in (x, y, z)):
        raise LimitError(f"{name} must be finite, got {(x, y, z)}")
    return x, y, z
