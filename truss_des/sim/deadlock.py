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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from truss_des.sim.hosv import BUILD, CONNECT, RETURN
from truss_des.sim.records import DeadlockKind, DeadlockRecord, HosvWait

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


def record(world: World, hosvs: Sequence[Hosv]) -> DeadlockRecord:
    waits = tuple(snapshot(h) for h in hosvs)
    kind, reason = classify(waits)
    return DeadlockRecord(time=int(world.env.now), kind=kind, detected_by=world.deadlock_by.id, reason=reason, waits=waits)
