"""Cycles in a wait-for graph, without a graph library.

A deadlock in the textbook sense is a cycle of HOSVs each waiting for the next (kind (c): holders
wait for the connector, the connector waits for the bay slots the holders occupy). The paper's
kinds (a) and (b) are often *not* cycles — everyone waits for an HOSV that does not exist — so the
audit shows both the cycles and the edges to nobody. Graphs have at most a hundred nodes and few
edges, so a plain depth-first enumeration of elementary cycles (each reported once, from its
smallest node) is enough; ``limit`` bounds the output on pathological graphs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def find_cycles(edges: Mapping[int, Sequence[int]], limit: int = 50) -> list[tuple[int, ...]]:
    """Elementary cycles of the directed graph ``node -> successors``, smallest node first."""
    cycles: list[tuple[int, ...]] = []
    for start in sorted(edges):
        path = [start]
        on_path = {start}
        stack = [iter(sorted(edges.get(start, ())))]
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                stack.pop()
                on_path.discard(path.pop())
                continue
            if nxt == start:
                cycles.append(tuple(path))
                if len(cycles) >= limit:
                    return cycles
            elif nxt > start and nxt not in on_path:
                path.append(nxt)
                on_path.add(nxt)
                stack.append(iter(sorted(edges.get(nxt, ()))))
    return cycles


def cycle_edges(cycles: Sequence[Sequence[int]]) -> set[tuple[int, int]]:
    """The (waiter, holder) edges that lie on some cycle."""
    return {(cycle[i], cycle[(i + 1) % len(cycle)]) for cycle in cycles for i in range(len(cycle))}
