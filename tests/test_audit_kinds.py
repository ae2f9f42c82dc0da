"""Each deadlock kind of Fig. 7, built on purpose, stored with the real store and audited from SQLite."""

from __future__ import annotations

import pytest
from test_audit_support import SCENARIOS, Scenario, store_scenario

from truss_des.audit import audit_iteration
from truss_des.audit.graph import find_cycles

FIRING = ["every_step", "decision_point"]


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> tuple:
    """One database holding every scenario in both firing modes, two iterations each."""
    db = tmp_path_factory.mktemp("audit") / "kinds.db"
    runs = {(s.name, f): store_scenario(db, s, f, iterations=2) for s in SCENARIOS for f in FIRING}
    return db, runs


@pytest.mark.parametrize("firing", FIRING)
@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_audit_gives_the_kind_the_wait_for_graph_and_its_cycles(stored, scenario: Scenario, firing: str):
    """The stored kind, a consistent re-classification, the blocked-by relations and the cycles come back."""
    db, runs = stored
    audit = audit_iteration(db, runs[(scenario.name, firing)], 2)
    assert audit.verdict.kind == scenario.kind and audit.verdict.consistent
    assert audit.verdict.title.startswith("(" + scenario.kind + ")" if scenario.kind != "other" else "other")
    for phrase in scenario.evidence:
        assert phrase in audit.verdict.reason
    assert {n.hosv: n.blocked_by for n in audit.graph.nodes} == scenario.graph
    assert {(e.waiter, e.holder) for e in audit.graph.edges} == {
        (w, h) for w, holders in scenario.graph.items() for h in holders}
    assert audit.graph.cycles == scenario.cycles
    cyclic = {h for c in scenario.cycles for h in c}
    assert [n.hosv for n in audit.graph.nodes if n.in_cycle] == sorted(cyclic)
    assert all(e.in_cycle == (e.waiter in cyclic and e.holder in cyclic) for e in audit.graph.edges)


def test_kind_c_edges_say_what_is_waited_for_and_what_the_holder_does(stored):
    """In (c) the connector waits for passage into bay 0 held by the two holders, who wait for it to connect."""
    db, runs = stored
    audit = audit_iteration(db, runs[("c", "every_step")], 1)
    edges = {(e.waiter, e.holder): e for e in audit.graph.edges}
    assert (edges[(2, 0)].waiting_for, edges[(2, 0)].target, edges[(2, 0)].since) == ("passage", "bay 0", 1)
    assert (edges[(0, 2)].waiting_for, edges[(0, 2)].target, edges[(0, 2)].since) == ("connection", "vertex 0", 2)
    assert edges[(0, 2)].holder_doing == "connect vertex 0, space at cell 1"
    nodes = {n.hosv: n for n in audit.graph.nodes}
    assert (nodes[2].waited, nodes[0].waited, audit.verdict.time, audit.verdict.detected_by) == (5, 4, 6, 2)
    assert [nodes[h].holding for h in (0, 1, 2)] == [0, 1, None]


def test_timeline_merges_consecutive_firings_into_spans(stored):
    """Kind (a), every step: two one-step moves, then one wait span from step 2 to the deadlock at step 7."""
    db, runs = stored
    audit = audit_iteration(db, runs[("a", "every_step")], 1)
    assert len(audit.timeline) == 2
    spans = [(s.start, s.end, s.action, s.location, s.motion, s.from_position, s.to_position, s.firings)
             for s in audit.timeline[0]]
    assert spans == [(0, 1, 1, 0, "travel", 0, 1, 1), (1, 2, 1, 3, "travel", 1, 2, 1), (2, 7, 0, 1, "wait", 2, 2, 5)]
    assert sum(s.firings for s in audit.timeline[0]) == len([f for f in audit.firings if f.hosv == 0])


def test_timeline_shows_a_refused_passage_as_blocked(stored):
    """The (c) connector keeps asking to enter bay 0 from cell 1: a 'blocked' span from step 1 to 6."""
    db, runs = stored
    audit = audit_iteration(db, runs[("c", "every_step")], 1)
    last = audit.timeline[2][-1]
    assert (last.start, last.end, last.action, last.motion, last.from_position, last.to_position) == (
        1, 6, 2, "blocked", 1, 1)


def test_decision_point_trip_is_one_travel_span(stored):
    """In decision-point mode a trip is one firing: the holder's span from the JEM lasts the two steps of travel."""
    db, runs = stored
    audit = audit_iteration(db, runs[("a", "decision_point")], 1)
    first = audit.timeline[0][0]
    assert (first.start, first.end, first.motion, first.from_position, first.to_position) == (0, 2, "travel", 0, 2)
    assert audit.timeline[0][-1].motion == "wait" and audit.timeline[0][-1].end == audit.verdict.time


def test_fired_rules_come_in_order_with_their_updates(stored):
    """Every HOSV's fired rules are listed i = 1..n with the stored strength before, delta and after."""
    db, runs = stored
    audit = audit_iteration(db, runs[("b", "every_step")], 2)
    for hosv in (0, 1):
        mine = [f for f in audit.firings if f.hosv == hosv]
        assert [f.order for f in mine] == list(range(1, len(mine) + 1))
        assert [f.time for f in mine] == sorted(f.time for f in mine)
    assert all(f.strength_after == pytest.approx(min(1.0, max(0.0, f.strength_before + f.delta)))
               for f in audit.firings if f.rule_id is not None and f.order == 1)
    # scripted roles: every state has exactly one matching rule, so it is always fired for sure
    assert all(f.p_before == 1.0 and f.p_after == 1.0 for f in audit.firings)
    assert audit.choices and not any(c.is_choice for c in audit.choices)


@pytest.mark.parametrize(("edges", "cycles"), [
    ({0: (1,), 1: (2,), 2: (0,)}, [(0, 1, 2)]),
    ({0: (1, 2), 1: (0,), 2: (0,)}, [(0, 1), (0, 2)]),
    ({0: (), 1: (0,)}, []),
    ({0: (1,), 1: (2,), 2: (1,)}, [(1, 2)]),
])
def test_cycle_finder_lists_each_elementary_cycle_once(edges, cycles):
    """Cycles start at their smallest HOSV and are reported once each."""
    assert find_cycles(edges) == cycles


def test_gridlock_between_two_full_bays_names_both_bays_and_caps_the_cycles():
    """HOSVs in two full bays, each wanting the other bay: one clause per bay; the cycle list is capped."""
    from types import SimpleNamespace

    from truss_des.audit.explain import CYCLE_LIMIT, reason, wait_graph

    def wait(hosv, bay, other):
        return SimpleNamespace(hosv=hosv, position=2 + bay, location=3, place=f"bay {bay} (passing)", holding=None,
                               task="return", waiting_for="passage", target=f"bay {1 - bay}", since=12,
                               blocked_by=",".join(map(str, other)))

    def gridlock(left, right):
        return [wait(h, 0, right) for h in left] + [wait(h, 1, left) for h in right]

    text = reason("c", gridlock((0, 1, 2), (3, 4, 5)))
    assert "HOSVs 0–2 cannot get through bay 1 since step 12: it is full with HOSVs 3–5" in text
    assert "HOSVs 3–5 cannot get through bay 0 since step 12: it is full with HOSVs 0–2" in text
    small = wait_graph(gridlock((0, 1, 2), (3, 4, 5)), 45)
    assert len(small.cycles) == 9 + 18 + 12 and not small.cycles_truncated  # 2-, 4- and 6-cycles of K(3,3)
    big = wait_graph(gridlock((0, 1, 2, 3), (4, 5, 6, 7)), 45)
    assert len(big.cycles) == CYCLE_LIMIT and big.cycles_truncated
    assert all(n.in_cycle for n in big.nodes)
