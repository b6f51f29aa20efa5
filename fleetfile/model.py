"""What a fleet file says: its drones, each with its layered firmware parameters."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ibr_limits import DEFAULT_MAX_ACCEL_MPS2, DEFAULT_MAX_SPEED_MPS


class FleetError(ValueError):
    """Raised when a fleet file cannot be read or fails validation."""


@dataclass(frozen=True)
class DroneConfig:
    """One drone: id (= its agent's id), cflib URI, initial position [m], type, enabled flag,
    battery thresholds [V] from its type, its layered firmware parameters ``group.name``, and the
    motion-capture plausibility limits of its type.

    ``max_speed_mps`` and ``max_accel_mps2`` bound how fast a tracked pose may move and change
    its velocity before the pose is taken for a tracking error (a swapped or mislabelled rigid
    body) rather than flight. They come from a type's ``dynamics`` in our TOML, or from the
    Crazyswarm2 dynamics configuration its type names (`sim_world.mocap_config.apply_dynamics`);
    absent, the Crazyflie 2.x defaults:

    - ``max_speed_mps = 3.0``: the firmware's default PID position controller caps the velocity
      at 1 m/s per axis (``posCtlPid.xVelMax``/``yVelMax``/``zVelMax``, +10 %), and Crazyswarm2's
      stock dynamics allow 2, 2, 3 m/s (x, y, z); 3 m/s accepts any real flight of a lab's
      trajectories, while a rigid body jumping by 0.3 m within one 100 Hz frame moves at 30 m/s.
    - ``max_accel_mps2 = 20.0`` (about 2 g): a Crazyflie 2.x's thrust-to-weight of about 2 gives
      about 10 m/s^2 upwards, free fall 9.8 m/s^2 down, and less than 4 m/s^2 sideways under the
      PID controller's 20 degree tilt limit; the same 0.3 m jump in 10 ms means some 6000 m/s^2.
      Estimate the acceleration over a few frames: a second difference of 100 Hz positions turns
      1 mm of noise into 10 m/s^2.
    """

    id: str
    uri: str
    initial_position: tuple[float, float, float]
    type: str
    enabled: bool
    battery_warning_v: float
    battery_critical_v: float
    params: dict[str, Any] = field(default_factory=dict)
    max_speed_mps: float = DEFAULT_MAX_SPEED_MPS
    max_accel_mps2: float = DEFAULT_MAX_ACCEL_MPS2


@dataclass(frozen=True)
class FleetFile:
    """A validated fleet file. ``safety``: its ``safety`` section as it stands (the flight layer,
    `deploy.fleet`, turns it into thresholds). ``ignored``: the dotted paths of the keys of a
    Crazyswarm2 file that Crazyswarm2 defines and we do not use, in the order fileversion,
    relative, robots, robot_types, all, each section in the file's order (empty for our TOML)."""

    source: str
    drones: tuple[DroneConfig, ...]
    safety: Any = None
    ignored: tuple[str, ...] = ()

    @property
    def enabled(self) -> list[DroneConfig]:
        return [d for d in self.drones if d.enabled]
