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
from typing import TYPE_CHECKING, Any

from truss_des.sim.records import DeadlockKind, DeadlockRecord, DeadlockSubkind, HosvWait
from truss_des.vocabulary import Task, WaitingFor

BUILD, CONNECT, RETURN = Task.BUILD.value, Task.CONNECT.value, Task.RETURN.value
# the stored strings of WaitingFor (a snapshot holds plain strings, never enum members)
CONNECTION, BEAMS, PASSAGE = WaitingFor.CONNECTION.value, WaitingFor.BEAMS.value, WaitingFor.PASSAGE.value

if TYPE_CHECKING:
    from truss_des.sim.hosv import Hosv
    from truss_des.sim.world import World


def _place(hosv: Hosv) -> str:
    world = hosv.world
    if hosv.fault == "leave":
        return "left the team"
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
        return f"{Task.BUILD.label} beam {hosv.target}"
    if hosv.task == CONNECT:
        return f"{Task.CONNECT.label} vertex {hosv.target}"
    if hosv.task == RETURN:
        return f"{Task.RETURN.label} with a beam" if hosv.carrying else Task.RETURN.label
    return None


def is_connecting(wait: HosvWait) -> bool:
    """Whether a snapshot's HOSV is at, or heading to, a connecting location (its task text says so)."""
    return bool(wait.task) and wait.task.startswith(Task.CONNECT.label)


def snapshot(hosv: Hosv) -> HosvWait:
    """What one HOSV is doing and waiting for, with the HOSVs that hold what it waits for."""
    world = hosv.world
    waiting_for = target = None
    since = None
    blocked_by: list[int] = []
    if hosv.blocked_since is not None:
        waiting_for, since = PASSAGE, hosv.blocked_since
        target = f"bay {hosv.blocked_bay}"
        blocked_by = sorted(world.bay_users[hosv.blocked_bay])
    elif hosv.wait_since is not None and hosv.task == BUILD:
        beam = world.truss.beams[hosv.target]
        vertex = beam.left
        waiting_for, since = CONNECTION, hosv.wait_since
        target = f"vertex {vertex}"
        connector = world.vertex_claim[vertex]
        if connector is not None:
            blocked_by.append(connector.id)
        blocked_by += [c.id for b in world.missing_beams(vertex) if (c := world.beam_claim[b]) is not None]
    elif hosv.wait_since is not None:
        missing = world.missing_beams(hosv.target)
        waiting_for, since = BEAMS, hosv.wait_since
        target = "beams " + ", ".join(str(b) for b in missing) if missing else f"vertex {hosv.target}"
        blocked_by = [c.id for b in missing if (c := world.beam_claim[b]) is not None]
    holding = hosv.target if hosv.carrying and hosv.task == BUILD else None
    return HosvWait(
        hosv=hosv.id, position=hosv.position, location=hosv.location, place=_place(hosv),
        holding=holding if not (hosv.carrying and holding is None) else -1,
        task=_task(hosv), waiting_for=waiting_for, target=target, since=since,
        blocked_by=tuple(sorted(set(blocked_by) - {hosv.id})), fault=hosv.fault,
    )


def hosv_ids(ids: Sequence[int]) -> str:
    """``HOSV 3``, ``HOSVs 1, 4``, or ``HOSVs 0–4`` for three or more consecutive ids (in the order given)."""
    ids = list(ids)
    if len(ids) > 2 and ids == list(range(ids[0], ids[-1] + 1)):
        return f"HOSVs {ids[0]}–{ids[-1]}"
    return ("HOSV " if len(ids) == 1 else "HOSVs ") + ", ".join(str(i) for i in ids)


def _ids(waits: Sequence[HosvWait]) -> str:
    return hosv_ids([w.hosv for w in waits])


# The evidence sentences, one template per kind. The simulation stores them as they are; the audit
# (truss_des.audit.explain) fills in the optional parts from what else it reads.

def held_beams(waits: Sequence[Any]) -> str:
    """The beams the snapshot's HOSVs hold, ``"0, 3"`` (a beam being taken back, -1, is not one)."""
    return ", ".join(str(w.holding) for w in waits if w.holding is not None and w.holding >= 0)


def all_hold_reason(ids: str, beams: str, at: str = "", tail: str = "") -> str:
    return f"{ids} each hold a beam (beams {beams}){at}; none is free to connect{tail}"


def all_connect_reason(ids: str, vertices: str, detail: str = "", tail: str = "") -> str:
    return f"{ids} all wait at or head to connecting locations (vertices {vertices}){detail}; none brings a beam{tail}"


def wait_clause(wait: Any) -> str:
    """``HOSV 2 waits for beams (beams 4, 5) since step 17``."""
    return f"HOSV {wait.hosv} waits for {wait.waiting_for} ({wait.target}) since step {wait.since}"


def blocked_by_bay(waits: Sequence[Any]) -> dict[str, list[Any]]:
    """The HOSVs blocked entering a full bay (kind c's evidence), grouped by bay, in first-seen order."""
    by_bay: dict[str, list[Any]] = {}
    for wait in waits:
        if wait.waiting_for == PASSAGE:
            by_bay.setdefault(wait.target, []).append(wait)
    return by_bay


def classify(waits: Sequence[HosvWait]) -> tuple[DeadlockKind, str]:
    """The Fig. 7 kind of a snapshot and one sentence of evidence."""
    holders = [w for w in waits if w.holding is not None]
    if waits and len(holders) == len(waits):
        return DeadlockKind.ALL_HOLD, all_hold_reason(_ids(waits), held_beams(holders))
    connectors = [w for w in waits if is_connecting(w)]
    if waits and not holders and len(connectors) == len(waits):
        return DeadlockKind.ALL_CONNECT, all_connect_reason(_ids(waits), ", ".join(w.task.split()[-1] for w in connectors))
    by_bay = blocked_by_bay(waits)
    if by_bay:
        clauses = [
            f"{_ids(stuck)} cannot get through {bay}, full with "
            f"{_ids([w for w in waits if w.hosv in stuck[0].blocked_by])}, since step {min(w.since for w in stuck)}"
            for bay, stuck in by_bay.items()
        ]
        return DeadlockKind.BLOCKED, "; ".join(clauses)
    detail = "; ".join(wait_clause(w) for w in waits if w.waiting_for)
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
        # an occupant outside the team (an HOSV that stopped in the bay, issue 15) works at nothing
        working = any(o in by_id and by_id[o].waiting_for in ("connection", "beams") for o in occupants)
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
    # the kinds of Fig. 7 describe the working team: an HOSV that stopped or left is no part of it (its
    # snapshot is stored all the same, marked by ``fault``, and others' ``blocked_by`` may name it)
    team = tuple(w for w in waits if w.fault not in ("stop", "leave"))
    kind, reason = classify(team)
    detected_by = world.deadlock_by.id
    return DeadlockRecord(time=int(world.env.now), kind=kind, detected_by=detected_by, reason=reason, waits=waits,
                          subkind=subclassify(team, kind, detected_by))
