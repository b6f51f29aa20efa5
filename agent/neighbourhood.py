"""Where an agent listens: the plans of the drones that can reach it, by the cells they fly in."""

from __future__ import annotations

import logging
from collections.abc import Callable

import zenoh

from bus_schemas import keys
from runtime.process import guarded

log = logging.getLogger("agent")


class Neighbourhood:
    """The subscriptions to the plans of the drones that can reach this one.

    Plans are published in the coarse cell of their drone's position (`keys.cell_of`, cells as
    wide as `reach_m`); this agent subscribes to its own cell and the eight around it, which hold
    every drone within reach, and moves them as it flies. The router filters the rest: far plans
    never reach the process. The subscriptions' threads (`guarded`) only note each plan and its
    arrival; the planner files them (`Inbox.take_plans`).
    """

    def __init__(
        self, session: zenoh.Session, handle: Callable[[zenoh.Sample], None], size_m: float
    ) -> None:
        """``handle``: what each plan heard goes to (`Inbox.on_plan`); ``size_m``: a cell's
        width [m]."""
        self.session, self.size_m = session, size_m
        self.cells: dict[str, zenoh.Subscriber] = {}
        self.here: str | None = None  # the cell the subscriptions are around
        self.handler = guarded(handle, log, "plans")

    def move_to(self, x: float, y: float) -> None:
        """Subscribe around the cell of (``x``, ``y``) [m], the drone's position, if it moved
        to another."""
        here = keys.cell_of(x, y, self.size_m)
        if here == self.here:  # the same cell: the same subscriptions
            return
        want = set(keys.cells_around(x, y, self.size_m))
        for c in set(self.cells) - want:
            self.cells.pop(c).undeclare()
        for c in want - set(self.cells):
            self.cells[c] = self.session.declare_subscriber(
                keys.plans_in(c), self.handler, allowed_origin=zenoh.Locality.REMOTE
            )
        self.here = here  # only once they all are declared
