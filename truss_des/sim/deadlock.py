"""Deadlock snapshots and their classification into the kinds of Fig. 7.

When the first wait reaches the deadlock period, the world is frozen into one :class:`HosvWait`
per HOSV — where it is, what it holds, what it waits for since when, and who holds that (the
wait-for graph) — and classified:

* (a) every HOSV holds a beam: nobody is free to connect (Fig. 7a);
* (b) no HOSV holds a beam and every one is at, or heading to, a connecting location (Fig. 7b);
* (c) an HOSV cannot get to its location because a bay on its way is full of HOSVs (Fig. 7c);
* ``other``: none of these, for example holders waiting for a vertex whose connector went home.

(a) and (b) are checked first: they describe the whole team, and a blocked HOSV inside them is a
consequence, not the cause.

The kind is the literal Fig. 7 reading and is never changed (stored results and the trace digest
depend on it). :func:`subclassify` adds a finer :class:`DeadlockSubkind` that explains what the
kind leaves open: which of the passage-wait patterns a (c) is, and, for ``other``, why the wait
that expired was not served — measured at 5 to 10 HOSVs, it leaves almost nothing unexplained
(docs/model.md, "Deadlock sub-kinds").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from truss_des.sim.hosv import BUILD, CONNECT, RETURN
from truss_des.sim.records import DeadlockKind, DeadlockRecord, DeadlockSubkind, HosvWait

if TYPE_CHECKING:
    from truss_des.sim.hosv import Hosv
    from truss_des.sim.world import World


def _place(hosv: Hosv) -> str:
    world = hosv.world
    if hosv.position == 0:
        return "JEM"
    bay = world.cell_bay[hosv.position]
    if hosv.at_target:
        if hosv.task == BUILD:
            return world.truss.beams[hosv.target].label
        return f"vertex {hosv.target}"
    return f"bay {bay} (passing)" if bay >= 0 else f"space at cell {hosv.position}"


def _task(hosv: Hosv) -> str | None:
    if hosv.task == BUILD:
        return f"build beam {hosv.target}"
    if hosv.task == CONNECT:
        return f"connect vertex {hosv.target}"
    if hosv.task == RETURN:
        return "return with a beam" if hosv.carrying else "return"
    return None


def snapshot(hosv: Hosv) -> HosvWait:
    """What one HOSV is doing and waiting for, with the HOSVs that hold what it waits for."""
    world = hosv.world
    waiting_for = target = None
    since = None
    blocked_by: list[int] = []
    if hosv.blocked_since is not None:
        waiting_for, since = "passage", hosv.blocked_since
        target = f"bay {hosv.blocked_bay}"
        blocked_by = sorted(world.bay_users[hosv.blocked_bay])
    elif hosv.wait_since is not None and hosv.task == BUILD:
        beam = world.truss.beams[hosv.target]
        vertex = beam.left
        waiting_for, since = "connection", hosv.wait_since
        target = f"vertex {vertex}"
        connector = world.vertex_claim[vertex]
        if connector is not None:
            blocked_by.append(connector.id)
        blocked_by += [c.id for b in world.missing_beams(vertex) if (c := world.beam_claim[b]) is not None]
    elif hosv.wait_since is not None:
        missing = world.missing_beams(hosv.target)
        waiting_for, since = "beams", hosv.wait_since
        target = "beams " + ", ".join(str(b) for b in missing) if missing else f"vertex {hosv.target}"
        blocked_by = [c.id for b in missing if (c := world.beam_claim[b]) is not None]
    holding = hosv.target if hosv.carrying and hosv.task == BUILD else None
    return HosvWait(
        hosv=hosv.id, position=hosv.position, location=hosv.location, place=_place(hosv),
        holding=holding if not (hosv.carrying and holding is None) else -1,
        task=_task(hosv), waiting_for=waiting_for, target=target, since=since,
        blocked_by=tuple(sorted(set(blocked_by) - {hosv.id})),
    )


def _ids(waits: Sequence[HosvWait]) -> str:
    ids = [w.hosv for w in waits]
    if len(ids) > 2 and ids == list(range(ids[0], ids[-1] + 1)):
        return f"HOSVs {ids[0]}–{ids[-1]}"
    return ("HOSV " if len(ids) == 1 else "HOSVs ") + ", ".join(str(i) for i in ids)


def classify(waits: Sequence[HosvWait]) -> tuple[DeadlockKind, str]:
    """The Fig. 7 kind of a snapshot and one sentence of evidence."""
    holders = [w for w in waits if w.holding is not None]
    if waits and len(holders) == len(waits):
        beams = ", ".join(str(w.holding) for w in holders if w.holding >= 0)
        return DeadlockKind.ALL_HOLD, f"{_ids(waits)} each hold a beam (beams {beams}); none is free to connect"
    connectors = [w for w in waits if w.task and w.task.startswith("connect")]
    if waits and not holders and len(connectors) == len(waits):
        vertices = ", ".join(w.task.split()[-1] for w in connectors)
        return DeadlockKind.ALL_CONNECT, (
            f"{_ids(waits)} all wait at or head to connecting locations (vertices {vertices}); none brings a beam"
        )
    blocked = [w for w in waits if w.waiting_for == "passage"]
    if blocked:
        by_bay: dict[str, list[HosvWait]] = {}
        for wait in blocked:
            by_bay.setdefault(wait.target, []).append(wait)
        clauses = [
            f"{_ids(stuck)} cannot get through {bay}, full with "
            f"{_ids([w for w in waits if w.hosv in stuck[0].blocked_by])}, since step {min(w.since for w in stuck)}"
            for bay, stuck in by_bay.items()
        ]
        return DeadlockKind.BLOCKED, "; ".join(clauses)
    waiting = [w for w in waits if w.waiting_for]
    detail = "; ".join(f"HOSV {w.hosv} waits for {w.waiting_for} ({w.target}) since step {w.since}" for w in waiting)
    return DeadlockKind.OTHER, detail or "no HOSV is waiting"


def _passage_cycle(blocked: dict[int, HosvWait]) -> bool:
    """Whether the passage waits wait on each other in a cycle (following ``blocked_by`` among blocked HOSVs)."""
    state: dict[int, int] = {}  # 1 on the current path, 2 done

    def visit(hosv: int) -> bool:
        state[hosv] = 1
        for other in blocked[hosv].blocked_by:
            if other in blocked and (state.get(other) == 1 or (other not in state and visit(other))):
                return True
        state[hosv] = 2
        return False

    return any(hosv not in state and visit(hosv) for hosv in blocked)


def _served_late(wait: HosvWait, waits: Sequence[HosvWait]) -> DeadlockSubkind:
    """Why the wait that expired (at a location) was not served: nobody is coming, or somebody is, too late."""
    if wait.waiting_for == "connection":
        vertex = wait.target  # "vertex k"
        connector = next((w for w in waits if w.task == f"connect {vertex}"), None)
        if connector is None:
            return DeadlockSubkind.NO_CONNECTOR
        if connector.waiting_for != "beams":  # still on its way to the vertex
            return DeadlockSubkind.LATE_ARRIVAL
        wait = connector
    if wait.waiting_for == "beams" and wait.target.startswith("beams"):
        # blocked_by of a connector: the HOSVs that claim (are bringing) one of its missing beams
        return DeadlockSubkind.LATE_ARRIVAL if wait.blocked_by else DeadlockSubkind.NO_BEAM_COMING
    return DeadlockSubkind.UNEXPLAINED


def subclassify(waits: Sequence[HosvWait], kind: DeadlockKind, detected_by: int) -> DeadlockSubkind:
    """The :class:`DeadlockSubkind` of a snapshot already classified as ``kind``.

    (a) and (b) have one sub-kind each. A (c) is a ``jam`` when the passage waits form a cycle (HOSVs
    leaving a full bay face HOSVs entering it), else it is named after the HOSVs that fill the bays at
    the ends of the passage waits: ``waiting_bay`` if one of them waits at its location, ``idle_bay``
    if none does. An ``other`` with every HOSV but one at or heading to a connecting location and the
    last one holding a beam is ``b_one_holder``; any other ``other`` is named after the wait that
    expired (``detected_by``): is nobody coming (``no_connector``, ``no_beam_coming``), or is what it
    needs on its way but late (``late_arrival``)?
    """
    if kind is DeadlockKind.ALL_HOLD:
        return DeadlockSubkind.ALL_HOLD
    if kind is DeadlockKind.ALL_CONNECT:
        return DeadlockSubkind.ALL_CONNECT
    if kind is DeadlockKind.BLOCKED:
        blocked = {w.hosv: w for w in waits if w.waiting_for == "passage"}
        if _passage_cycle(blocked):
            return DeadlockSubkind.JAM
        by_id = {w.hosv: w for w in waits}
        seen, frontier, occupants = set(blocked), list(blocked), set()
        while frontier:  # follow the passage waits to the HOSVs that are not blocked themselves
            for other in blocked[frontier.pop()].blocked_by:
                if other in blocked and other not in seen:
                    seen.add(other)
                    frontier.append(other)
                elif other not in blocked:
                    occupants.add(other)
        working = any(by_id[o].waiting_for in ("connection", "beams") for o in occupants)
        return DeadlockSubkind.WAITING_BAY if working else DeadlockSubkind.IDLE_BAY
    holders = [w for w in waits if w.holding is not None]
    connectors = [w for w in waits if w.task and w.task.startswith("connect")]
    if (len(waits) > 1 and len(holders) == 1 and holders[0].waiting_for == "connection"
            and len(connectors) == len(waits) - 1):
        return DeadlockSubkind.ONE_HOLDER
    expired = next((w for w in waits if w.hosv == detected_by), None)
    if expired is None or expired.waiting_for is None:
        return DeadlockSubkind.UNEXPLAINED
    return _served_late(expired, waits)


def record(world: World, hosvs: Sequence[Hosv]) -> DeadlockRecord:
    waits = tuple(snapshot(h) for h in hosvs)
    kind, reason = classify(waits)
    detected_by = world.deadlock_by.id
    return DeadlockRecord(time=int(world.env.now), kind=kind, detected_by=detected_by, reason=reason, waits=waits,
                          subkind=subclassify(waits, kind, detected_by))
