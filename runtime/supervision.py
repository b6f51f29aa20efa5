"""Supervision: a launched process dies with its launcher, and every process notices when it has
lost the bus.

- **Launched processes** (`coordinator launch` sets ``IBR_LAUNCHER_PID`` in their environment)
  get SIGTERM when the launcher dies, by ``PR_SET_PDEATHSIG`` on Linux, and, on any system,
  by a watch of the parent's pid once a second. SIGTERM is a clean stop: an agent stops, the
  world ends its episode, `deploy fly` lands its drones.
- **Losing the bus**: a client with no router for longer than `BUS_GRACE_S` (5 s) stops when
  launched (its launcher, which hosts the router, is gone or broken); started by hand it keeps
  trying, says so on stderr once a second, shows it in its state, and resumes when the router
  returns (Zenoh reconnects by itself).
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

LAUNCHER_ENV = "IBR_LAUNCHER_PID"
BUS_GRACE_S = 5.0
_PR_SET_PDEATHSIG = 1


def launched_env(env: dict[str, str]) -> dict[str, str]:
    """``env`` for a child of this process that must die with it."""
    return {**env, LAUNCHER_ENV: str(os.getpid())}


def die_with_parent() -> None:
    """``preexec_fn`` for a launched child: SIGTERM when the launcher dies (Linux; elsewhere the
    parent-pid watch of `Supervisor` does it)."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def child_preexec(nice: int = 0) -> Callable[[], None]:
    """``preexec_fn`` for a launched child: `die_with_parent`, and ``nice`` (0..19) added to its
    CPU niceness, a lower priority (a process may lower its own, never raise it)."""

    def preexec() -> None:
        die_with_parent()
        if nice > 0:
            os.nice(nice)

    return preexec


def launcher_pid() -> int | None:
    """The launcher's pid when this process was launched, else None."""
    value = os.environ.get(LAUNCHER_ENV, "")
    return int(value) if value.isdigit() else None


class Supervisor(threading.Thread):
    """Once a second: is the launcher alive (when launched), and is a router connected?

    ``stop`` is set when this process should end (``reason`` says why): the launcher died, or,
    when launched, the bus was lost for longer than ``grace_s``. ``bus_lost_s`` is how long the
    router has been gone (0 while connected), for a process's state.
    """

    def __init__(
        self,
        session,
        stop: threading.Event,
        log: logging.Logger,
        *,
        who: str,
        grace_s: float = BUS_GRACE_S,
        on_change: Callable[[bool], None] | None = None,
    ) -> None:
        super().__init__(name=f"{who}-supervisor", daemon=True)
        self.session, self.stop, self.log, self.who = session, stop, log, who
        self.grace_s = grace_s
        self.launcher = launcher_pid()
        self.on_change = on_change
        self.reason = ""
        self._lost_since: float | None = None
        self._done = threading.Event()

    @property
    def bus_lost_s(self) -> float:
        t = self._lost_since
        return 0.0 if t is None else time.monotonic() - t

    def connected(self) -> bool:
        try:
            return bool(self.session.info.routers_zid())
        except Exception:  # the session is closing
            return False

    def run(self) -> None:
        last_note = 0.0
        while not self._done.wait(1.0) and not self.stop.is_set():
            if self.launcher is not None and os.getppid() != self.launcher:
                self._end(f"the launcher (pid {self.launcher}) is gone")
                return
            now = time.monotonic()
            if self.connected():
                if self._lost_since is not None:
                    self.log.warning("%s: the bus is back after %.0f s", self.who, self.bus_lost_s)
                    self._lost_since = None
                    if self.on_change:
                        self.on_change(True)
                continue
            if self._lost_since is None:
                self._lost_since = now
                if self.on_change:
                    self.on_change(False)
            if self.launcher is not None and self.bus_lost_s > self.grace_s:
                self._end(f"no router for {self.bus_lost_s:.0f} s")
                return
            if now - last_note >= 1.0:
                print(
                    f"{self.who}: no router for {self.bus_lost_s:.0f} s; retrying",
                    file=sys.stderr,
                    flush=True,
                )
                last_note = now

    def _end(self, reason: str) -> None:
        self.reason = reason
        self.log.error("%s: stopping: %s", self.who, reason)
        self.stop.set()

    def close(self) -> None:
        self._done.set()
        self.join(timeout=2.0)
