"""PostgreSQL is a first-class backend: the same run gives the same rows as on SQLite, and queries
are read-only with a time limit there too. Fails (not skips) under CI when the server is down."""

from __future__ import annotations

import pytest
from db_support import dump, pg_url, small_config  # noqa: F401 - fixture
from sqlalchemy import create_engine, text

from truss_des.db.query import QueryError, run_query
from truss_des.db.store import open_store
from truss_des.runner import execute


@pytest.mark.parametrize("learning", [{}, {"learner": "q-learning"}], ids=["profit-sharing", "q-learning"])
def test_the_same_run_stored_in_sqlite_and_postgresql_gives_identical_rows(tmp_path, pg_url, learning):  # noqa: F811
    """Every table, row by row (ids and clock times aside), is identical on both backends (Q-learning's negative
    values and all)."""
    config = small_config(seed=3, learning=learning)
    sqlite_db = tmp_path / "same.db"
    for target in (sqlite_db, pg_url):
        with open_store(target) as store:
            sweep = store.begin_sweep("same", {"seed": [3]}, 3)
            execute(config, store, sweep_id=sweep, run_key="same-3")
    on_sqlite, on_postgres = dump(f"sqlite:///{sqlite_db}"), dump(pg_url)
    assert on_sqlite["fired_rules"], "the run must have stored a trace"
    for table in on_sqlite:
        assert on_postgres[table] == on_sqlite[table], table


def test_postgresql_views_and_queries_are_read_only_with_a_time_limit(pg_url):  # noqa: F811
    """Views answer on PostgreSQL; a write is refused by the READ ONLY transaction; an endless CTE is stopped."""
    with open_store(pg_url) as store:
        execute(small_config(), store)
    result = run_query(pg_url, "SELECT method, hosv, SUM(deadlocks) FROM deadlock_kinds GROUP BY method, hosv")
    assert result.rows and result.rows[0][:2] == ("e", 5)
    with pytest.raises(QueryError, match="read-only"):
        run_query(pg_url, "WITH gone AS (DELETE FROM runs RETURNING id) SELECT COUNT(*) FROM gone")
    with pytest.raises(QueryError, match="time limit"):
        run_query(pg_url, "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT COUNT(*) FROM c",
                  timeout=0.5)
    with pytest.raises(QueryError, match="one SQL statement"):
        run_query(pg_url, "SELECT 1; DROP TABLE runs")
    engine = create_engine(pg_url)
    with engine.connect() as connection:
        assert connection.execute(text("SELECT COUNT(*) FROM runs")).scalar() == 1
    engine.dispose()
