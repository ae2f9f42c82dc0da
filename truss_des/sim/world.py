"""The shared environment of one iteration: the JEM's beam stock, the truss, and the narrow bays.

Space is a corridor of cells: cell 0 is the JEM, bay k sits at cell ``jem_distance + k *
bay_spacing``, the cells in between are open space. Each bay is a ``simpy.Resource`` whose capacity
is the number of HOSVs that fit in it at once, workers and passers alike (Fig. 7c): an HOSV going
to bay k must get a slot in every bay on the way, and a bay full of waiting HOSVs stops the ones
behind. Every wait is bounded by the deadlock period; the first one that expires ends the iteration
as a deadlock (section 3.2.2: "HOSVs stay at the beam construction or beam connecting locations
more than a certain period of time").

The world also carries out the HOSVs' minimum routine (section 3.2, setting iii): a connector at a
vertex whose beams are all in place connects it, which fixes those beams and frees their holders.
It holds no learning code: rules and strengths live in :mod:`truss_des.sim.agent`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import simpy

from truss_des.config import Config
from truss_des.sim.records import Outcome
from truss_des.sim.truss import Truss

if TYPE_CHECKING:
    from truss_des.sim.hosv import Hosv


class World:
    """Truss progress, claims on locations, bays as resources, and the iteration's end event."""

    __slots__ = ("env", "truss", "stock", "beam_claim", "beam_placed", "beam_fixed", "vertex_claim",
                 "vertex_connected", "connected_count", "bay_cells", "cell_bay", "bays", "bay_users", "hosvs",
                 "end", "outcome", "deadlock_by", "checked_at")

    def __init__(self, env: simpy.Environment, config: Config, truss: Truss) -> None:
        self.env = env
        self.truss = truss
        space = config.space
        beams, vertices = len(truss.beams), truss.vertex_count
        self.stock = beams  # beams remaining at the JEM
        self.beam_claim: list[Hosv | None] = [None] * beams  # who brings or holds each beam
        self.beam_placed = [False] * beams  # beam is at its construction location
        self.beam_fixed = [False] * beams  # connected at one end at least: its holder may let go
        self.vertex_claim: list[Hosv | None] = [None] * vertices
        self.vertex_connected = [False] * vertices
        self.connected_count = 0
        self.bay_cells = [space.jem_distance + k * space.bay_spacing for k in range(truss.bay_count)]
        self.cell_bay = [-1] * (self.bay_cells[-1] + 1)
        for bay, cell in enumerate(self.bay_cells):
            self.cell_bay[cell] = bay
        self.bays = [simpy.Resource(env, capacity=space.bay_capacity) for _ in self.bay_cells]
        self.bay_users: list[set[int]] = [set() for _ in self.bay_cells]
        self.hosvs: list[Hosv] = []
        self.end = env.event()  # succeeds, with the outcome, when the iteration ends (finish)
        self.outcome: Outcome | None = None  # end's value once it has succeeded: a flag the hot loop reads
        self.deadlock_by: Hosv | None = None
        self.checked_at: float = -1  # the instant of the last deadlock check (one per instant)

    # --- claims: left-to-right build order (section 3.2.1) -------------------------------------

    def free_beam(self) -> int | None:
        """The leftmost construction location nobody brings a beam to yet."""
        for beam, claim in enumerate(self.beam_claim):
            if claim is None and not self.beam_placed[beam]:
                return beam
        return None

    def free_vertex(self) -> int | None:
        """The leftmost unconnected connecting location no other HOSV is heading to."""
        for vertex, claim in enumerate(self.vertex_claim):
            if claim is None and not self.vertex_connected[vertex]:
                return vertex
        return None

    def beam_cell(self, beam: int) -> int:
        return self.bay_cells[self.truss.bay_of_beam(beam)]

    def vertex_cell(self, vertex: int) -> int:
        return self.bay_cells[self.truss.bay_of_vertex(vertex)]

    # --- the routine: placing and connecting ---------------------------------------------------

    def place(self, hosv: Hosv, beam: int) -> None:
        self.beam_placed[beam] = True
        left, right = self.truss.beams[beam].left, self.truss.beams[beam].right
        self.try_connect(left)
        self.try_connect(right)

    def unplace(self, beam: int) -> None:
        self.beam_placed[beam] = False
        self.beam_claim[beam] = None

    def missing_beams(self, vertex: int) -> list[int]:
        return [beam for beam in self.truss.incident[vertex] if not self.beam_placed[beam]]

    def try_connect(self, vertex: int) -> None:
        """Connect ``vertex`` if its connector is there and every incident beam is in place."""
        if self.vertex_connected[vertex]:
            return
        connector = self.vertex_claim[vertex]
        if connector is None or not connector.at_target or connector.halted:  # a stopped HOSV connects nothing
            return
        if any(not self.beam_placed[beam] for beam in self.truss.incident[vertex]):
            return
        self.vertex_connected[vertex] = True
        self.connected_count += 1
        connector.routine_done()
        for beam in self.truss.incident[vertex]:
            if not self.beam_fixed[beam]:
                self.beam_fixed[beam] = True
                holder = self.beam_claim[beam]
                if holder is not None and holder.carrying and holder.target == beam:
                    holder.routine_done()  # the beam is part of the truss now: let go
        if self.connected_count == len(self.vertex_connected):
            self.finish(Outcome.COMPLETE)

    # --- moving through the bays ---------------------------------------------------------------

    def move(self, hosv: Hosv, old_bay: int, old_request, new_bay: int) -> None:
        """``hosv`` moves from ``old_bay`` to ``new_bay`` (-1: open space), holding a granted request
        for the new bay's slot already: it gives back the old slot, which may let a waiting HOSV in."""
        if old_bay >= 0:
            self.bay_users[old_bay].discard(hosv.id)
            self.bays[old_bay].release(old_request)
        if new_bay >= 0:
            self.bay_users[new_bay].add(hosv.id)

    # --- ending the iteration ------------------------------------------------------------------

    def deadlocked_now(self) -> bool:
        """Check every HOSV's wait against the deadlock period, once per instant, before any decision.

        Called at the start of every decision; only the first call of an instant looks. Checking all
        waits after all of the instant's arrivals means a wait resolved at the very instant it would
        have expired is not a deadlock, whatever order the HOSVs' events happen to run in. The first
        expired wait in HOSV order is the one recorded as having detected it.
        """
        now = self.env.now
        if now == self.checked_at:
            return self.outcome is not None
        self.checked_at = now
        for hosv in self.hosvs:
            since = hosv.wait_since
            if since is not None and now - since >= hosv.period:
                self.declare_deadlock(hosv)
                return True
            since = hosv.blocked_since
            if since is not None and now - since >= hosv.period:
                self.declare_deadlock(hosv)
                return True
        return False

    def declare_deadlock(self, hosv: Hosv) -> None:
        """The first wait that reaches the deadlock period ends the iteration."""
        if self.outcome is None:
            self.deadlock_by = hosv
            self.finish(Outcome.DEADLOCK)

    def finish(self, outcome: Outcome) -> None:
        """End the iteration with ``outcome`` (``end`` succeeds with it), unless it has ended already.

        The one way the iteration ends — completion, deadlock and the step cap all come here — so
        :attr:`outcome` is set exactly when ``end`` is triggered, and :meth:`Hosv.life` can read that
        as a plain attribute.
        """
        if self.outcome is None:
            self.outcome = outcome
            self.end.succeed(outcome)
