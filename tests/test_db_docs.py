"""Every example query in docs/schema.md runs, on SQLite and on PostgreSQL, and returns rows on a
small stored run (an example that silently returns nothing would teach users a wrong query)."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

import pytest
from db_support import pg_schema_url, small_config
from sqlalchemy import create_engine, text

from truss_des.db.query import run_query
from truss_des.db.store import open_store
from truss_des.runner import execute

DOC = Path(__file__).resolve().parents[1] / "docs" / "schema.md"
QUERIES = re.findall(r"```sql\n(.*?)```", DOC.read_text(), re.S)


def test_the_schema_doc_has_at_least_ten_example_queries():
    """The issue asks for ten or more documented queries."""
    assert len(QUERIES) >= 10


def test_the_schema_doc_names_every_column_of_every_table(tmp_path):
    """Every table and column of the real schema appears in docs/schema.md."""
    db = tmp_path / "cols.db"
    open_store(db).close()
    doc = DOC.read_text()
    with sqlite3.connect(db) as connection:
        tables = [r[0] for r in connection.execute("SELECT name FROM sqlite_master WHERE type IN ('table', 'view')"
                                                   " AND name NOT LIKE 'sqlite%' AND name != 'alembic_version'")]
        for table in tables:
            assert f"`{table}`" in doc, table
            for column in connection.execute(f"PRAGMA table_info({table})"):
                assert re.search(rf"`{column[1]}`|\b{column[1]}\b", doc), f"{table}.{column[1]}"


def _params(fetch) -> dict:
    iteration = fetch("SELECT MIN(iteration) FROM deadlocks WHERE run_id = 1")
    rule_id = fetch("SELECT rule_id FROM fired_rules WHERE run_id = 1 AND hosv = 0 AND rule_id IS NOT NULL"
                    " GROUP BY rule_id ORDER BY COUNT(*) DESC LIMIT 1")
    return {"run_id": 1, "iteration": iteration, "hosv": 0, "rule_id": rule_id}


def _used(sql: str, params: dict) -> dict:
    return {k: v for k, v in params.items() if f":{k}" in sql}


@pytest.fixture(scope="module")
def sqlite_db(tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("docs") / "docs.db"
    with open_store(db) as store:
        execute(small_config(), store)
    return db


@pytest.mark.parametrize("sql", QUERIES, ids=[f"query{i + 1}" for i in range(len(QUERIES))])
def test_documented_query_runs_on_sqlite(sqlite_db, sql):
    """Through the read-only `query` path, as a user would run it."""
    with sqlite3.connect(sqlite_db) as connection:
        params = _params(lambda q: connection.execute(q).fetchone()[0])
    result = run_query(sqlite_db, sql, _used(sql, params))
    assert result.rows, sql


@pytest.fixture(scope="module")
def pg_db():
    yield from pg_schema_url()


PORTABLE = [(i, sql) for i, sql in enumerate(QUERIES) if not sql.startswith("-- sqlite only")]


def test_only_the_marked_queries_are_sqlite_specific():
    """Every documented query but the ones marked SQLite-only also runs on PostgreSQL."""
    assert len(QUERIES) - len(PORTABLE) <= 1


@pytest.mark.parametrize("sql", [sql for _, sql in PORTABLE], ids=[f"query{i + 1}" for i, _ in PORTABLE])
def test_documented_query_runs_on_postgresql(pg_db, sql):
    """The same text on PostgreSQL (the queries marked SQLite-only are left out, not skipped)."""
    engine = create_engine(pg_db)
    try:
        with engine.connect() as connection:
            if not connection.execute(text("SELECT COUNT(*) FROM information_schema.tables"
                                           " WHERE table_schema = current_schema() AND table_name = 'runs'")).scalar():
                connection.rollback()
                with open_store(pg_db) as store:
                    execute(small_config(), store)
            params = _params(lambda q: connection.execute(text(q)).scalar())
    finally:
        engine.dispose()
    result = run_query(pg_db, sql, _used(sql, params))
    assert result.rows, sql
