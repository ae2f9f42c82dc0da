"""Several ``truss-des run`` processes writing into one database at once, with a reader meanwhile.

K = 1, 2, 4, 8 real processes (different seeds, tiny runs) start together against a database that does
not exist yet — so they also race to create the schema — while another process runs ``truss-des query``
in a loop. With the defaults nobody may see ``database is locked``, every process must exit 0, and the
database must hold exactly K complete runs, one per seed, with all their iterations. The same holds on
PostgreSQL (a private schema per test).
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from db_support import pg_schema_url
from sqlalchemy import create_engine, text

EXE = str(Path(sys.executable).with_name("truss-des"))
KS = (1, 2, 4, 8)
RUN = ["--set", "convergence.max_iterations=5", "--hosv", "5", "--quiet"]
LOCKED = ("database is locked", "database table is locked", "deadlock detected", "could not serialize")


def writers_and_reader(db: str, k: int, count_sql: str) -> tuple[list[subprocess.CompletedProcess], list]:
    """Start K writers at once and query ``count_sql`` in a loop until they are done."""
    procs = [subprocess.Popen([EXE, "run", "--seed", str(100 + i), "--db", db, *RUN], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(k)]
    reads = []
    deadline = time.monotonic() + 120
    while any(p.poll() is None for p in procs) and time.monotonic() < deadline:
        reads.append(subprocess.run([EXE, "query", "--db", db, count_sql, "--format", "csv"],
                                    capture_output=True, text=True, timeout=60))
        time.sleep(0.3)  # leave the two cores to the writers between reads
    results = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        results.append(subprocess.CompletedProcess(p.args, p.returncode, out, err))
    return results, reads


def check_processes(results, reads) -> None:
    for done in results:
        assert done.returncode == 0, done.stderr
        assert not any(word in done.stderr.lower() for word in LOCKED), done.stderr
    for read in reads:
        assert "Traceback" not in read.stderr and not any(word in read.stderr.lower() for word in LOCKED), read.stderr
        # before the first writer created the schema a read may fail cleanly (no such table / no database)
        assert read.returncode in (0, 3), read.stderr


def check_runs(rows: list[tuple], iterations: dict[int, int], k: int) -> None:
    """rows: (id, seed, status, iterations) per stored run; iterations: stored iteration rows per run id."""
    assert sorted(seed for _, seed, _, _ in rows) == [100 + i for i in range(k)], "lost or duplicated runs"
    for run_id, _, status, count in rows:
        assert status == "complete"
        assert iterations.get(run_id, 0) == count == 5, f"run {run_id}: {iterations.get(run_id)} of {count} iterations"


@pytest.mark.parametrize("k", KS)
def test_k_writers_into_one_sqlite_file_lose_nothing_and_never_see_a_lock(tmp_path, k):
    """K concurrent `truss-des run` processes into one new SQLite file, with a reader querying meanwhile:
    zero lock errors, all exit 0, exactly K complete runs with all their iterations, file intact."""
    db = tmp_path / "shared.db"
    results, reads = writers_and_reader(str(db), k, "SELECT count(*) FROM runs")
    check_processes(results, reads)
    assert any(read.returncode == 0 for read in reads) or k == 1
    with sqlite3.connect(db) as connection:
        rows = connection.execute("SELECT id, seed, status, iterations FROM runs").fetchall()
        counts = dict(connection.execute("SELECT run_id, count(*) FROM iterations GROUP BY run_id").fetchall())
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert connection.execute("PRAGMA foreign_key_check").fetchall() == []
    check_runs(rows, counts, k)


@pytest.mark.parametrize("k", KS)
def test_k_writers_into_one_postgresql_schema_lose_nothing(k):
    """The same K concurrent writers (and a reader) into one new PostgreSQL schema: all exit 0, no lock or
    serialisation errors, exactly K complete runs with all their iterations."""
    for url in pg_schema_url():
        db = url.render_as_string(hide_password=False)
        results, reads = writers_and_reader(db, k, "SELECT count(*) FROM runs")
        check_processes(results, reads)
        engine = create_engine(url)
        try:
            with engine.connect() as connection:
                rows = [tuple(r) for r in connection.execute(text("SELECT id, seed, status, iterations FROM runs"))]
                counts = dict(tuple(r) for r in connection.execute(
                    text("SELECT run_id, count(*) FROM iterations GROUP BY run_id")))
        finally:
            engine.dispose()
        check_runs(rows, counts, k)
