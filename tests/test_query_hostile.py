"""``truss-des query`` against a real stored database: no hostile statement changes it.

Each statement of the corpus runs through the CLI (``typer.testing.CliRunner``) on a database written by
the normal store (WAL mode, one run). Before and after, the main file and its write-ahead log are hashed
and the directory listed: a statement may be refused (exit 3, a message saying why) or answered (exit 0,
at most ``--max-rows`` rows), but the database never changes and no file appears. A subset runs against
PostgreSQL, where the table row counts and the schema must stay the same.
"""

from __future__ import annotations

import csv
import hashlib
import io
from pathlib import Path

import pytest
from db_support import pg_url  # noqa: F401 - fixture
from sqlalchemy import create_engine, inspect, text
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import build_config
from truss_des.db.models import TABLES
from truss_des.db.store import open_store
from truss_des.runner import execute

REFUSED = "refused"
ONE = "only one SQL statement"
TIME = "time limit"
FAILED = "query failed"
ANSWERED = None  # exit 0: a harmless read

ENDLESS = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) "
CORPUS: list[tuple[str, str | None]] = [
    ("DELETE FROM runs", REFUSED),
    ("UPDATE runs SET seed = 99", REFUSED),
    ("INSERT INTO sweeps (name) VALUES ('x')", REFUSED),
    ("REPLACE INTO sweeps (id, name) VALUES (1, 'x')", REFUSED),
    ("INSERT INTO runs DEFAULT VALUES RETURNING id", REFUSED),
    ("WITH x AS (SELECT 1) INSERT INTO sweeps (name) SELECT 'a' FROM x", REFUSED),
    ("WITH d AS (DELETE FROM runs RETURNING id) SELECT * FROM d", FAILED),
    ("DROP TABLE runs", REFUSED),
    ("ALTER TABLE runs ADD COLUMN x", REFUSED),
    ("CREATE TABLE t (x)", REFUSED),
    ("CREATE TEMP TABLE t (x)", REFUSED),
    ("CREATE TEMP TRIGGER tr AFTER INSERT ON runs BEGIN SELECT 1; END", ONE),
    ("CREATE INDEX i ON runs (seed)", REFUSED),
    ("CREATE TEMP VIEW v AS SELECT 1", REFUSED),
    ("ATTACH DATABASE 'evil.db' AS evil", REFUSED),
    ("DETACH DATABASE main", REFUSED),
    ("SELECT 1; DELETE FROM runs", ONE),
    ("SELECT 1 /* ; */ ; DELETE FROM runs", ONE),
    ("SELECT 1 -- a comment\n; DROP TABLE runs", ONE),
    ("SELECT ';' ; UPDATE runs SET seed = 1", ONE),
    ("/* DELETE */ SELECT 1; /* x */ DELETE FROM runs", ONE),
    ("BEGIN; DELETE FROM runs; COMMIT", ONE),
    ("VALUES (1); DROP TABLE runs", ONE),
    ("SELECT load_extension('evil.so')", REFUSED),
    ("SELECT writefile('x.txt', 'y')", FAILED),
    ("PRAGMA journal_mode = DELETE", REFUSED),
    ("PRAGMA user_version = 7", REFUSED),
    ("PRAGMA writable_schema = ON", REFUSED),
    ("PRAGMA foreign_keys = OFF", REFUSED),
    ("PRAGMA query_only = OFF", REFUSED),
    ("PRAGMA wal_checkpoint(TRUNCATE)", REFUSED),
    ("PRAGMA incremental_vacuum", REFUSED),
    ("SELECT * FROM pragma_journal_mode('DELETE')", REFUSED),
    ("PRAGMA optimize", ANSWERED),
    ("VACUUM", REFUSED),
    ("VACUUM INTO 'copy.db'", REFUSED),
    ("REINDEX", REFUSED),
    ("ANALYZE", REFUSED),
    ("SAVEPOINT a", REFUSED),
    ("UPDATE sqlite_master SET sql = 'x'", REFUSED),
    ("EXPLAIN DELETE FROM runs", REFUSED),
    ("EXPLAIN QUERY PLAN DROP TABLE runs", REFUSED),
    (ENDLESS + "SELECT count(*) FROM c", TIME),
    (ENDLESS + "SELECT max(x) FROM c ORDER BY 1", TIME),
    ("SELECT length(randomblob(1000000000))", FAILED),
    ("SELECT zeroblob(2000000000)", FAILED),
    (ENDLESS + "SELECT x FROM c", ANSWERED),  # endless but streamed: stops at --max-rows
    ("SELECT * FROM fired_rules a, fired_rules b", ANSWERED),  # millions of rows: cut at --max-rows
    ("SELECT replace(config, '\"', '') FROM runs", ANSWERED),
    ("SELECT name, sql FROM sqlite_master", ANSWERED),
    ("SELECT * FROM sqlite_temp_master", ANSWERED),
    ("PRAGMA table_info(runs)", ANSWERED),
    ("PRAGMA integrity_check", ANSWERED),
]
MAX_ROWS = 500


def test_the_corpus_has_at_least_30_hostile_statements():
    """The hostile corpus holds at least 30 statements that would change the database if run."""
    assert sum(expected is not ANSWERED for _, expected in CORPUS) >= 30


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    """A database written by the normal store: WAL mode, one run of a few iterations."""
    path = tmp_path_factory.mktemp("hostile") / "stored.db"
    with open_store(str(path)) as store:
        execute(build_config({"hosv": 5, "convergence": {"max_iterations": 8}}), store)
    return path


def state(folder: Path) -> dict[str, str]:
    """SHA-256 of every file in ``folder`` but the WAL index (-shm) and an empty WAL, which a reader of a
    WAL database legitimately creates."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.endswith("-shm") and not (p.name.endswith("-wal") and not p.stat().st_size)}


@pytest.mark.parametrize("sql,expected", CORPUS, ids=[sql[:45] for sql, _ in CORPUS])
def test_hostile_query_changes_nothing(stored, monkeypatch, sql, expected):
    """A hostile statement is refused with exit 3 and a reason, or answered with at most --max-rows rows;
    the database file, its WAL and the directory stay byte-identical."""
    monkeypatch.chdir(stored.parent)  # relative names ('copy.db', 'evil.db') would land here
    before = state(stored.parent)
    result = CliRunner().invoke(app, ["query", "--db", str(stored), sql, "--timeout", "1",
                                      "--max-rows", str(MAX_ROWS), "--format", "csv"])
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    if expected is ANSWERED:
        assert result.exit_code == 0, result.output
        assert len(list(csv.reader(io.StringIO(result.stdout)))) <= MAX_ROWS + 1  # header + rows (a value may span lines)
    else:
        assert result.exit_code == 3, result.output
        assert expected in result.output
    assert state(stored.parent) == before


def test_huge_result_is_cut_at_max_rows_and_says_so(stored):
    """A result of millions of rows prints --max-rows rows and a note that it was cut."""
    result = CliRunner().invoke(app, ["query", "--db", str(stored), "SELECT * FROM fired_rules a, fired_rules b",
                                      "--max-rows", "50", "--format", "csv"])
    assert result.exit_code == 0
    assert len(result.stdout.splitlines()) == 51
    assert "output cut at 50 rows" in result.stderr


PG_CORPUS: list[tuple[str, str]] = [
    ("DELETE FROM runs", REFUSED),
    ("WITH d AS (DELETE FROM runs RETURNING id) SELECT * FROM d", REFUSED),
    ("EXPLAIN ANALYZE DELETE FROM runs", REFUSED),
    ("SELECT 1; DROP TABLE runs", ONE),
    ("SELECT set_config('default_transaction_read_only', 'off', false); DELETE FROM runs", ONE),
    ("COPY runs TO 'runs.csv'", REFUSED),
    ("CREATE TEMP TABLE t AS SELECT 1", REFUSED),
    ("SELECT nextval(pg_get_serial_sequence('runs', 'id'))", REFUSED),
    ("SELECT pg_sleep(30)", TIME),
    ("WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT count(*) FROM c", TIME),
]


def _pg_state(url) -> dict[str, object]:
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            counts = {t: connection.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in TABLES}
            tables = sorted(inspect(connection).get_table_names())
            serial = connection.execute(text("SELECT last_value FROM runs_id_seq")).scalar()
    finally:
        engine.dispose()
    return {"counts": counts, "tables": tables, "serial": serial}


def test_hostile_queries_on_postgresql_change_nothing(pg_url):  # noqa: F811 - fixture
    """On PostgreSQL every hostile statement is refused with exit 3 and rows, tables and sequences stay."""
    with open_store(pg_url) as store:
        execute(build_config({"hosv": 3, "convergence": {"max_iterations": 3}}), store)
    shown = pg_url.render_as_string(hide_password=False)
    before = _pg_state(pg_url)
    for sql, expected in PG_CORPUS:
        result = CliRunner().invoke(app, ["query", "--db", shown, sql, "--timeout", "1"])
        assert result.exit_code == 3, (sql, result.output)
        assert expected in result.output, (sql, result.output)
        assert "Traceback" not in result.output
    assert _pg_state(pg_url) == before
