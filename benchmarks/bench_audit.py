"""Benchmark: auditing one iteration on a database of 10 million fired-rule rows.

The audit's promise (issue 6) is < 0.2 s of query time however big the experiment database is.
The database is built fast but realistically: one real learning run (default configuration,
method e, 5 HOSVs) is simulated and stored through the real store, then its rows are copied under
new run ids with raw ``sqlite3`` ``executemany`` into the schema the store's migrations created,
until ``fired_rules`` holds the target row count. The audited run is the last copy, so its rows
sit behind every other run's in the file.

Query time is measured inside :func:`truss_des.audit.audit_iteration` (``Audit.query_seconds``:
opening the read-only connection, the schema check and every query); the total includes building
the result. Each figure is the median of several repetitions, for an early, a middle and the last
deadlocked iteration of the run — the last is the worst case for reconstructing the strengths of
rules that did not fire, which means reading the run's earlier trace backwards until every rule was
seen. (``fired_rules`` is a view over the compact trace since schema revision 0007: no index can be
added to it, so the index this benchmark once also measured is gone.)

    python benchmarks/bench_audit.py [--rows 10000000] [--db PATH] [--keep]
"""

from __future__ import annotations

import argparse
import shutil
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

from truss_des.audit import audit_iteration, list_deadlocks
from truss_des.config import build_config
from truss_des.db.store import open_store
from truss_des.sim.learner import LearningRun

# every table of a run's rows (fired_rules is a view over the four after iterations, deadlocks and
# deadlock_waits over the four after those)
TABLES = ("iterations", "fired_compact", "fired_rules_wide", "strength_values", "delta_values", "deadlock_snapshots",
          "deadlock_texts", "deadlocks_wide", "deadlock_waits_wide", "rules")


def store_seed_run(db: Path, iterations: int) -> int:
    config = build_config({"hosv": 5, "seed": 7, "learning": {"method": "e"},
                           "convergence": {"max_iterations": iterations}})
    run = LearningRun(config)
    with open_store(db) as store:
        run_id = store.begin_run(config)
        for record in run:
            store.add_iteration(run_id, record)
        store.finish_run(run_id, run.summary(), "complete", 0.0)
    return run_id


def replicate(db: Path, seed_run: int, target_rows: int) -> int:
    """Copy the seed run's rows under new run ids until fired_rules has ``target_rows``; return the last id."""
    conn = sqlite3.connect(db)
    conn.execute("PRAGMA journal_mode = OFF")
    conn.execute("PRAGMA synchronous = OFF")
    columns = {t: [r[1] for r in conn.execute(f"PRAGMA table_info({t})")] for t in (*TABLES, "runs")}
    rows = {t: conn.execute(f"SELECT * FROM {t} WHERE run_id = ?", (seed_run,)).fetchall() for t in TABLES}
    run_row = conn.execute("SELECT * FROM runs WHERE id = ?", (seed_run,)).fetchone()
    total = conn.execute("SELECT count(*) FROM fired_rules").fetchone()[0]
    per_run = conn.execute("SELECT count(*) FROM fired_rules WHERE run_id = ?", (seed_run,)).fetchone()[0]
    run_id = seed_run
    while total + per_run <= target_rows or total < target_rows:
        run_id += 1
        with conn:
            values = list(run_row)
            values[columns["runs"].index("id")] = run_id
            values[columns["runs"].index("run_key")] = None
            conn.execute(f"INSERT INTO runs VALUES ({', '.join('?' * len(values))})", values)
            for table in TABLES:
                key = columns[table].index("run_id")
                marks = ", ".join("?" * len(columns[table]))
                conn.executemany(f"INSERT INTO {table} VALUES ({marks})",
                                 (row[:key] + (run_id,) + row[key + 1:] for row in rows[table]))
        total += per_run
    conn.close()
    return run_id


def measure(db: Path, run_id: int, iteration: int, repeats: int = 7) -> tuple[float, float]:
    queries, totals = [], []
    for _ in range(repeats):
        started = time.perf_counter()
        audit = audit_iteration(db, run_id, iteration)
        totals.append(time.perf_counter() - started)
        queries.append(audit.query_seconds)
    return statistics.median(queries), statistics.median(totals)


def worst_case(db: Path, run_id: int, iteration: int) -> tuple[float, int, int]:
    """Query time for the strengths of *every* rule of the run: a rule that never fired makes the
    backward read go through the run's whole earlier trace (an audit asks only for unfired alternatives)."""
    from truss_des.audit import load

    with load.reading(db) as conn:
        pairs = [(r.hosv, r.rule_id) for r in load.rule_rows(conn, run_id)]
        started = time.perf_counter()
        found = load.strengths_before(conn, run_id, iteration, pairs)
        return time.perf_counter() - started, len(found), len(pairs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=10_000_000, help="fired_rules rows to build (default 10M)")
    parser.add_argument("--iterations", type=int, default=1000, help="iterations of the seed run")
    parser.add_argument("--db", type=Path, help="database file to build (default: a temporary file)")
    parser.add_argument("--keep", action="store_true", help="keep the temporary database")
    args = parser.parse_args()
    folder = None if args.db else Path(tempfile.mkdtemp(prefix="bench-audit-"))
    db = args.db or folder / "bench-audit.db"
    try:
        run(db, args)
    finally:
        if folder is not None and not args.keep:
            shutil.rmtree(folder, ignore_errors=True)
        elif folder is not None:
            print(f"kept {db}")


def run(db: Path, args: argparse.Namespace) -> None:

    started = time.perf_counter()
    seed = store_seed_run(db, args.iterations)
    last = replicate(db, seed, args.rows)
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT count(*) FROM fired_rules").fetchone()[0]
    print(f"built {db.name}: {rows:,} fired-rule rows in {last} runs of {rows // last:,} rows "
          f"({time.perf_counter() - started:.1f} s)")

    deadlocks = [d.iteration for d in list_deadlocks(db, last).deadlocks]
    picks = {"early": deadlocks[0], "middle": deadlocks[len(deadlocks) // 2], "last": deadlocks[-1]}
    worst, found, asked = worst_case(db, last, picks["last"])
    print(f"strengths of all {asked} rules of the run at iteration {picks['last']} "
          f"({asked - found} never fired before; the backward read's worst case): {worst * 1000:.1f} ms")
    for name, number in picks.items():
        query, total = measure(db, last, number)
        verdict = "ok" if query < 0.2 else "OVER 0.2 s"
        print(f"audit of run {last} iteration {number} ({name} deadlock): "
              f"query {query * 1000:.1f} ms, total {total * 1000:.1f} ms  [{verdict}]")


if __name__ == "__main__":
    main()
