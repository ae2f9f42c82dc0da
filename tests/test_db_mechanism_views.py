"""The mechanism views (migration 0006) against the same numbers computed in Python from the records.

A real run is stored in a real SQLite file and a PostgreSQL schema; each view's rows must equal what the
simulation's own records and matching tables say: the candidates of every firing (``Agent.table``), the
penalty of every deadlocked iteration and its share on real choices, the rules fired at the bounds, the
frozen runs.
"""

from __future__ import annotations

import math
from collections import defaultdict

import pytest
from db_support import pg_schema_url
from sqlalchemy import create_engine, text

from truss_des.config import build_config
from truss_des.db.store import open_store
from truss_des.runner import execute
from truss_des.sim.records import Outcome
from truss_des.sim.rules import load_rule_set, state_index

# method (c) on seven HOSVs: deadlocks and completions (iterations 2, 9, 12) within 12 iterations
CONFIG = {"hosv": 7, "seed": 0, "learning": {"method": "c"}, "convergence": {"max_iterations": 12}}
# an absorbing team: 'stay' with method (a) freezes within a few iterations
FROZEN = {"hosv": 5, "seed": 1, "learning": {"method": "a", "zero_strength": "stay"},
          "convergence": {"max_iterations": 60}}


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'views.db'}"
        return
    yield from pg_schema_url()


def _stored(url):
    records = []
    with open_store(url) as store:
        result = execute(build_config(CONFIG), store, on_iteration=lambda record, run: records.append(record))
        frozen = execute(build_config(FROZEN), store)
    return result, frozen, records


def _query(url, sql):
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            return [tuple(row) for row in connection.execute(text(sql))]
    finally:
        engine.dispose()


def test_every_firing_counts_the_rules_matching_its_state(url):
    result, _, records = _stored(url)
    table = load_rule_set("paper").matching_table()
    expected = sorted((r.number, f.hosv, f.order, len(table[state_index(*f.state.as_tuple())]))
                      for r in records for f in r.fired)
    got = sorted(_query(url, f"SELECT iteration, hosv, order_i, candidates FROM firing_candidates "
                             f"WHERE run_id = {result.run_id}"))
    assert got == expected
    assert {c for *_, c in got} >= {1, 2}  # both routine firings and real choices occur


def test_deadlock_penalty_and_its_share_on_real_choices(url):
    result, _, records = _stored(url)
    table = load_rule_set("paper").matching_table()
    expected = {}
    for record in records:
        if record.outcome is not Outcome.DEADLOCK:
            continue
        penalised = [f for f in record.fired if f.rule_id is not None and f.delta < 0]
        on_choices = [f for f in penalised if len(table[state_index(*f.state.as_tuple())]) > 1]
        penalty = sum(-f.delta for f in penalised)
        expected[record.number] = (len(penalised), penalty, sum(-f.delta for f in on_choices),
                                   sum(f.strength_before - f.strength_after for f in penalised))
    rows = _query(url, "SELECT iteration, penalised_firings, penalty, penalty_on_choices, share_on_choices, "
                       f"strength_lost FROM deadlock_penalty WHERE run_id = {result.run_id}")
    assert expected and {row[0] for row in rows} == set(expected)
    for iteration, count, penalty, on_choices, share, lost in rows:
        want = expected[iteration]
        assert count == want[0]
        assert math.isclose(penalty, want[1]) and math.isclose(on_choices, want[2], abs_tol=1e-12)
        assert math.isclose(share, want[2] / want[1], abs_tol=1e-12) and math.isclose(lost, want[3])
    assert any(share < 0.5 for *_, share, _ in rows)  # method (c): most of it lands on routine stays


def test_rule_saturation_counts_the_rules_fired_ending_at_the_bounds(url):
    result, _, records = _stored(url)
    expected = {}
    for record in records:
        last = {}
        for f in record.fired:
            if f.rule_id is not None:
                last[(f.hosv, f.rule_id)] = f.strength_after
        per_hosv = defaultdict(lambda: [0, 0, 0])
        for (hosv, _), strength in last.items():
            counts = per_hosv[hosv]
            counts[0] += 1
            counts[1] += strength <= 0
            counts[2] += strength >= 1
        expected.update({(record.number, hosv): tuple(c) for hosv, c in per_hosv.items()})
    rows = _query(url, "SELECT iteration, hosv, rules_fired, at_zero, at_one FROM rule_saturation "
                       f"WHERE run_id = {result.run_id}")
    assert {(i, h): (n, z, o) for i, h, n, z, o in rows} == expected
    assert any(o > 0 for *_, o in rows) and any(z > 0 for *_, z, _ in rows)


def test_frozen_runs_lists_exactly_the_runs_that_froze(url):
    result, frozen, _ = _stored(url)
    assert frozen.summary.frozen_at is not None and result.summary.frozen_at is None
    rows = _query(url, "SELECT run_id, frozen_at, iterations FROM frozen_runs")
    assert rows == [(frozen.run_id, frozen.summary.frozen_at, frozen.summary.iterations)]
