"""Truss geometry: a Warren truss of triangles in a row, built left to right (section 3.2.1, Fig. 6).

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
        return f"beam {self.id} ({self.left}-{self.right})"


@dataclass(frozen=True)
class Truss:
    """The geometry: beams in build order, vertices, and which bay each belongs to."""

    triangles: int

    @cached_property
    def vertex_count(self) -> int:
        return self.triangles + 2

    @cached_property
    def beams(self) -> tuple[Beam, ...]:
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
        )

    @property
    def bay_count(self) -> int:
        return self.vertex_count

    def bay_of_beam(self, beam_id: int) -> int:
        return self.beams[beam_id].left

    def bay_of_vertex(self, vertex: int) -> int:
        return vertex
