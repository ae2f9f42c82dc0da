"""`truss-des query` and `db`: read-only SQL (writes, ATTACH, PRAGMA writes and injections refused,
runaway queries stopped, the file byte-for-byte unchanged), output formats, and failures that exit
with code 3 and no traceback."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import shutil
from pathlib import Path

import pytest
from db_support import small_config
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.db.query import QueryError, run_query
from truss_des.db.store import open_store
from truss_des.runner import execute

runner = CliRunner()
REV1 = Path(__file__).parent / "data" / "schema_0001.db"


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("query") / "q.db"
    with open_store(db) as store:
        execute(small_config(), store)
    return db


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


REFUSED = [
    "INSERT INTO sweeps (name) VALUES ('x')",
    "UPDATE runs SET hosv = 1",
    "DELETE FROM fired_rules",
    "DROP TABLE runs",
    "ATTACH DATABASE 'other.db' AS other",
    "PRAGMA journal_mode = DELETE",
    "PRAGMA user_version = 7",
    "SELECT 1; DROP TABLE runs",
    "SELECT 1; -- comment\n DELETE FROM runs",
    "WITH doomed AS (SELECT id FROM runs) DELETE FROM runs WHERE id IN (SELECT id FROM doomed)",
    "CREATE TEMP TABLE scratch (x)",
    "VACUUM INTO 'copy.db'",
    "REPLACE INTO runs (id) VALUES (1)",
]


@pytest.mark.parametrize("sql", REFUSED)
def test_writes_attach_pragma_writes_and_injections_are_refused_and_the_file_is_unchanged(stored, sql):
    """Each statement that could change anything is refused and the database file is byte for byte the same."""
    before = sha(stored)
    with pytest.raises(QueryError, match="refused|one SQL statement|read-only"):
        run_query(stored, sql)
    assert sha(stored) == before


def test_an_endless_recursive_cte_is_stopped_by_the_time_limit(stored):
    """A runaway query ends with a time-limit error shortly after the limit."""
    before = sha(stored)
    with pytest.raises(QueryError, match="time limit of 0.3 s"):
        run_query(stored, "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT COUNT(*) FROM c",
                  timeout=0.3)
    assert sha(stored) == before


def test_reading_queries_and_named_parameters_work(stored):
    """SELECT with :name parameters, views, a string containing ';' and PRAGMA reads are allowed."""
    result = run_query(stored, "SELECT COUNT(*) FROM iterations WHERE run_id = :run AND outcome = :outcome",
                       {"run": 1, "outcome": "deadlock"})
    assert result.columns == ["COUNT(*)"] and result.rows[0][0] > 0
    assert run_query(stored, "SELECT 'a; b' AS text;").rows == [("a; b",)]
    assert run_query(stored, "PRAGMA table_info(fired_rules)").rows
    assert run_query(stored, "SELECT * FROM learning_curve WHERE run_id = 1").rows


def test_cli_query_prints_table_csv_and_json(stored):
    """The three output formats carry the same rows."""
    sql = "SELECT number, outcome, steps FROM iterations WHERE run_id = :run ORDER BY number LIMIT 3"
    table = runner.invoke(app, ["query", "--db", str(stored), sql, "-p", "run", "1"])
    assert table.exit_code == 0, table.output
    assert "outcome" in table.output and "(3 rows)" in table.output
    as_csv = runner.invoke(app, ["query", "--db", str(stored), sql, "-p", "run", "1", "--format", "csv"])
    parsed = list(csv.reader(io.StringIO(as_csv.output)))
    assert parsed[0] == ["number", "outcome", "steps"] and len(parsed) == 4
    as_json = runner.invoke(app, ["query", "--db", str(stored), sql, "--param", "run", "1", "-f", "json"])
    records = json.loads(as_json.output)
    assert [r["number"] for r in records] == [1, 2, 3]
    assert [r["outcome"] for r in records] == [row[1] for row in parsed[1:]]


@pytest.mark.parametrize("args, message", [
    (["query", "--db", "{db}", "DELETE FROM runs"], "refused"),
    (["query", "--db", "{missing}", "SELECT 1"], "no database"),
    (["query", "--db", "{db}", "SELECT * FROM no_such_table"], "no such table"),
    (["query", "--db", "{db}", "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x+1 FROM c) SELECT COUNT(*) FROM c",
      "--timeout", "0.2"], "time limit"),
    (["db", "upgrade", "--db", "{text}"], "not a SQLite database"),
    (["db", "current", "--db", "{missing}"], "no database"),
    (["run", "--db", "{nodir}", "-q", "--set", "convergence.max_iterations=2"], "does not exist"),
    (["run", "--db", "{dir}", "-q", "--set", "convergence.max_iterations=2"], "is a directory"),
    (["query", "--db", "postgresql://postgres:s3cr3tpw@127.0.0.1:1/test", "SELECT 1"], "cannot connect"),
])
def test_cli_database_failures_exit_3_with_a_message_and_no_traceback(stored, tmp_path, args, message):
    """Every database failure is one error line and exit code 3."""
    text = tmp_path / "text.db"
    text.write_text("not a database")
    values = {"db": str(stored), "missing": str(tmp_path / "missing.db"), "text": str(text),
              "nodir": str(tmp_path / "nowhere" / "x.db"), "dir": str(tmp_path)}
    result = runner.invoke(app, [a.format(**values) for a in args])
    assert result.exit_code == 3, result.output
    assert message in result.output
    assert "Traceback" not in result.output and "s3cr3tpw" not in result.output


def test_cli_db_upgrade_migrates_an_old_database_and_current_reports_it(tmp_path):
    """`db upgrade` on the stored first-revision file moves it to head; `db current` then says current."""
    db = tmp_path / "old.db"
    shutil.copy(REV1, db)
    old = runner.invoke(app, ["db", "current", "--db", str(db)])
    assert old.exit_code == 0 and "truss-des db upgrade" in old.output
    refused = runner.invoke(app, ["run", "--db", str(db), "-q", "--set", "convergence.max_iterations=2"])
    assert refused.exit_code == 3 and "truss-des db upgrade --db" in refused.output
    upgraded = runner.invoke(app, ["db", "upgrade", "--db", str(db)])
    assert upgraded.exit_code == 0 and "from revision 0001" in upgraded.output
    again = runner.invoke(app, ["db", "upgrade", "--db", str(db)])
    assert "already at the current schema" in again.output
    assert "current" in runner.invoke(app, ["db", "current", "--db", str(db)]).output


def test_cli_run_stores_the_run_and_query_reads_it(tmp_path):
    """`run --db` creates the database and stores the trace that `query` then reads."""
    db = tmp_path / "cli.db"
    done = runner.invoke(app, ["run", "--db", str(db), "-q", "--hosv", "5", "--set", "convergence.max_iterations=5"])
    assert done.exit_code == 0, done.output
    result = runner.invoke(app, ["query", "--db", str(db), "SELECT status, iterations FROM runs", "-f", "json"])
    assert json.loads(result.output) == [{"status": "complete", "iterations": 5}]
