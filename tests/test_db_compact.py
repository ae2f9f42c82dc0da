"""The compact fired-rule trace (schema revision 0007): the view ``fired_rules`` gives back exactly the rows
of the table it replaced, written fresh or converted by the migration, on SQLite and PostgreSQL.

"Exactly" is checked bit for bit: every double is compared by its IEEE bits (so -0.0 is not 0.0) and by
type (a float never comes back as an int), NULL rule ids stay NULL; booleans compare as 0 and 1.
"""

from __future__ import annotations

import shutil
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest
from db_support import backend_url, migrate_to, pg_url  # noqa: F401 - pg_url is a fixture
from sqlalchemy import create_engine, inspect, text

from truss_des.config import build_config
from truss_des.db import compact, migrate, writer
from truss_des.db.database import Database
from truss_des.db.engine import make_scratch
from truss_des.db.merge import MergeError, broken_references, merge_run
from truss_des.db.store import open_store
from truss_des.db.writer import FIRED_COLUMNS, fired_rows
from truss_des.runner import execute
from truss_des.sim import rules
from truss_des.sim.learner import learn
from truss_des.sim.records import FIRED_FIELDS, STATES, TRACE_FIELDS, expand_states

STORED_0006 = Path(__file__).parent / "data" / "schema_0006.db"  # made by tests/data/make_schema_0006.py
KEY = "run_id, iteration, hosv, order_i"
CONFIGS = [  # both firing modes, clipping on and off (a floor above 0 sends first clips to fired_rules_wide)
    {"hosv": 5, "seed": 1, "learning": {"method": "e"}, "convergence": {"max_iterations": 8}},
    {"hosv": 4, "seed": 2, "learning": {"method": "c"}, "rules": {"firing": "decision_point"},
     "convergence": {"max_iterations": 8}},
    {"hosv": 3, "seed": 3, "learning": {"method": "d", "clip": False, "floor": 0.05},
     "convergence": {"max_iterations": 8}},
]
# firings no code can hold, and the values a trace can only meet at its edges: NULL rule, -0.0, a position
# past the code's range, an order and a gap past theirs, a strength_after of none of the four kinds
EDGE_ROWS = [  # (iteration - 1000, hosv, order_i, sim_time, previous_action, location, beams_remain, connected,
    #             rule_id, action, performed, position, strength_before, delta, strength_after)
    (0, 0, 1, 0, 0, 0, 0, 0, None, 0, True, 0, 0.0, -0.0, 0.0),
    (0, 0, 2, 5, 3, 3, 1, 1, 7, 3, False, 40, 0.25, -0.5, 0.0),
    (1, 1, 1500, 1499, 1, 2, 0, 1, 3, 2, True, 3, 0.5, 0.125, 0.625),
    (1, 1, 1501, 90000, 1, 2, 0, 1, 3, 2, True, 3, 0.5, 0.125, 0.625),
    (2, 2, 1, 0, 2, 1, 1, 0, 300, 1, True, 2, 0.75, 0.5, 0.3),
    (2, 2, 2, 1, 2, 1, 1, 0, 4, 1, True, 2, -0.0, -0.0, -0.0),
]


def exact(rows) -> list[tuple]:
    """Rows with every float as (its type, its bits): equality means bit-for-bit the same values."""
    return [tuple(("float", struct.pack("<d", v).hex()) if isinstance(v, float) else
                  int(v) if isinstance(v, bool) else v for v in row) for row in rows]


def view_rows(url) -> list[tuple]:
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            return exact(connection.execute(text(f"SELECT * FROM fired_rules ORDER BY {KEY}")).all())
    finally:
        engine.dispose()


def simulated_rows(run_ids: list[int]) -> list[tuple]:
    rows = []
    for run_id, data in zip(run_ids, CONFIGS, strict=True):
        records, _ = learn(build_config(data))
        rows += [row for record in records for row in fired_rows(run_id, record)]
    return exact(sorted(rows, key=lambda r: r[:4]))


# -- the encoder -------------------------------------------------------------------------------------

def _columns(rows: list[tuple]) -> tuple[tuple, ...]:
    return tuple(zip(*rows))


def _firing(order: int, hosv: int = 0, position: int = 1, strength: float = 0.5) -> tuple:
    """A firing (the trace's columns) that a code holds: strength_after = before + delta."""
    return (hosv, order, order - 1, 1, 0, 0, 0, 4, 1, True, position, strength, 0.25, strength + 0.25)


def test_four_consecutive_firings_of_an_hosv_share_a_row_and_ids_follow_first_occurrence():
    """Firings 1-4 of HOSV 0 fill one row, 5 and 6 the next (its last two slots NULL), HOSV 1's firing a row of
    its own; the rows come in key order; new strengths get ids 2, 3, ... in the order they are first met."""
    rows = [_firing(k, strength=0.5 if k % 2 else 0.125) for k in range(1, 7)] + [_firing(1, hosv=1, position=9)]
    encoded = compact.encode(7, [(3, _columns(rows))], compact.RunValues())
    table = list(encoded.compact)
    assert [r[:2] for r in table] == [(7, 3)] * 3
    assert [r[2] for r in table] == sorted(r[2] for r in table)  # key order
    by_first = {(r[2] >> compact.ORDER_BITS & 63, r[2] & 1023): r for r in table}  # (hosv, order_i) of code1
    assert sorted(by_first) == [(0, 1), (0, 5), (1, 1)]
    assert [v is None for v in by_first[0, 1][4:]] == [False] * 6
    assert [v is None for v in by_first[0, 5][4:]] == [False, False, True, True, True, True]
    assert [v is None for v in by_first[1, 1][4:]] == [True] * 6
    assert [by_first[0, 1][k] for k in (3, 5, 7, 9)] == [2, 3, 2, 3] and by_first[0, 5][3] == 2
    assert encoded.strengths == [(7, 2, 0.5), (7, 3, 0.125)]
    assert encoded.deltas == [(7, 2, 0.25)]
    assert encoded.wide == []


def test_a_firing_no_code_holds_ends_its_chain():
    """A firing stored wide splits its HOSV's firings: the next one starts a row of its own."""
    rows = [_firing(1), _firing(2), _firing(3, position=40), _firing(4), _firing(5)]
    encoded = compact.encode(1, [(1, _columns(rows))], compact.RunValues())
    assert [(r[2] & 1023, sum(v is not None for v in r[2::2])) for r in encoded.compact] == [(1, 2), (4, 2)]
    assert encoded.wide == [(1, 1, *rows[2])]


@pytest.mark.parametrize("per_row", [2, 3, 4])
def test_rows_regrouped_from_another_layout_equal_rows_written_in_it(per_row):
    """The migrations' regroup gives the rows the encoder writes at that layout, for simulated iterations with
    a few firings no code holds (their HOSV's chain of firings broken in the middle)."""
    records, _ = learn(build_config(CONFIGS[1]))
    blocks = [(record.number, record.fired_columns) for record in records]
    for k in (0, 3):  # a position past its bits, in the middle of an HOSV's firings: stored wide
        number, columns = blocks[k]
        position = list(columns[10])
        position[5 + k] = 40
        blocks[k] = (number, (*columns[:10], tuple(position), *columns[11:]))
    written = {k: list(compact.encode(5, blocks, compact.RunValues(), per_row=k).compact) for k in (2, per_row)}
    assert list(compact.regroup(written[2], 2, per_row)) == written[per_row]
    assert list(compact.regroup(written[per_row], per_row, 2)) == written[2]
    assert len(written[per_row]) < len(written[2]) or per_row == 2
    assert compact.encode(5, blocks, compact.RunValues()).wide  # the chains this test is about


def test_what_no_code_holds_is_stored_wide_and_known_values_keep_their_ids():
    """Out-of-range fields and an unexplained strength_after go to fired_rules_wide, row for row as given."""
    values = compact.RunValues()
    compact.encode(1, [(1, _columns([(0, 1, 0, 0, 0, 0, 0, 1, 0, True, 0, 0.5, 0.5, 1.0)]))], values)
    rows = [(0, 1, 0, 0, 0, 0, 0, 1, 0, True, 40, 0.5, 0.5, 1.0),  # position 40: past 5 bits
            (0, 2, 1, 0, 0, 0, 0, 1, 0, True, 1, 0.5, 0.5, 0.3),  # 0.3 is none of the four kinds
            (0, 3, 2, 0, 0, 0, 0, None, 0, True, 1, 0.5, 0.5, 1.0)]
    encoded = compact.encode(1, [(2, _columns(rows))], values)
    assert encoded.wide == [(1, 2, *rows[0]), (1, 2, *rows[1])]
    assert len(encoded.compact) == 1 and encoded.strengths == [] and encoded.deltas == []


def test_encoding_in_pieces_gives_the_rows_of_one_piece(monkeypatch):
    """The encoder works CHUNK_FIRINGS firings at a time (whole iterations): the same rows in the same order,
    the same wide rows and the same dictionary ids as in one piece."""
    records, _ = learn(build_config(CONFIGS[1]))
    blocks = [(record.number, record.fired_columns) for record in records]
    for k in (0, 5):  # a position past its bits, in the middle of an HOSV's firings: stored wide
        number, columns = blocks[k]
        blocks[k] = (number, (*columns[:10], (*columns[10][:3], 40, *columns[10][4:]), *columns[11:]))
    whole = compact.encode(4, blocks, compact.RunValues())
    monkeypatch.setattr(compact, "CHUNK_FIRINGS", 40)
    assert len(list(compact._chunks(blocks, compact.CHUNK_FIRINGS))) > 3
    pieces = compact.encode(4, blocks, compact.RunValues())
    assert whole.wide and pieces.wide == whole.wide
    assert list(pieces.compact) == list(whole.compact)
    assert (pieces.strengths, pieces.deltas) == (whole.strengths, whole.deltas)


@pytest.mark.parametrize("config", CONFIGS, ids=[str(k) for k in range(len(CONFIGS))])
def test_the_simulations_trace_with_its_state_as_one_index_encodes_as_its_fired_rule_columns(config):
    """IterationRecord.trace (the state as one index) and fired_columns (its four fields, what migration 0007
    gives) encode to the same compact, wide and dictionary rows, a firing no code holds included."""
    records, _ = learn(build_config(config))
    traces = [(record.number, record.trace) for record in records]
    fired = [(record.number, record.fired_columns) for record in records]
    for k, blocks in ((7, traces), (10, fired)):  # a position past its bits, in iteration 3: stored wide
        number, columns = blocks[2]
        blocks[2] = (number, (*columns[:k], (40, *columns[k][1:]), *columns[k + 1:]))
    by_index, by_fields = (compact.encode(3, blocks, compact.RunValues()) for blocks in (traces, fired))
    assert by_index.wide and by_index.wide == by_fields.wide
    assert list(by_index.compact) == list(by_fields.compact)
    assert (by_index.strengths, by_index.deltas) == (by_fields.strengths, by_fields.deltas)


def test_a_state_index_names_the_four_fields_rules_match():
    """records.STATES, by which a trace's state index is split in four, numbers states as the rules do."""
    assert [rules.state_index(*state) for state in STATES] == list(range(len(STATES)))
    assert TRACE_FIELDS[3] == "state" and len(TRACE_FIELDS) == len(FIRED_FIELDS) - 3


def test_rows_are_put_in_key_order_by_one_sort_or_by_two_where_one_key_cannot_hold_both():
    """_key_order sorts by (iteration, key); a single int64 key made of both where they fit, np.lexsort where
    iterations and keys span too much for one."""
    rng = np.random.default_rng(7)
    iteration = np.repeat(np.arange(5, 45), 30)
    key = rng.integers(-(1 << 50), 1 << 50, len(iteration))
    assert compact._key_order(iteration, key).tolist() == np.lexsort((key, iteration)).tolist()
    iteration = np.array([3, 1, 1, 1 << 40, 2])
    key = np.array([5, (1 << 62) - 1, -(1 << 62), 0, 7])
    assert compact._key_order(iteration, key).tolist() == np.lexsort((key, iteration)).tolist() == [2, 1, 4, 0, 3]
    assert compact._key_order(iteration[:0], key[:0]).tolist() == []


# -- fresh runs ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_the_view_gives_back_every_simulated_row_exactly(backend, tmp_path, request):
    """Runs stored at this revision: the view's rows are the simulation's fired rules, bit for bit."""
    url = backend_url(backend, tmp_path, request)
    with open_store(url, batch_rows=500) as store:  # small batches: dictionaries carried across batches
        run_ids = [execute(build_config(data), store).run_id for data in CONFIGS]
    assert view_rows(url) == simulated_rows(run_ids)


def test_runs_stored_in_small_pieces_and_statements_read_the_same(tmp_path, monkeypatch):
    """The encoder's pieces and the writer's statements sent a few at a time change nothing that is stored:
    here pieces of 64 firings, statements of 4 rows, one statement a call."""
    monkeypatch.setattr(compact, "CHUNK_FIRINGS", 64)
    monkeypatch.setattr(writer, "PARAMETERS_PER_STATEMENT", 40)
    monkeypatch.setattr(writer, "STATEMENTS_PER_CALL", 1)
    url = f"sqlite:///{tmp_path / 'pieces.db'}"
    with open_store(url) as store:
        run_ids = [execute(build_config(data), store).run_id for data in CONFIGS]
    assert view_rows(url) == simulated_rows(run_ids)


def test_a_scratch_file_is_written_without_row_checks_and_refused_whole_when_a_row_lacks_its_parent(tmp_path):
    """A sweep worker's scratch store does not check foreign keys row by row; the merge checks the file's
    references once, by distinct keys, and refuses a file with an orphan row before copying anything."""
    part, main = tmp_path / "part.db", tmp_path / "main.db"
    with Database.of(part).connect() as connection:  # what open_store(..., scratch=True) does to its connection
        make_scratch(connection)
        assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 0
    with open_store(part, scratch=True) as store:
        execute(build_config(CONFIGS[2]), store)
    with sqlite3.connect(part) as connection:  # an iteration the file does not have
        connection.execute("INSERT INTO fired_compact (run_id, iteration, code1, before1) VALUES (1, 999, 5, 0)")
    with open_store(main) as store:
        run_id = store.begin_run(build_config(CONFIGS[2]))
    with pytest.raises(MergeError, match=r"fired_compact\(run_id, iteration\) -> iterations\(run_id, number\)"):
        merge_run(Database.of(main), part, run_id)
    with sqlite3.connect(main) as connection:
        assert connection.execute("SELECT count(*) FROM iterations").fetchone() == (0,)
        assert connection.execute("SELECT status FROM runs WHERE id = ?", (run_id,)).fetchone() == ("running",)


def test_broken_references_follow_implied_primary_keys_and_skip_null_keys():
    connection = sqlite3.connect(":memory:")
    connection.executescript("""
        CREATE TABLE parent (a INTEGER, b INTEGER, PRIMARY KEY (a, b));
        CREATE TABLE child (x INTEGER, y INTEGER, FOREIGN KEY (x, y) REFERENCES parent);
        INSERT INTO parent VALUES (1, 2);
        INSERT INTO child VALUES (1, 2), (1, NULL), (NULL, 7);""")
    assert broken_references(connection, "main") == []
    connection.execute("INSERT INTO child VALUES (1, 3)")
    assert broken_references(connection, "main") == ["child(x, y) -> parent(a, b)"]


def test_one_iteration_is_fetched_through_the_key_of_both_tables(tmp_path):
    """A filter on run_id and iteration reaches the primary key of fired_compact and fired_rules_wide."""
    db = tmp_path / "plan.db"
    open_store(db).close()
    with sqlite3.connect(db) as connection:
        plan = " ".join(row[3] for row in connection.execute(
            "EXPLAIN QUERY PLAN SELECT * FROM fired_rules WHERE run_id = 1 AND iteration = 2"))
    assert plan.count("USING PRIMARY KEY (run_id=? AND iteration=?)") == 1 + compact.FIRINGS_PER_ROW, plan
    assert "SCAN" not in plan.replace("SCAN fired_rules", "")


def test_a_run_merged_from_a_worker_file_reads_the_same(tmp_path):
    """merge_run copies the compact tables and dictionaries under the main database's run id."""
    part, main = tmp_path / "part.db", tmp_path / "main.db"
    with open_store(part) as store:
        execute(build_config(CONFIGS[2]), store)
    with open_store(main) as store:
        execute(build_config(CONFIGS[0]), store)
        second = store.begin_run(build_config(CONFIGS[2]))
    merge_run(Database.of(main), part, second)
    with sqlite3.connect(main) as connection:
        for table in ("fired_compact", "strength_values", "delta_values"):
            assert connection.execute(f"SELECT count(*) FROM {table} WHERE run_id = ?", (second,)).fetchone()[0]
    merged = [row for row in view_rows(f"sqlite:///{main}") if row[0] == second]
    alone = [(second, *row[1:]) for row in view_rows(f"sqlite:///{part}")]
    assert merged == alone and merged


# -- the migration ---------------------------------------------------------------------------------------

def _add_edge_rows(connection, run_id: int) -> None:
    """Three extra iterations of ``run_id`` at revision 0006 holding EDGE_ROWS (iteration 1000 + k)."""
    for k in range(3):
        connection.execute(text("INSERT INTO iterations (run_id, number, outcome, steps, fired_count, beams_placed, "
                                "vertices_connected, simpy_events) VALUES (:r, :n, 'deadlock', 1, 2, 0, 0, 0)"),
                           {"r": run_id, "n": 1000 + k})
    marks = ", ".join(f":c{k}" for k in range(len(FIRED_COLUMNS)))
    for offset, *rest in EDGE_ROWS:
        row = (run_id, 1000 + offset, *rest)
        connection.execute(text(f"INSERT INTO fired_rules ({', '.join(FIRED_COLUMNS)}) VALUES ({marks})"),
                           {f"c{k}": value for k, value in enumerate(row)})


def _old_table_rows(url) -> list[tuple]:
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            assert "fired_rules" in inspect(connection).get_table_names()
            return exact(connection.execute(text(f"SELECT * FROM fired_rules ORDER BY {KEY}")).all())
    finally:
        engine.dispose()


def _round_trip(url) -> None:
    """At 0006 with rows: upgrade, the view equals the old table; downgrade, the table is back, the same."""
    before = _old_table_rows(url)
    assert before and any(row[9] is None for row in before)
    migrate_to(url, "head")
    assert view_rows(url) == before
    engine = create_engine(url)
    with engine.connect() as connection:
        names = inspect(connection)
        assert "fired_rules" in names.get_view_names() and "fired_rules" not in names.get_table_names()
        wide = connection.execute(text("SELECT count(*) FROM fired_rules_wide")).scalar_one()
        assert 0 < wide < len(before) / 10  # the edge rows (and first clips to the floor), not the trace
        for view in ("rule_usage", "firing_candidates", "deadlock_penalty", "rule_saturation"):
            connection.execute(text(f"SELECT count(*) FROM {view}")).scalar_one()
    engine.dispose()
    migrate_to(url, "0006", down=True)
    assert _old_table_rows(url) == before
    migrate_to(url, "head")
    assert view_rows(url) == before


def _stored_0006_with_edge_rows(tmp_path) -> tuple[Path, str]:
    """A copy of the stored revision-0006 file (three real runs, both firing modes) with EDGE_ROWS added."""
    db = tmp_path / "old.db"
    shutil.copy(STORED_0006, db)
    url = f"sqlite:///{db}"
    engine = create_engine(url)
    with engine.begin() as connection:
        assert migrate.current(connection) == "0006"
        _add_edge_rows(connection, 1)  # firings stored wide between compact ones
    engine.dispose()
    return db, url


def test_the_migration_converts_a_stored_0006_file_and_back(tmp_path):
    """The stored revision-0006 file (three real runs, both firing modes) plus edge rows, on SQLite."""
    _, url = _stored_0006_with_edge_rows(tmp_path)
    _round_trip(url)


def test_the_migration_converts_the_stored_rows_on_postgresql(pg_url):  # noqa: F811 - fixture
    """The same rows copied into a PostgreSQL database at revision 0006 (where -0.0 is kept as such)."""
    migrate_to(pg_url, "0006")
    source = sqlite3.connect(STORED_0006)
    runs = [r[0] for r in source.execute("SELECT id FROM runs ORDER BY id")]
    engine = create_engine(pg_url)
    with engine.begin() as connection:
        for run_id in runs:
            connection.execute(text(
                "INSERT INTO runs (id, status, method, hosv, seed, r, g, firing, rule_set, deadlock_period, "
                "max_steps, max_iterations, triangles, bay_capacity, config, config_fingerprint, package_version, "
                "started_at) VALUES (:id, 'complete', 'e', 5, 0, 1, 0.5, 'every_step', 'paper', 20, 500, 500, 6, "
                "3, '{}', 'x', 'x', '2026-01-01')"), {"id": run_id})
        for table, columns in (("iterations", "run_id, number, outcome, steps, fired_count, beams_placed, "
                                              "vertices_connected, simpy_events"),
                               ("fired_rules", ", ".join(FIRED_COLUMNS))):
            names = columns.split(", ")
            rows = source.execute(f"SELECT {columns} FROM {table}").fetchall()
            if table == "fired_rules":  # SQLite keeps booleans as 0/1
                at = names.index("performed")
                rows = [row[:at] + (bool(row[at]),) + row[at + 1:] for row in rows]
            marks = ", ".join(f":{n}" for n in names)
            connection.execute(text(f"INSERT INTO {table} ({columns}) VALUES ({marks})"),
                               [dict(zip(names, row)) for row in rows])
        _add_edge_rows(connection, runs[0])
    engine.dispose()
    source.close()
    assert any(row[13:] == (("float", struct.pack("<d", -0.0).hex()),) * 3 for row in _old_table_rows(pg_url))
    _round_trip(pg_url)


def test_revision_0011_regroups_four_firings_a_row_and_back_to_the_same_rows(tmp_path):
    """0010 -> 0011 halves fired_compact's rows, the view unchanged; 0011 -> 0010 gives back 0010's rows exactly."""
    db, url = _stored_0006_with_edge_rows(tmp_path)
    migrate_to(url, "0010")
    columns = ", ".join(compact.compact_columns(2))
    two_a_row = f"SELECT {columns} FROM fired_compact ORDER BY run_id, iteration, code1"
    with sqlite3.connect(db) as connection:
        at_0010 = connection.execute(two_a_row).fetchall()
    trace = view_rows(url)
    migrate_to(url, "0011")
    assert view_rows(url) == trace
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT count(*) FROM fired_compact").fetchone()[0] < 0.6 * len(at_0010)
        assert connection.execute("SELECT count(*) FROM fired_compact WHERE code4 IS NOT NULL").fetchone()[0]
    migrate_to(url, "0010", down=True)
    with sqlite3.connect(db) as connection:
        assert [row[1] for row in connection.execute("PRAGMA table_info(fired_compact)")] == columns.split(", ")
        assert connection.execute(two_a_row).fetchall() == at_0010
    assert view_rows(url) == trace


def test_the_encoder_refuses_columns_of_neither_form_and_a_state_index_names_no_other_state():
    """A call mixing the trace's form with FiredRule's (or of another width) is refused, not misread; a
    state index outside STATES is refused when it is split (a negative one would name the last state)."""
    records, _ = learn(build_config(CONFIGS[0]))
    mixed = [(records[0].number, records[0].trace), (records[1].number, records[1].fired_columns)]
    for blocks in (mixed, [(1, records[0].trace[:10])]):
        with pytest.raises(ValueError, match="fired-rule columns: 11 .* or 14"):
            compact.encode(1, blocks, compact.RunValues())
    trace = records[0].trace
    for bad in (-1, len(STATES)):
        with pytest.raises(ValueError, match="state index must be in 0..63"):
            expand_states((*trace[:3], (bad, *trace[3][1:]), *trace[4:]))
