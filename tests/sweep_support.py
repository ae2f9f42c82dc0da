"""Helpers shared by the sweep tests: tiny sweeps, and reading back what a database holds per run key.

Runs are compared by run key, never by run id: ids depend on the order runs finished in, keys do not.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from sqlalchemy import create_engine, text

from truss_des.sweep.grid import SweepSpec, build_spec

# per-run columns that legitimately differ between two computations of the same run (others commit
# while a test runs, so even the git commit can change between a sweep and its reference)
VOLATILE_RUN_COLUMNS = {"id", "sweep_id", "started_at", "finished_at", "wall_time", "git_commit", "package_version"}
TRACE_TABLES = ("iterations", "fired_rules", "deadlocks", "deadlock_waits", "rules")
POSTGRES_URL = os.environ.get("TRUSS_DES_TEST_POSTGRES", "postgresql+psycopg://postgres@127.0.0.1:5432/test")


def tiny_spec(max_iterations: int = 8, seeds: int = 2, **grid: list[Any]) -> SweepSpec:
    """A sweep of small, fast runs: by default methods c and e x 3 and 4 HOSVs x 2 seeds = 8 runs."""
    entries = grid or {"learning.method": ["c", "e"], "hosv": [3, 4]}
    return build_spec({"name": "tiny", "seeds": seeds, "convergence": {"max_iterations": max_iterations},
                       "grid": entries})


def url_of(db: str | Path) -> str:
    return db if "://" in str(db) else f"sqlite:///{db}"


def _rows(db: str | Path, query: str) -> list[dict[str, Any]]:
    engine = create_engine(url_of(db))
    try:
        with engine.connect() as connection:
            return [dict(row) for row in connection.execute(text(query)).mappings()]
    finally:
        engine.dispose()


def stored_runs(db: str | Path) -> dict[str, dict[str, Any]]:
    """Every run by key, without the columns that depend on when and where it ran."""
    runs: dict[str, dict[str, Any]] = {}
    for row in _rows(db, "SELECT * FROM runs"):
        key = row["run_key"]
        assert key not in runs, f"run {key} stored twice"
        runs[key] = {k: v for k, v in row.items() if k not in VOLATILE_RUN_COLUMNS}
    return runs


def stored_trace(db: str | Path, table: str) -> list[tuple]:
    """All rows of a per-run table with the run id replaced by the run key, sorted."""
    rows = _rows(db, f"SELECT r.run_key AS run_key_, t.* FROM {table} t JOIN runs r ON r.id = t.run_id")
    return sorted(tuple(_plain(v) for k, v in row.items() if k != "run_id") for row in rows)


def _plain(value: Any) -> Any:
    """Backend-neutral values: SQLite gives booleans as 0/1 and JSON as text, PostgreSQL as bool/dict."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, str) and value.startswith("{"):
        return json.loads(value)
    return value


def assert_same_results(first: str | Path, second: str | Path) -> None:
    """Same runs with the same summaries, and identical stored traces in every per-run table."""
    runs_a, runs_b = stored_runs(first), stored_runs(second)
    assert runs_a.keys() == runs_b.keys()
    for key in runs_a:
        a = {k: _plain(v) for k, v in runs_a[key].items()}
        b = {k: _plain(v) for k, v in runs_b[key].items()}
        assert a == b, f"run {key} differs: {_difference(a, b)}"
    for table in TRACE_TABLES:
        assert stored_trace(first, table) == stored_trace(second, table), f"{table} differs"


def _difference(a: dict[str, Any], b: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    return {k: (a.get(k), b.get(k)) for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
