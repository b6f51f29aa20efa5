"""Where the drones really are, for the world's ``mocap`` mode.

A `PoseSource` gives the newest pose of each rigid body (named like its drone) with the
monotonic time it arrived. `MotionCaptureSource` reads any system the `motioncapture` library
supports (Vicon, OptiTrack, Qualisys, VRPN, ..., and its ``mock`` backend) on its own thread;
``--mocap-type sitl`` reads the true poses that `sim-crazyflie` streams for its simulated
vehicles (``--mocap-host HOST:PORT``, default ``127.0.0.1:19900``), the way a motion-capture
system would.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Protocol

import numpy as np

from sim_crazyflie.mocap import DEFAULT_PORT, SitlMocapClient
from sim_world.mocap_config import MocapConfigError, load_mocap_config


class MocapError(RuntimeError):
    """Raised when a motion-capture source cannot be opened; names the backend and host."""


class PoseSource(Protocol):
    """The newest pose of each body, thread-safe."""

    def snapshot(self) -> dict[str, tuple[np.ndarray, float]]:
        """``{body: (position (3,) [m], monotonic arrival time [s])}``."""
        ...

    def close(self) -> None:
        """Stop reading and release the connection."""
        ...


class MotionCaptureSource:
    """Reads rigid bodies through the `motioncapture` library on its own thread."""

    def __init__(self, kind: str, host: str, args: dict[str, str] | None = None) -> None:
        import motioncapture  # the deploy extra

        if args is None:
            args = {"rigid_bodies": host} if kind == "mock" else {"hostname": host}
        try:
            self._mc = motioncapture.connect(kind, args)
        except Exception as e:  # the library raises RuntimeError and others
            raise MocapError(f"--mocap-type {kind}: cannot connect to {host!r} ({e})") from None
        self.poses: dict[str, tuple[np.ndarray, float]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop reading and release the library's connection (before the process exits: its
        C++ side aborts if torn down under a waiting thread)."""
        self._stop.set()
        self._thread.join(timeout=5)
        del self._mc

    def _run(self) -> None:
        while not self._stop.is_set():
            self._mc.waitForNextFrame()
            now = time.monotonic()
            bodies = {
                name: np.array(b.position, dtype=np.float64)
                for name, b in self._mc.rigidBodies.items()
            }
            with self._lock:
                for name, p in bodies.items():
                    if np.isfinite(p).all():
                        self.poses[name] = (p, now)

    def snapshot(self) -> dict[str, tuple[np.ndarray, float]]:
        with self._lock:
            return dict(self.poses)


def open_pose_source(kind: str, host: str, config: Path | None = None) -> PoseSource:
    """The pose source of ``--mocap-type kind --mocap-host host``, or of a Crazyswarm2
    ``motion_capture.yaml`` (``--mocap-config``: its ``type`` and ``hostname``).

    Raises:
        MocapError: the source cannot be opened.
    """
    if config is not None:
        try:
            cfg = load_mocap_config(config)
        except MocapConfigError as e:
            raise MocapError(f"--mocap-config: {e}") from None
        return MotionCaptureSource(cfg.backend, cfg.hostname, cfg.connect_args())
    if kind == "sitl":
        name, _, port = (host or "127.0.0.1").partition(":")
        try:
            return SitlMocapClient(name or "127.0.0.1", int(port or DEFAULT_PORT))
        except (ValueError, OSError) as e:
            raise MocapError(f"--mocap-type sitl: cannot use {host!r} ({e})") from None
    return MotionCaptureSource(kind, host)
