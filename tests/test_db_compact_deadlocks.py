"""The compact deadlock records (schema revision 0010): the views ``deadlocks`` and ``deadlock_waits`` give
back exactly the rows of the tables they replaced, written fresh or converted by the migration, on SQLite
and PostgreSQL; what no compact row can hold is kept whole in the wide tables."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest
from db_support import backend_url, migrate_to, pg_url  # noqa: F401 - pg_url is a fixture
from sqlalchemy import create_engine, inspect, text

from truss_des import vocabulary
from truss_des.config import build_config
from truss_des.db import compact_deadlocks as cd
from truss_des.db.database import Database
from truss_des.db.merge import merge_run
from truss_des.db.store import delete_run, open_store
from truss_des.db.writer import deadlock_rows
from truss_des.runner import execute
from truss_des.sim.learner import learn

STORED_0006 = Path(__file__).parent / "data" / "schema_0006.db"  # made by tests/data/make_schema_0006.py
HEAD_KEY, WAIT_KEY = "run_id, iteration", "run_id, iteration, hosv"
CONFIGS = [  # deadlocks of kinds a-other, a fault in force (waits' fault column), and a team too big for a row
    {"hosv": 7, "seed": 1, "learning": {"method": "e"}, "convergence": {"max_iterations": 40}},
    {"hosv": 5, "seed": 2, "learning": {"method": "a"}, "rules": {"firing": "decision_point"},
     "convergence": {"max_iterations": 30},
     "faults": {"events": [{"hosv": 2, "iteration": 3, "step": 4, "mode": "stop"}]}},
    {"hosv": 11, "seed": 3, "learning": {"method": "c"}, "convergence": {"max_iterations": 6}},
]


def _wait(hosv: int, **changes) -> tuple:
    row = dict(run_id=1, iteration=4, hosv=hosv, position=3, location=2, place="vertex 1", holding=None,
               task="connect vertex 1", waiting_for="beams", target="beams 3", since=7, blocked_by="2", fault=None)
    row.update(changes)
    return tuple(row[c] for c in cd.WAIT_COLUMNS)


def _head(reason: str = "HOSV 0 waits for beams (beams 3) since step 7; HOSV 1 waits for beams (beams 3) since step 7",
          **changes) -> tuple:
    row = dict(run_id=1, iteration=4, time=27, kind="other", detected_by=0, reason=reason, subkind="late_arrival")
    row.update(changes)
    return tuple(row[c] for c in cd.HEAD_COLUMNS)


def rows(url, relation: str, key: str, where: str = "") -> list[tuple]:
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            return [tuple(r) for r in connection.execute(text(f"SELECT * FROM {relation} {where} ORDER BY {key}"))]
    finally:
        engine.dispose()


def simulated(run_ids: list[int]) -> tuple[list[tuple], list[tuple]]:
    heads, waits = [], []
    for run_id, data in zip(run_ids, CONFIGS, strict=True):
        records, _ = learn(build_config(data))
        for record in records:
            h, w = deadlock_rows(run_id, record)
            heads += h
            waits += w
    return sorted(heads), sorted(waits)


# -- the encoder -------------------------------------------------------------------------------------

def test_a_deadlock_is_one_row_of_codes_and_texts_get_ids_in_first_seen_order():
    texts = cd.RunTexts()
    waits = [_wait(0), _wait(1, holding=-1, since=None, waiting_for=None, target=None, blocked_by=None, fault="stop")]
    out = cd.encode([_head()], waits, lambda run: texts)
    assert out.wide_heads == [] and out.wide_waits == []
    # local ids count per field from 1; id = local * 8 + tag
    assert out.texts == [(1, 1 * 8 + cd.PLACE, "vertex 1"), (1, 1 * 8 + cd.TASK, "connect vertex 1"),
                         (1, 1 * 8 + cd.TARGET, "beams 3"), (1, 1 * 8 + cd.BLOCKED_BY, "2"),
                         (1, 1 * 8 + cd.CLAUSE, "HOSV 0 waits for beams (beams 3) since step 7"),
                         (1, 2 * 8 + cd.CLAUSE, "HOSV 1 waits for beams (beams 3) since step 7")]
    first = 2 | 2 << 2 | 0 << 4 | 3 << 7 | 0 << 14 | 8 << 21 | 1 << 35 | 1 << 41 | 1 << 47 | 1 << 54
    second = 2 | 0 << 2 | 1 << 4 | 3 << 7 | 1 << 14 | 0 << 21 | 1 << 35 | 1 << 41 | 0 << 47 | 0 << 54
    subkind = cd.SUBKINDS.index("late_arrival") + 1
    assert out.snapshots == [(1, 4, 27, cd.KINDS.index("other"), 0, subkind, first, second, *[None] * 8,
                              1, 2, *[None] * 8)]
    # a second deadlock reuses the run's ids and adds only what is new
    again = cd.encode([_head(iteration=5, reason="x")], [_wait(0, iteration=5, place="JEM")], lambda run: texts)
    assert again.texts == [(1, 2 * 8 + cd.PLACE, "JEM"), (1, 3 * 8 + cd.CLAUSE, "x")]


@pytest.mark.parametrize("head, waits", [
    (_head(), [_wait(k) for k in range(cd.SLOTS + 1)]),  # more HOSVs than columns
    (_head(reason="; ".join(["c"] * (cd.CLAUSES + 1))), [_wait(0)]),  # more clauses than columns
    (_head(), [_wait(0, holding=200)]),  # a beam id past its bits
    (_head(), [_wait(0, since=1 << cd.SINCE_BITS)]),  # a step past its bits
    (_head(), [_wait(0, waiting_for="coffee")]),  # a word no vocabulary has
    (_head(subkind="new_pattern"), [_wait(0)]),
    (_head(), [_wait(1)]),  # HOSVs not numbered from 0
    (_head(time=2.5), [_wait(0)]),  # a value that would not come back as it was
    (_head(), [_wait(0, place="x" * 65)]),  # longer than the column allowed: the database must judge it
])
def test_what_no_row_holds_is_stored_wide_whole_and_its_texts_are_not_kept(head, waits):
    texts = cd.RunTexts()
    out = cd.encode([head], waits, lambda run: texts)
    assert out.snapshots == [] and out.texts == [] and texts.size == 0
    assert out.wide_heads == [head] and out.wide_waits == waits


def test_a_repeated_wait_reuses_its_code_but_only_for_the_same_types():
    """The code cache gives a repeated wait its code; a float equal to a cached int is not taken for it."""
    texts = cd.RunTexts()
    first = cd.encode([_head()], [_wait(0)], lambda run: texts)
    again = cd.encode([_head(iteration=5)], [_wait(0, iteration=5)], lambda run: texts)
    assert again.snapshots[0][6] == first.snapshots[0][6] and again.texts == []
    floated = cd.encode([_head(iteration=6)], [_wait(0, iteration=6, position=3.0)], lambda run: texts)
    assert floated.snapshots == [] and len(floated.wide_waits) == 1


def test_a_deadlock_made_of_what_the_run_stored_is_looked_up_to_the_row_encoding_gives():
    """known_row, the look-up of a deadlock whose waits and clauses the run has stored, gives snapshot_row's
    row; a wait whose numbers only equal an int, or a head no row holds, is not looked up (and goes wide)."""
    texts = cd.RunTexts()
    first = cd.encode([_head()], [_wait(0), _wait(1, holding=3)], lambda run: texts)
    head, waits = _head(iteration=5), [_wait(0, iteration=5), _wait(1, iteration=5, holding=3)]
    looked_up = cd.known_row(head, waits, texts)
    assert looked_up is not None and looked_up == cd.snapshot_row(head, waits, cd._Pending(texts))
    assert looked_up[6:8] == first.snapshots[0][6:8] and looked_up[:2] == (1, 5)
    for changed in ({"holding": 3.0}, {"since": True}, {"position": 3.0}):
        odd = [waits[0], _wait(1, iteration=5, **{"holding": 3, **changed})]
        assert cd.known_row(head, odd, texts) is None
        out = cd.encode([head], odd, lambda run: texts)
        assert out.snapshots == [] and out.wide_waits == odd
    for changed in ({"time": 2.5}, {"kind": ["a"]}, {"subkind": "new_pattern"}, {"reason": "a clause never seen"}):
        assert cd.known_row(_head(iteration=5, **changed), waits, texts) is None
    unhashable = [_wait(0, iteration=5, place=["x"]), _wait(2, iteration=5)]  # and HOSVs not numbered 0, 1
    assert cd.known_row(head, unhashable, texts) is None
    out = cd.encode([head], unhashable, lambda run: texts)
    assert out.snapshots == [] and out.wide_waits == unhashable


def test_a_wait_without_its_deadlock_is_an_error():
    with pytest.raises(ValueError, match="waits without their deadlock"):
        cd.encode([_head(iteration=5)], [_wait(0)], lambda run: cd.RunTexts())


def test_too_many_distinct_places_in_a_run_send_the_rest_wide():
    texts = cd.RunTexts()
    limit = 1 << cd.PLACE_BITS
    heads = [_head(iteration=i, reason="r") for i in range(limit + 1)]
    waits = [_wait(0, iteration=i, place=f"place {i}") for i in range(limit + 1)]
    out = cd.encode(heads, waits, lambda run: texts)
    assert len(out.snapshots) == limit - 1 and [h[1] for h in out.wide_heads] == [limit - 1, limit]


def test_the_frozen_vocabularies_are_the_models():
    """The views decode the codes with the lists of revision 0010; a change of the vocabulary needs a migration
    that recreates the views (until then its new words are stored wide, losslessly)."""
    assert cd.KINDS == vocabulary.DEADLOCK_KINDS
    assert cd.SUBKINDS == tuple(s.value for s in vocabulary.DeadlockSubkind)
    assert cd.WAITING_FOR == tuple(w.value for w in vocabulary.WaitingFor)
    assert cd.FAULTS == vocabulary.FAULT_MODES


# -- fresh runs ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_the_views_give_back_every_simulated_deadlock_exactly(backend, tmp_path, request):
    """Runs stored at this revision: the views' rows are the simulation's deadlock records, value for value
    and type for type; the 11-HOSV run's deadlocks are in the wide tables, the others compact."""
    url = backend_url(backend, tmp_path, request)
    with open_store(url, batch_rows=300) as store:  # small batches: the run's texts carried across batches
        run_ids = [execute(build_config(data), store).run_id for data in CONFIGS]
    heads, waits = simulated(run_ids)
    assert any(w[-1] == "stop" for w in waits) and {h[3] for h in heads} >= {"other", "c"}
    stored_heads, stored_waits = rows(url, "deadlocks", HEAD_KEY), rows(url, "deadlock_waits", WAIT_KEY)
    assert stored_heads == heads and stored_waits == waits
    assert [tuple(map(type, r)) for r in stored_waits] == [tuple(map(type, r)) for r in waits]
    wide = {r[0] for r in rows(url, "deadlocks_wide", HEAD_KEY)}
    compact = {r[0] for r in rows(url, "deadlock_snapshots", HEAD_KEY)}
    assert wide == {run_ids[2]} and compact == set(run_ids[:2])


def test_one_deadlock_is_fetched_through_the_key_of_every_table(tmp_path):
    """A filter on run_id and iteration reaches the primary key of the snapshots, the wide tables and the texts."""
    db = tmp_path / "plan.db"
    open_store(db).close()
    with sqlite3.connect(db) as connection:
        for view in ("deadlocks", "deadlock_waits"):
            plan = " ".join(row[3] for row in connection.execute(
                f"EXPLAIN QUERY PLAN SELECT * FROM {view} WHERE run_id = 1 AND iteration = 2"))
            assert "SCAN" not in plan.replace(f"SCAN {view}", ""), plan
            assert plan.count("USING PRIMARY KEY (run_id=? AND iteration=?)") == (2 if view == "deadlocks" else 11)


def test_a_run_merged_from_a_worker_file_reads_the_same_and_deletes_whole(tmp_path):
    """merge_run copies snapshots and texts under the main database's run id; delete_run removes them."""
    part, main = tmp_path / "part.db", tmp_path / "main.db"
    with open_store(part) as store:
        execute(build_config(CONFIGS[1]), store)
    with open_store(main) as store:
        execute(build_config(CONFIGS[0]), store)
        second = store.begin_run(build_config(CONFIGS[1]))
    merge_run(Database.of(main), part, second)
    for relation, key in (("deadlocks", HEAD_KEY), ("deadlock_waits", WAIT_KEY)):
        merged = rows(f"sqlite:///{main}", relation, key, f"WHERE run_id = {second}")
        assert merged and merged == [(second, *r[1:]) for r in rows(f"sqlite:///{part}", relation, key)]
    engine = create_engine(f"sqlite:///{main}")
    with engine.begin() as connection:
        delete_run(connection, second)
    with engine.connect() as connection:
        for table in ("deadlock_snapshots", "deadlock_texts", "deadlocks", "deadlock_waits"):
            assert connection.execute(text(f"SELECT count(*) FROM {table} WHERE run_id = {second}")).scalar() == 0
        assert connection.execute(text("SELECT count(*) FROM deadlock_snapshots")).scalar() > 0
    engine.dispose()


# -- the migration ---------------------------------------------------------------------------------------

def _add_edge_deadlocks(connection, run_id: int) -> None:
    """Two deadlocks at revision 0009 that no row holds (eleven HOSVs; a word outside the vocabulary)."""
    for number, waits in ((2000, [_wait(k) for k in range(11)]), (2001, [_wait(0, waiting_for="coffee")])):
        connection.execute(text("INSERT INTO iterations (run_id, number, outcome, steps, fired_count, beams_placed, "
                                "vertices_connected, simpy_events) VALUES (:r, :n, 'deadlock', 1, 0, 0, 0, 0)"),
                           {"r": run_id, "n": number})
        for table, columns, values in (("deadlocks", cd.HEAD_COLUMNS, [_head(iteration=number)]),
                                       ("deadlock_waits", cd.WAIT_COLUMNS, waits)):
            marks = ", ".join(f":{c}" for c in columns)
            for value in values:
                row = dict(zip(columns, value), run_id=run_id, iteration=number)
                connection.execute(text(f"INSERT INTO {table} ({', '.join(columns)}) VALUES ({marks})"), row)


def _old_rows(url) -> tuple[list[tuple], list[tuple]]:
    engine = create_engine(url)
    with engine.connect() as connection:
        assert {"deadlocks", "deadlock_waits"} <= set(inspect(connection).get_table_names())
    engine.dispose()
    return rows(url, "deadlocks", HEAD_KEY), rows(url, "deadlock_waits", WAIT_KEY)


def _round_trip(url) -> None:
    """At 0009 with rows: upgrade, the views equal the old tables; downgrade, the tables are back, the same."""
    before = _old_rows(url)
    assert len(before[0]) > 10 and len(before[1]) > 50
    migrate_to(url, "head")
    assert (rows(url, "deadlocks", HEAD_KEY), rows(url, "deadlock_waits", WAIT_KEY)) == before
    engine = create_engine(url)
    with engine.connect() as connection:
        names = inspect(connection)
        assert {"deadlocks", "deadlock_waits"} <= set(names.get_view_names())
        assert not {"deadlocks", "deadlock_waits"} & set(names.get_table_names())
        assert connection.execute(text("SELECT count(*) FROM deadlocks_wide")).scalar_one() == 2
        assert connection.execute(text("SELECT count(*) FROM deadlock_waits_wide")).scalar_one() == 12
        connection.execute(text("SELECT count(*) FROM deadlock_kinds")).scalar_one()
    engine.dispose()
    migrate_to(url, "0009", down=True)
    assert _old_rows(url) == before
    migrate_to(url, "head")
    assert (rows(url, "deadlocks", HEAD_KEY), rows(url, "deadlock_waits", WAIT_KEY)) == before


def test_the_migration_converts_a_stored_file_and_back(tmp_path):
    """The stored revision-0006 file (three real runs) brought to 0009, plus edge deadlocks, on SQLite."""
    db = tmp_path / "old.db"
    shutil.copy(STORED_0006, db)
    url = f"sqlite:///{db}"
    migrate_to(url, "0009")
    engine = create_engine(url)
    with engine.begin() as connection:
        _add_edge_deadlocks(connection, 1)
    engine.dispose()
    _round_trip(url)


def test_the_migration_converts_the_stored_rows_on_postgresql(pg_url, tmp_path):  # noqa: F811 - fixture
    """The same deadlocks copied into a PostgreSQL database at revision 0009."""
    db = tmp_path / "old.db"
    shutil.copy(STORED_0006, db)
    migrate_to(f"sqlite:///{db}", "0009")
    migrate_to(pg_url, "0009")
    source = sqlite3.connect(db)
    engine = create_engine(pg_url)
    with engine.begin() as connection:
        for run_id, in source.execute("SELECT id FROM runs ORDER BY id").fetchall():
            connection.execute(text(
                "INSERT INTO runs (id, status, method, hosv, seed, r, g, firing, rule_set, deadlock_period, "
                "max_steps, max_iterations, triangles, bay_capacity, config, config_fingerprint, package_version, "
                "started_at) VALUES (:id, 'complete', 'e', 5, 0, 1, 0.5, 'every_step', 'paper', 20, 500, 500, 6, "
                "3, '{}', 'x', 'x', '2026-01-01')"), {"id": run_id})
        for table, columns in (("iterations", ("run_id", "number", "outcome", "steps", "fired_count", "beams_placed",
                                               "vertices_connected", "simpy_events")),
                               ("deadlocks", cd.HEAD_COLUMNS), ("deadlock_waits", cd.WAIT_COLUMNS)):
            found = source.execute(f"SELECT {', '.join(columns)} FROM {table}").fetchall()
            marks = ", ".join(f":{c}" for c in columns)
            connection.execute(text(f"INSERT INTO {table} ({', '.join(columns)}) VALUES ({marks})"),
                               [dict(zip(columns, row)) for row in found])
        _add_edge_deadlocks(connection, 1)
    engine.dispose()
    source.close()
    _round_trip(pg_url)
