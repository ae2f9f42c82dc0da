"""Truss geometry, built left to right (section 3.2.1, Fig. 6): a Warren truss (default) or a chain.

Warren (``truss.geometry = "warren"``):

Vertices 0..V-1 zigzag along the truss (even ones on one chord, odd ones on the other); beams are
the sides (k, k+1) (diagonals) and (k, k+2) (chords). Six triangles give the paper's 13 beams
(construction locations) and 8 vertices (connecting locations).

The truss is divided into *bays*, one per vertex: bay k holds connecting location k and the
construction locations of the beams that start at vertex k, (k, k+1) and (k, k+2). Bays are laid
out along a corridor from the JEM, so building left to right means filling bays in order, and an
HOSV going to bay k passes through bays 0..k-1 (the narrow spaces of Fig. 7c).

Connecting rule: a vertex can be connected once every beam incident to it is in place. A beam
is *fixed*, and its holder may let go, as soon as one of its ends is connected to the structure:
so in Fig. 6 two HOSVs bring the two beams of a bay, a third connects them, and the holders go.

Chain (``truss.geometry = "chain"``): the reading of Fig. 6 as "two HOSVs bring two beams, a third
connects them" and nothing more — the same 2T+1 beams in a row, joined end to end at 2T joints
(connecting locations), exactly two beams at each joint: joint j joins beams j and j+1. A beam's
``left``/``right`` are its joints; the end beams have one joint only, given as both (beam 0 is
(0, 0), beam 2T is (2T-1, 2T-1)). The same rules apply unchanged: a joint is connected once both its
beams are in place, and a beam is fixed as soon as one of its joints is connected. Bays follow the
Warren layout — bay k holds connecting location k and the beams that start at it, i.e. beam k+1
(bay 0 also beam 0) — so bay 0 needs a crew of three (two holders, a connector) and every later bay
a crew of two (the holder of beam k+1 and the connector of joint k; beam k was fixed by joint k-1).
There are 2T bays along the corridor, and a bay holding its crew and one more HOSV (capacity 3) stops
everyone behind it, so the narrow spaces of Fig. 7c exist as in the Warren truss.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property


@dataclass(frozen=True)
class Beam:
    id: int
    left: int  # vertex
    right: int  # vertex

    @property
    def label(self) -> str:
        if self.left == self.right:  # an end beam of a chain: one joint
            return f"beam {self.id} (end at {self.left})"
        return f"beam {self.id} ({self.left}-{self.right})"


GEOMETRIES = ("warren", "chain")


@dataclass(frozen=True)
class Truss:
    """The geometry: beams in build order, vertices (connecting locations), and which bay each belongs to."""

    triangles: int
    geometry: str = "warren"

    def __post_init__(self) -> None:
        if self.geometry not in GEOMETRIES:
            raise ValueError(f"unknown truss geometry {self.geometry!r}; allowed: {', '.join(GEOMETRIES)}")

    @cached_property
    def vertex_count(self) -> int:
        return 2 * self.triangles if self.geometry == "chain" else self.triangles + 2

    @cached_property
    def beams(self) -> tuple[Beam, ...]:
        if self.geometry == "chain":
            last = 2 * self.triangles  # beam ids 0..last, joints 0..last-1
            return tuple(Beam(i, max(i - 1, 0), min(i, last - 1)) for i in range(last + 1))
        pairs = []
        for k in range(self.vertex_count):
            for step in (1, 2):
                if k + step < self.vertex_count:
                    pairs.append((k, k + step))
        return tuple(Beam(i, a, b) for i, (a, b) in enumerate(pairs))

    @cached_property
    def incident(self) -> tuple[tuple[int, ...], ...]:
        """Beam ids incident to each vertex."""
        return tuple(
            tuple(beam.id for beam in self.beams if v in (beam.left, beam.right)) for v in range(self.vertex_count)
        )  # a chain's end beam lists its one joint twice as (left, right), and counts once here

    @property
    def bay_count(self) -> int:
        return self.vertex_count

    def bay_of_beam(self, beam_id: int) -> int:
        """Both geometries: the bay of the beam's left end (a chain's beam k+1 lies in bay k, beam 0 in bay 0)."""
        return self.beams[beam_id].left

    def bay_of_vertex(self, vertex: int) -> int:
        return vertex
