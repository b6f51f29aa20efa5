"""What an agent's status says of its recent past: how often it plans, how fresh its peers'
plans arrive and how many it hears, each over a sliding window (`StatusWindows`)."""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from agent.inbox import Inbox

LATENCY_WINDOW_S = 5.0  # the status's peer-plan latency covers the plans of the last 5 s
RATE_WINDOW_S = 2.0  # the status's planning rate counts the updates of the last 2 s


@dataclass(frozen=True)
class Recent:
    """The windows' measures at one status.

    Attributes:
        plan_rate_hz: updates a second over the last `RATE_WINDOW_S`.
        peer_latency_p50_ms, peer_latency_p99_ms: of the peer plans of the last
            `LATENCY_WINDOW_S`, from their publisher's stamp to their arrival (None: none came).
        peer_plans_received: peer plans heard so far. peer_plans_per_s: over about the last
            `LATENCY_WINDOW_S`.
    """

    plan_rate_hz: float
    peer_latency_p50_ms: float | None
    peer_latency_p99_ms: float | None
    peer_plans_received: int
    peer_plans_per_s: float


class StatusWindows:
    """The sliding windows of one agent's status, over its updates and its `Inbox`."""

    def __init__(self, inbox: Inbox) -> None:
        self.inbox = inbox
        # When the updates ended, published or not [s, monotonic], appended by the planner;
        # the status's rate counts the last RATE_WINDOW_S of them.
        self.updates: deque[float] = deque(maxlen=1000)
        self._lock = threading.Lock()  # commands publish a status too, from their own thread
        self._heard: deque[tuple[float, int]] = deque()  # (time, plans received) a status

    def recent(self) -> Recent:
        """The measures now; the windows drop what has grown older than they cover."""
        with self._lock:
            now = time.monotonic()
            updates, window = self.updates, self.inbox.latency_ms  # both in time order
            while updates and now - updates[0] > RATE_WINDOW_S:
                updates.popleft()
            while window and now - window[0][0] > LATENCY_WINDOW_S:
                window.popleft()
            recent, recent_lat = list(updates), [ms for _, ms in list(window)]
            heard = self._heard  # (time, plans received so far) at each status
            heard.append((now, self.inbox.received))
            while len(heard) > 2 and now - heard[1][0] >= LATENCY_WINDOW_S:
                heard.popleft()
            (t0, n0), (t1, n1) = heard[0], heard[-1]
        rate = (
            (len(recent) - 1) / (recent[-1] - recent[0])
            if len(recent) > 1 and recent[-1] > recent[0]
            else 0.0
        )
        lat = np.percentile(np.array(recent_lat), [50, 99]) if recent_lat else None
        return Recent(
            plan_rate_hz=rate,
            peer_latency_p50_ms=None if lat is None else float(lat[0]),
            peer_latency_p99_ms=None if lat is None else float(lat[1]),
            peer_plans_received=n1,
            peer_plans_per_s=(n1 - n0) / (t1 - t0) if t1 > t0 else 0.0,
        )
