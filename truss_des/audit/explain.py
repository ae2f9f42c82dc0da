"""Explaining a deadlock from the stored history: verdict, wait-for graph, timeline, fired rules.

Users audit an iteration to learn *why* the team got stuck, in the paper's terms (Fig. 7). Everything
here is read from one run's rows (:mod:`truss_des.audit.load`) and derived — the rows a run was stored
without (``--trace iterations`` or ``outcomes``) are recomputed first, in memory, by
:mod:`truss_des.replay`, the same rows ``--trace full`` would have stored:

* the verdict: the stored kind, the audit's own sentence of evidence built from the waits, and a
  consistency check that re-classifies the stored waits with the simulation's classifier;
* the wait-for graph at detection: an edge from each waiting HOSV to every HOSV that holds what
  it waits for (the stored ``blocked_by``), with elementary cycles found and marked — and, just as
  telling in kinds (a) and (b), waits that point at nobody;
* a timeline per HOSV: consecutive firings with the same action, location and motion merge into
  one span, so a 30-step wait is one line;
* the fired rules in order with the update each received, and what the update does to the next
  iteration's roulette: for every state the HOSV was in, the probability of each matching rule
  with the strengths this iteration ran with and with those the next one starts from.

Strength bookkeeping: updates are applied at the end of the iteration, so every firing of a rule
in the iteration saw the same strength — the ``strength_before`` of its first firing — and the
next iteration starts from the ``strength_after`` of its last. Rules that did not fire keep the
strength of their latest earlier firing, else their initial strength.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Sequence
from functools import partial
from typing import Any

from truss_des.audit import load
from truss_des.audit.graph import cycle_edges, find_cycles
from truss_des.audit.model import (
    KIND_TITLES,
    Audit,
    AuditError,
    Candidate,
    Choice,
    DeadlockList,
    FaultNote,
    DeadlockSummary,
    Firing,
    IterationInfo,
    Span,
    Verdict,
    WaitEdge,
    WaitGraph,
    WaitNode,
)
from truss_des.sim import deadlock
from truss_des.db.database import Database, Target
from truss_des.sim.deadlock import classify, subclassify
from truss_des.sim.qlearning import epsilon_at, epsilon_greedy_probabilities
from truss_des.sim.records import SUBKIND_TEXT, DeadlockSubkind, HosvWait
from truss_des.sim.rules import condition_matches, parse_condition
from truss_des.trace import keeps_deadlocks, keeps_fired_rules
from truss_des.vocabulary import DEADLOCK_KINDS, TRAVEL_ACTIONS, DeadlockKind, Location, Outcome, WaitingFor

KINDS = DEADLOCK_KINDS
# the note of an audit whose trace was not stored and was recomputed (truss_des.replay)
REPLAYED = "trace not stored; replayed from the configuration and seed"
CYCLE_LIMIT = 50  # a gridlock between two full bays has many elementary cycles; list this many
AT_WORK = (Location.CONSTRUCTION.value, Location.CONNECTING.value)  # where an HOSV waits for its routine


# -- the library entry points ---------------------------------------------------------------------

def audit_iteration(target: Target, run_id: int, iteration: int) -> Audit:
    """Explain why iteration ``iteration`` of run ``run_id`` deadlocked.

    An iteration whose trace is not stored (a run stored with ``--trace iterations`` or ``outcomes``, and
    not replayed into the database) is replayed in memory from the run's configuration and seed
    (:func:`truss_des.replay.replay_iteration`, every earlier iteration checked against its stored row);
    the audit is then the one the run stored in full gives, with a note that says so.

    Raises :class:`AuditError` when the run or iteration is not stored or the iteration did not
    deadlock (the message gives its outcome), StoreError when the database cannot be read, and
    :class:`~truss_des.replay.ReplayMismatch` (a StoreError) when a needed replay does not reproduce the run.
    """
    started = time.perf_counter()
    with load.reading(target) as conn:
        run = load.run_info(conn, run_id)
        row = load.iteration_row(conn, run, iteration)
        if row.outcome != Outcome.DEADLOCK.value:
            raise AuditError(_not_a_deadlock(conn, run, row))
        rules = load.rule_rows(conn, run_id)
        head = load.deadlock_row(conn, run_id, iteration)
        if head is not None and _trace_stored(conn, run, row):
            waits = load.wait_rows(conn, run_id, iteration)
            fired = load.fired_rows(conn, run_id, iteration)
            earlier = load.strengths_before(conn, run_id, iteration, _unfired_candidates(fired, rules))
            notes: tuple[str, ...] = ()
        else:
            from truss_des.replay import replay_iteration

            replayed = replay_iteration(conn, run_id, iteration)
            head, waits, fired = replayed.head, replayed.waits, replayed.fired
            earlier = {pair: replayed.strengths[pair] for pair in _unfired_candidates(fired, rules)
                       if pair in replayed.strengths}
            notes = (REPLAYED,)
        faults = load.fault_rows(conn, run_id, iteration)
    queried = time.perf_counter() - started
    return build_audit(run, row, head, waits, fired, rules, earlier, queried, notes, faults)


def audit_last(target: Target, run_id: int, kind: str | None = None) -> Audit:
    """Audit the run's last deadlock (of ``kind``, when given)."""
    _check_kind(kind)
    database = Database.of(target)
    with load.reading(database) as conn:
        run = load.run_info(conn, run_id)
        found = load.deadlocked_iterations(conn, run_id, kind)
    if not found:
        what = f"no deadlock of kind {kind}" if kind else "no deadlock"
        raise AuditError(f"run {run_id} has {what} among its {run.iterations} stored iterations")
    return audit_iteration(database, run_id, found[-1])


def list_deadlocks(target: Target, run_id: int, kind: str | None = None) -> DeadlockList:
    """The run's deadlocks (iteration, time, kind, HOSVs involved) and the distribution of kinds.

    A run stored with ``--trace outcomes`` has no deadlock rows: they are replayed in memory (the whole
    stored run, from its configuration and seed), and the list says so."""
    _check_kind(kind)
    with load.reading(target) as conn:
        run = load.run_info(conn, run_id)
        counts = load.outcome_counts(conn, run_id)
        level, _ = load.stored_run(conn, run_id)
        notes: tuple[str, ...] = ()
        if keeps_deadlocks(level) or not counts.by_kind:
            heads, waits = load.deadlock_list_rows(conn, run_id, kind)
        else:
            from truss_des.replay import replay_deadlocks

            all_heads, all_waits = replay_deadlocks(conn, run_id)
            heads = [h for h in all_heads if kind is None or h.kind == kind]
            shown = {h.iteration for h in heads}
            waits = [(w.iteration, w.hosv) for w in all_waits if w.waiting_for is not None and w.iteration in shown]
            notes = (REPLAYED,)
    involved: dict[int, list[int]] = defaultdict(list)
    for number, hosv in waits:
        involved[number].append(hosv)
    rows = tuple(DeadlockSummary(iteration=h.iteration, time=h.time, kind=h.kind, detected_by=h.detected_by,
                                 involved=tuple(involved.get(h.iteration, ())), reason=h.reason,
                                 subkind=h.subkind) for h in heads)
    return DeadlockList(run=run, kind_filter=kind, deadlocks=rows, distribution=counts.by_kind,
                        outcomes=counts.by_outcome, notes=notes)


def _trace_stored(conn: Any, run: Any, row: Any) -> bool:
    """Whether the iteration's fired rules are stored: a run stored in full has them all; at a lower level
    an iteration has them if ``truss-des replay`` stored them (all of them: it writes whole iterations)."""
    level, _ = load.stored_run(conn, run.id)
    return keeps_fired_rules(level) or load.fired_count(conn, run.id, row.number) == row.fired_count


def _check_kind(kind: str | None) -> None:
    if kind is not None and kind not in KINDS:
        raise AuditError(f"unknown deadlock kind {kind!r}; allowed: {', '.join(KINDS)}")


def _not_a_deadlock(conn: Any, run: Any, row: Any) -> str:
    deadlocked = load.deadlocked_iterations(conn, run.id)
    shown = ", ".join(map(str, deadlocked[:10])) + (", …" if len(deadlocked) > 10 else "")
    elsewhere = (f"its deadlocked iterations are {shown} (list them with `truss-des audit --run {run.id}`)"
                 if deadlocked else "no iteration of this run deadlocked")
    return (f"iteration {row.number} of run {run.id} did not deadlock: it ended {row.outcome.replace('_', ' ')} "
            f"after {row.steps} steps; {elsewhere}")


# -- building the audit from rows -----------------------------------------------------------------

def build_audit(run: Any, row: Any, head: Any, waits: Sequence[Any], fired: Sequence[Any], rules: Sequence[Any],
                earlier: dict[tuple[int, int], float], query_seconds: float = 0.0, notes: Sequence[str] = (),
                faults: Sequence[Any] = ()) -> Audit:
    """The audit of one deadlocked iteration from its rows (pure: no database access)."""
    graph = wait_graph(waits, head.time)
    notes = list(notes)
    firings, choices = strength_effects(fired, rules, earlier, run.zero_strength,
                                        policies=selection_policies(run, row.number))
    if not rules:
        notes.append(f"run {run.id} has no stored rule table (status {run.status}); "
                     "choice probabilities cannot be computed")
    return Audit(
        run=run,
        iteration=IterationInfo(number=row.number, outcome=row.outcome, steps=row.steps, fired_count=row.fired_count,
                                beams_placed=row.beams_placed, vertices_connected=row.vertices_connected),
        verdict=verdict(head, waits, faults),
        graph=graph,
        timeline=timeline(fired, waits, head.time, run.hosv),
        firings=firings,
        choices=choices,
        notes=tuple(notes),
        query_seconds=query_seconds,
    )


def _as_wait(w: Any) -> HosvWait:
    return HosvWait(hosv=w.hosv, position=w.position, location=w.location, place=w.place, holding=w.holding,
                    task=w.task, waiting_for=w.waiting_for, target=w.target, since=w.since,
                    blocked_by=parse_blocked_by(w.blocked_by), fault=getattr(w, "fault", None))


HALTED = ("stop", "leave")  # faults after which an HOSV is no part of the working team
_FAULT_VERBS = {"stop": "stopped", "leave": "left the team", "slow": "became slow", "sensor": "got a stuck sensor"}


def fault_notes(faults: Sequence[Any], waits: Sequence[Any]) -> tuple[FaultNote, ...]:
    """One note per failed HOSV: "HOSV 2 stopped at step 10 holding beam 3; HOSVs 0 and 4 wait for it"."""
    notes = []
    for fault in faults:
        waited_by = tuple(sorted(w.hosv for w in waits if fault.hosv in parse_blocked_by(w.blocked_by)))
        holding = fault.holding
        held = ("holding beam " + str(holding) if holding is not None and holding >= 0
                else "carrying a beam back" if holding == -1 else "holding nothing")
        parameters = {k: getattr(fault, k) for k in ("factor", "field", "value", "recover_after")
                      if getattr(fault, k, None) is not None}
        detail = ""
        if fault.mode == "slow":
            detail = f" (travel takes {parameters.get('factor'):g} times as long)"
        elif fault.mode == "sensor":
            detail = f" ({parameters.get('field')} reads {parameters.get('value')})"
        when = f"at step {fault.step}" + (f" of iteration {fault.iteration}" if fault.iteration else "")
        sentence = f"HOSV {fault.hosv} {_FAULT_VERBS.get(fault.mode, fault.mode)}{detail} {when}"
        if fault.mode in ("stop", "leave"):
            in_place = fault.place is not None and holding is not None and fault.place.startswith(f"beam {holding} ")
            sentence += f" {held}" + (" in place" if in_place else f" at {fault.place}"
                                      if fault.mode == "stop" and fault.place else "")
        if waited_by:
            sentence += f"; {hosv_ids(waited_by)} {'waits' if len(waited_by) == 1 else 'wait'} for it"
        notes.append(FaultNote(hosv=fault.hosv, mode=fault.mode, iteration=fault.iteration, step=fault.step,
                               holding=holding, place=fault.place, parameters=parameters, waited_by=waited_by,
                               sentence=sentence))
    return tuple(notes)


def parse_blocked_by(text: str | None) -> tuple[int, ...]:
    """``deadlock_waits.blocked_by`` is a comma-separated list of HOSV ids, NULL when empty."""
    return tuple(int(part) for part in (text or "").split(",") if part.strip())


def hosv_ids(ids: Sequence[int]) -> str:
    """The simulation's way of naming HOSVs (:func:`truss_des.sim.deadlock.hosv_ids`), sorted; ``no HOSV``."""
    return deadlock.hosv_ids(sorted(ids)) if ids else "no HOSV"


def verdict(head: Any, waits: Sequence[Any], faults: Sequence[Any] = ()) -> Verdict:
    notes = fault_notes(faults, waits)
    # as the simulation classifies: the working team only (an HOSV that stopped or left is no part of it)
    waits = [w for w in waits if getattr(w, "fault", None) not in HALTED]
    rebuilt = [_as_wait(w) for w in waits]
    recomputed, _ = classify(rebuilt)
    subkind, recorded = head.subkind, head.subkind is not None
    if subkind is None and head.kind in DeadlockKind._value2member_map_:
        # stored before schema revision 0004: the stored waits hold all that subclassify reads
        subkind = subclassify(rebuilt, DeadlockKind(head.kind), head.detected_by).value
    text = SUBKIND_TEXT.get(DeadlockSubkind(subkind)) if subkind in DeadlockSubkind._value2member_map_ else None
    return Verdict(kind=head.kind, title=KIND_TITLES.get(head.kind, head.kind), reason=reason(head.kind, waits),
                   recorded_reason=head.reason, time=head.time, detected_by=head.detected_by,
                   consistent=recomputed.value == head.kind, subkind=subkind, subkind_text=text,
                   subkind_recorded=recorded, faults=notes)


def reason(kind: str, waits: Sequence[Any]) -> str:
    """One sentence with the evidence, in the terms of Fig. 7."""
    everyone = [w.hosv for w in waits]
    nobody = _nobody_coming(waits)
    if kind == DeadlockKind.ALL_HOLD:
        places = sorted({w.place for w in waits if w.location == Location.CONSTRUCTION})
        at = f" at {', '.join(places)}" if places else ""
        return deadlock.all_hold_reason(hosv_ids(everyone), deadlock.held_beams(waits), at, nobody)
    if kind == DeadlockKind.ALL_CONNECT:
        vertices = ", ".join(w.task.split()[-1] for w in waits if w.task)
        return deadlock.all_connect_reason(hosv_ids(everyone), vertices, " with no beam on board", nobody)
    if kind == DeadlockKind.BLOCKED:
        return _blocked_reason(waits)
    waiting = [w for w in waits if w.waiting_for]
    parts = [deadlock.wait_clause(w)
             + (f", held by {hosv_ids(parse_blocked_by(w.blocked_by))}" if w.blocked_by else ", and nobody is coming")
             for w in waiting]
    idle = [w.hosv for w in waits if not w.waiting_for]
    if idle:
        parts.append(f"{hosv_ids(idle)} {'is' if len(idle) == 1 else 'are'} not waiting "
                     f"({'; '.join(_doing(w) for w in waits if not w.waiting_for)})")
    return "; ".join(parts) or "no HOSV is waiting"


def _nobody_coming(waits: Sequence[Any]) -> str:
    """"; nobody is coming to connect vertex 0 / to bring beams 2, 3": waits that point at nobody."""
    vertices, beams = set(), set()
    for w in waits:
        if parse_blocked_by(w.blocked_by) or not w.target:
            continue
        if w.waiting_for == WaitingFor.CONNECTION:
            vertices.add(int(w.target.split()[-1]))
        elif w.waiting_for == WaitingFor.BEAMS and w.target.startswith("beams "):
            beams |= {int(b) for b in w.target[len("beams "):].split(",")}
    parts = []
    if vertices:
        parts.append("to connect vertex " + ", ".join(map(str, sorted(vertices))))
    if beams:
        parts.append("to bring beam" + ("s " if len(beams) > 1 else " ") + ", ".join(map(str, sorted(beams))))
    return "; nobody is coming " + " or ".join(parts) if parts else ""


def _blocked_reason(waits: Sequence[Any]) -> str:
    """Kind (c), one clause per full bay: who cannot get through, since when, and who fills it."""
    bays = deadlock.blocked_by_bay(waits)
    stuck = {w.hosv for group in bays.values() for w in group}
    clauses = []
    for bay, group in bays.items():
        occupants = sorted({h for w in group for h in parse_blocked_by(w.blocked_by)})
        others = [w for w in waits if w.hosv in occupants and w.hosv not in stuck]
        doing = "; ".join(_doing(w) for w in others)
        if len(others) < len(occupants):
            doing = (doing + "; " if doing else "") + "the others are blocked themselves"
        clauses.append(f"{hosv_ids([w.hosv for w in group])} cannot get through {bay} since step "
                       f"{min(w.since for w in group)}: it is full with {hosv_ids(occupants)} ({doing})")
    return "; ".join(clauses)


def _doing(w: Any) -> str:
    what = w.task or "no task"
    if w.waiting_for:
        what += f", waiting for {w.waiting_for}"
    return f"HOSV {w.hosv}: {what} at {w.place}"


def wait_graph(waits: Sequence[Any], at: int) -> WaitGraph:
    by_id = {w.hosv: w for w in waits}
    successors = {w.hosv: parse_blocked_by(w.blocked_by) for w in waits}
    cycles = find_cycles(successors, CYCLE_LIMIT + 1)
    truncated = len(cycles) > CYCLE_LIMIT
    cycles = cycles[:CYCLE_LIMIT]
    on_cycle = cycle_edges(cycles)
    in_cycle = {node for cycle in cycles for node in cycle}
    nodes = tuple(WaitNode(hosv=w.hosv, place=w.place, position=w.position, location=w.location, holding=w.holding,
                           task=w.task, waiting_for=w.waiting_for, target=w.target, since=w.since,
                           waited=None if w.since is None else at - w.since, blocked_by=successors[w.hosv],
                           in_cycle=w.hosv in in_cycle) for w in waits)
    edges = []
    for w in waits:
        for holder in successors[w.hosv]:
            other = by_id.get(holder)
            doing = f"{other.task or 'no task'}, {other.place}" if other is not None else "not in the snapshot"
            edges.append(WaitEdge(waiter=w.hosv, holder=holder, waiting_for=w.waiting_for or "", target=w.target,
                                  since=w.since, holder_doing=doing, in_cycle=(w.hosv, holder) in on_cycle))
    return WaitGraph(nodes=nodes, edges=tuple(edges), cycles=tuple(cycles), cycles_truncated=truncated)


# -- the timeline -----------------------------------------------------------------------------------

def _motion(action: int, performed: bool, location: int, connected: int, moved: bool) -> str:
    if moved:
        return "travel"
    if performed and action in TRAVEL_ACTIONS:
        return "blocked"
    if location in AT_WORK and not connected:
        return "wait"
    return "stay"


def timeline(fired: Sequence[Any], waits: Sequence[Any], end: int, hosv_count: int) -> tuple[tuple[Span, ...], ...]:
    """Per HOSV, its firings merged into spans; a span lasts until the next firing (or the deadlock)."""
    final = {w.hosv: w.position for w in waits}
    per_hosv: dict[int, list[Any]] = defaultdict(list)
    for f in fired:
        per_hosv[f.hosv].append(f)
    count = max([hosv_count, *(h + 1 for h in per_hosv), *(h + 1 for h in final)])
    lanes = []
    for hosv in range(count):
        rows = per_hosv.get(hosv, [])
        spans: list[Span] = []
        for k, f in enumerate(rows):
            nxt = rows[k + 1] if k + 1 < len(rows) else None
            stop = nxt.sim_time if nxt is not None else end
            after = nxt.position if nxt is not None else final.get(hosv, f.position)
            motion = _motion(f.action, bool(f.performed), f.location, f.connected, after != f.position)
            last = spans[-1] if spans else None
            if last is not None and (last.action, last.location, last.motion) == (f.action, f.location, motion):
                spans[-1] = Span(hosv, last.start, stop, f.action, f.location, motion, last.from_position, after,
                                 last.firings + 1, last.first_order, f.order_i)
            else:
                spans.append(Span(hosv, f.sim_time, stop, f.action, f.location, motion, f.position, after, 1,
                                  f.order_i, f.order_i))
        lanes.append(tuple(spans))
    return tuple(lanes)


# -- strength updates and choice probabilities --------------------------------------------------------

def state_text(f: Any) -> str:
    return f"{f.previous_action} {f.location} {f.beams_remain} {f.connected}"


def roulette(strengths: Sequence[float], zero_strength: str = "uniform") -> list[float]:
    """Selection probabilities among matching rules (section 2.1); all-zero as ``learning.zero_strength``."""
    total = sum(strengths)
    if total > 0:
        return [s / total for s in strengths]
    if strengths and (zero_strength == "uniform" or zero_strength == "stay_if_choice" and len(strengths) == 1):
        return [1.0 / len(strengths)] * len(strengths)  # stay_if_choice: a lone rule fires whatever its strength
    return [0.0] * len(strengths)


def selection_policies(run: Any, iteration: int) -> tuple[Any, Any]:
    """How the HOSVs chose in ``iteration`` and how they choose in the next: candidates' values -> probabilities.

    Roulette (with the run's zero-strength handling) for profit sharing and untrained play; epsilon-greedy with
    each iteration's epsilon for Q-learning, whose strengths are Q values (docs/model.md, open choice 13)."""
    if getattr(run, "learner", "profit-sharing") != "q-learning" or run.q_schedule is None:
        policy = partial(roulette, zero_strength=run.zero_strength)
        return policy, policy
    start, decay, minimum = run.q_schedule
    return (partial(_greedy, epsilon=epsilon_at(iteration, start, decay, minimum)),
            partial(_greedy, epsilon=epsilon_at(iteration + 1, start, decay, minimum)))


def _greedy(values: Sequence[float], epsilon: float) -> list[float]:
    return epsilon_greedy_probabilities(values, epsilon)


def _rule_table(rules: Sequence[Any]) -> dict[int, list[tuple[Any, tuple]]]:
    table: dict[int, list[tuple[Any, tuple]]] = defaultdict(list)
    for r in rules:
        table[r.hosv].append((r, parse_condition(r.condition, f"rule {r.rule_id}")))
    return table


def _matching(table: dict[int, list[tuple[Any, tuple]]], hosv: int, state: tuple[int, ...]) -> list[Any]:
    return [r for r, cond in table.get(hosv, ()) if condition_matches(cond, state)]


def _states(fired: Sequence[Any]) -> dict[tuple[int, str], tuple[int, ...]]:
    return {(f.hosv, state_text(f)): (f.previous_action, f.location, f.beams_remain, f.connected) for f in fired}


def _unfired_candidates(fired: Sequence[Any], rules: Sequence[Any]) -> set[tuple[int, int]]:
    """(hosv, rule) pairs that match a state fired in the iteration but did not fire themselves."""
    table = _rule_table(rules)
    did_fire = {(f.hosv, f.rule_id) for f in fired if f.rule_id is not None}
    wanted = set()
    for (hosv, _), state in _states(fired).items():
        wanted |= {(hosv, r.rule_id) for r in _matching(table, hosv, state)}
    return wanted - did_fire


def strength_effects(fired: Sequence[Any], rules: Sequence[Any], earlier: dict[tuple[int, int], float],
                     zero_strength: str, policies: tuple[Any, Any] | None = None
                     ) -> tuple[tuple[Firing, ...], tuple[Choice, ...]]:
    """Each firing with its before/after probability, and every visited state's candidates.

    ``policies``: (this iteration's, the next one's) values -> probabilities; roulette by default."""
    if policies is None:
        policies = (partial(roulette, zero_strength=zero_strength),) * 2
    policy_before, policy_after = policies
    table = _rule_table(rules)
    start: dict[tuple[int, int], float] = {}
    finish: dict[tuple[int, int], float] = {}
    times: dict[tuple[int, str, int], int] = defaultdict(int)
    for f in fired:
        if f.rule_id is None:
            continue
        key = (f.hosv, f.rule_id)
        start.setdefault(key, f.strength_before)
        finish[key] = f.strength_after
        times[(f.hosv, state_text(f), f.rule_id)] += 1
    choices: dict[tuple[int, str], Choice] = {}
    for (hosv, text), state in _states(fired).items():
        matching = _matching(table, hosv, state)
        if not matching:
            continue
        before = [start.get((hosv, r.rule_id), earlier.get((hosv, r.rule_id), r.initial_strength)) for r in matching]
        after = [finish.get((hosv, r.rule_id), b) for r, b in zip(matching, before)]
        p_before, p_after = policy_before(before), policy_after(after)
        choices[(hosv, text)] = Choice(hosv, text, tuple(
            Candidate(rule_id=r.rule_id, condition=r.condition, action=r.action, strength_before=b,
                      strength_after=a, p_before=pb, p_after=pa, fired=times.get((hosv, text, r.rule_id), 0))
            for r, b, a, pb, pa in zip(matching, before, after, p_before, p_after)))
    firings = []
    for f in fired:
        choice = choices.get((f.hosv, state_text(f)))
        mine = next((c for c in choice.candidates if c.rule_id == f.rule_id), None) if choice else None
        firings.append(Firing(
            hosv=f.hosv, order=f.order_i, time=f.sim_time, state=state_text(f), rule_id=f.rule_id, action=f.action,
            performed=bool(f.performed), position=f.position, strength_before=f.strength_before, delta=f.delta,
            strength_after=f.strength_after, p_before=mine.p_before if mine else None,
            p_after=mine.p_after if mine else None))
    return tuple(firings), tuple(choices.values())  # by HOSV, then first visit
