"""Storage benchmark: does the trace writer keep up with the simulation?

Prints, for the issue's targets:

1. rows/s of the project's trace writer (records -> compact rows -> executemany, in its transaction)
   versus raw ``sqlite3`` ``executemany`` of the same rows (the iteration rows, the compact deadlock rows:
   ``deadlock_snapshots`` and the run's texts, :mod:`truss_des.db.compact_deadlocks`, and the compact
   fired-rule rows: ``fired_compact`` and the run's dictionaries, :mod:`truss_des.db.compact`), already built
   as plain tuples, into the same schema, with the same PRAGMAs and ``BEGIN IMMEDIATE``, in the same
   process (target: writer >= 80% of raw); both rates count fired rules (a compact row holds up to four);
2. bytes per fired-rule row on disk (the compact tables' pages, and the whole file);
3. wall time of a default learning run with the trace stored versus not stored (target: <= 20%), with
   the in-process writer and with the background writer process (``open_store(..., background=True)``,
   what ``truss-des run`` uses), the three interleaved in each repetition so both modes see the same
   machine; opening and closing the store (schema check, starting and stopping the writer process) is
   timed separately;
4. time to fetch one iteration's fired rules from a database of 10 million fired-rule rows
   (target: < 10 ms). That database is built quickly by raw executemany into a temporary directory,
   copying the measured run's rows under new run ids — said so in the output.

Run: ``python benchmarks/bench_storage.py`` (``--rows N`` changes the size of the big database,
``--repeat K`` the number of timed repetitions; the best is reported, and for 1. each repetition's
ratio with their median: on a loaded machine the pairs say more than the bests).
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

from truss_des.config import build_config
from truss_des.db.store import open_store
from truss_des.db import compact, compact_deadlocks
from truss_des.db.writer import DEADLOCK_COLUMNS, ITERATION_COLUMNS, WAIT_COLUMNS, deadlock_rows, iteration_row
from truss_des.runner import execute
from truss_des.sim.learner import learn


CPU_RATES: dict[str, list[float]] = {}  # the same rates by CPU time: what a machine busy with other work hides


def fresh_store(directory: Path, name: str):
    return open_store(directory / name, batch_rows=10**9, batch_seconds=10**9)


def writer_rate(records, directory: Path, tag: str) -> tuple[float, int, Path]:
    """Rows/s of the project's writer: conversion from records included, one transaction."""
    config = build_config({})
    store = fresh_store(directory, f"writer-{tag}.db")
    run_id = store.begin_run(config)
    started, cpu = time.perf_counter(), time.process_time()
    for record in records:
        store.add_iteration(run_id, record)
    store.flush()
    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu
    store.close()
    rows = sum(r.fired_count for r in records)
    CPU_RATES.setdefault("writer", []).append(rows / cpu)
    return rows / elapsed, rows, directory / f"writer-{tag}.db"


def raw_rate(records, directory: Path, tag: str) -> float:
    """Rows/s of plain sqlite3 executemany of the same, pre-built rows into the same schema."""
    path = directory / f"raw-{tag}.db"
    fresh_store(directory, path.name).close()  # same schema, pragmas and journal mode
    iterations = [iteration_row(1, r) for r in records]
    deadlocks = [deadlock_rows(1, r) for r in records]  # the writer stores these too: so must raw
    heads = [row for head, _ in deadlocks for row in head]
    waits = [row for _, wait in deadlocks for row in wait]
    snapshots = compact_deadlocks.encode(heads, waits, lambda run: compact_deadlocks.RunTexts())  # as stored
    encoded = compact_rows(1, records)
    connection = sqlite3.connect(path, isolation_level=None)
    connection.execute("PRAGMA synchronous = NORMAL")
    connection.execute("PRAGMA foreign_keys = ON")
    connection.execute("INSERT INTO runs (id, status, method, hosv, seed, r, g, firing, rule_set, deadlock_period,"
                       " max_steps, max_iterations, triangles, bay_capacity, config, config_fingerprint,"
                       " package_version, started_at) VALUES (1, 'running', 'e', 5, 0, 1, 0.5, 'every_step',"
                       " 'paper', 20, 500, 500, 6, 3, '{}', 'x', 'x', '2024-01-01')")
    started, cpu = time.perf_counter(), time.process_time()
    connection.execute("BEGIN IMMEDIATE")
    connection.executemany(f"INSERT INTO iterations ({', '.join(ITERATION_COLUMNS)}) VALUES "
                           f"({', '.join('?' * len(ITERATION_COLUMNS))})", iterations)
    insert_compact(connection, encoded)
    for table, columns, rows in (
            (compact_deadlocks.TEXTS_TABLE, compact_deadlocks.TEXT_COLUMNS, snapshots.texts),
            (compact_deadlocks.SNAPSHOTS_TABLE, compact_deadlocks.SNAPSHOT_COLUMNS, snapshots.snapshots),
            (compact_deadlocks.WIDE_HEADS_TABLE, DEADLOCK_COLUMNS, snapshots.wide_heads),
            (compact_deadlocks.WIDE_WAITS_TABLE, WAIT_COLUMNS, snapshots.wide_waits)):
        if rows:
            connection.executemany(f"INSERT INTO {table} ({', '.join(columns)}) VALUES "
                                   f"({', '.join('?' * len(columns))})", rows)
    connection.execute("COMMIT")
    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu
    connection.close()
    CPU_RATES.setdefault("raw", []).append(sum(r.fired_count for r in records) / cpu)
    return sum(r.fired_count for r in records) / elapsed


def compact_rows(run_id: int, records) -> compact.Encoded:
    """The run's fired rules as the writer would store them (built once, outside any timing), each row a
    plain tuple (the encoder's rows are an array it cuts statements from: not what raw executemany is given)."""
    encoded = compact.encode(run_id, [(r.number, r.trace) for r in records], compact.RunValues())
    return compact.Encoded(list(encoded.compact), encoded.wide, encoded.strengths, encoded.deltas)


def insert_compact(connection, encoded: compact.Encoded) -> None:
    for table, columns, rows in ((compact.STRENGTHS_TABLE, compact.VALUE_COLUMNS, encoded.strengths),
                                 (compact.DELTAS_TABLE, compact.VALUE_COLUMNS, encoded.deltas),
                                 (compact.COMPACT_TABLE, compact.COMPACT_COLUMNS, encoded.compact),
                                 (compact.WIDE_TABLE, compact.WIDE_COLUMNS, encoded.wide)):
        if rows:
            connection.executemany(f"INSERT INTO {table} ({', '.join(columns)}) VALUES "
                                   f"({', '.join('?' * len(columns))})", rows)


def bytes_per_row(path: Path) -> float:
    connection = sqlite3.connect(path)
    pages = connection.execute("SELECT SUM(pgsize) FROM dbstat WHERE name IN ('fired_compact', 'fired_rules_wide',"
                               " 'strength_values', 'delta_values')").fetchone()[0] \
        if _has_dbstat(connection) else None
    count = connection.execute("SELECT COUNT(*) FROM fired_rules").fetchone()[0]
    connection.close()
    return (pages if pages is not None else path.stat().st_size) / count


def _has_dbstat(connection) -> bool:
    try:
        connection.execute("SELECT 1 FROM dbstat LIMIT 1")
        return True
    except sqlite3.OperationalError:
        return False


def run_overhead(directory: Path, repeat: int) -> tuple[dict[str, list[float]], dict[str, list[float]], int]:
    """Wall times of execute() on the default configuration: not stored, stored in-process, stored by
    the background writer; and the time to open plus close each kind of store."""
    config = build_config({})
    runs: dict[str, list[float]] = {"plain": [], "in-process": [], "background": []}
    lifetimes: dict[str, list[float]] = {"in-process": [], "background": []}
    fired = 0
    for k in range(repeat):
        started = time.perf_counter()
        execute(config)
        runs["plain"].append(time.perf_counter() - started)
        for mode in ("in-process", "background"):
            opened = time.perf_counter()
            store = open_store(directory / f"run-{mode}-{k}.db", background=mode == "background")
            started = time.perf_counter()  # opening (creating the schema) is not part of the run
            result = execute(config, store)  # finish_run waits until the writer committed everything
            runs[mode].append(time.perf_counter() - started)
            closing = time.perf_counter()
            store.close()
            lifetimes[mode].append(time.perf_counter() - closing + started - opened)
        fired = result.fired_rules
    return runs, lifetimes, fired


def big_database(records, directory: Path, target_rows: int) -> tuple[Path, int, float]:
    path = directory / "big.db"
    fresh_store(directory, path.name).close()
    base = compact_rows(0, records)
    base_iterations = [row[1:] for row in (iteration_row(0, r) for r in records)]
    per_run = sum(r.fired_count for r in records)
    connection = sqlite3.connect(path, isolation_level=None)
    connection.execute("PRAGMA synchronous = OFF")
    connection.execute("PRAGMA foreign_keys = OFF")
    insert_iter = (f"INSERT INTO iterations ({', '.join(ITERATION_COLUMNS)}) VALUES "
                   f"({', '.join('?' * len(ITERATION_COLUMNS))})")
    started = time.perf_counter()
    total, run_id = 0, 0
    connection.execute("BEGIN")
    while total < target_rows:
        run_id += 1
        connection.execute("INSERT INTO runs (id, status, method, hosv, seed, r, g, firing, rule_set,"
                           " deadlock_period, max_steps, max_iterations, triangles, bay_capacity, config,"
                           " config_fingerprint, package_version, started_at) VALUES (?, 'complete', 'e', 5, ?,"
                           " 1, 0.5, 'every_step', 'paper', 20, 500, 500, 6, 3, '{}', 'x', 'x', '2024-01-01')",
                           (run_id, run_id))
        connection.executemany(insert_iter, [(run_id, *row) for row in base_iterations])
        insert_compact(connection, compact.Encoded(*([(run_id, *row[1:]) for row in rows] for rows in (
            base.compact, base.wide, base.strengths, base.deltas))))
        total += per_run
    connection.execute("COMMIT")
    connection.close()
    return path, total, time.perf_counter() - started


def fetch_time(path: Path, runs: int, iterations: int, samples: int = 200) -> tuple[float, float, float, int, float]:
    """Median, 95th percentile and first (cold page cache of a fresh connection) fetch time, in ms, and the
    median CPU time of a fetch (what the fetch costs when the machine is busy with other work)."""
    connection = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    times, cpus, count = [], [], 0
    step = max(1, runs // 20)
    for k in range(samples):
        run_id = 1 + (k * step) % runs
        iteration = 1 + (k * 7919) % iterations
        started, cpu = time.perf_counter(), time.process_time()
        rows = connection.execute("SELECT * FROM fired_rules WHERE run_id = ? AND iteration = ?",
                                  (run_id, iteration)).fetchall()
        times.append(time.perf_counter() - started)
        cpus.append(time.process_time() - cpu)
        count = len(rows)
    connection.close()
    ordered = sorted(times)
    return (statistics.median(times) * 1000, ordered[int(0.95 * (len(ordered) - 1))] * 1000, times[0] * 1000,
            count, statistics.median(cpus) * 1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", type=int, default=10_000_000, help="fired-rule rows of the big database (0: no fetch figure)")
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions (best reported)")
    parser.add_argument("--skip-runs", action="store_true", help="leave out 3. (the learning runs' overhead)")
    args = parser.parse_args()
    config = build_config({})
    records, _ = learn(config)
    with tempfile.TemporaryDirectory(prefix="truss-des-bench-") as tmp:
        directory = Path(tmp)
        ours, raws = [], []
        for k in range(args.repeat):
            rate, rows, path = writer_rate(records, directory, str(k))
            ours.append(rate)
            raws.append(raw_rate(records, directory, str(k)))
        best_ours, best_raw = max(ours), max(raws)
        print(f"trace writer        : {best_ours:12,.0f} rows/s  (records -> rows -> multi-row executemany, {rows:,} rows)")
        print(f"raw sqlite3         : {best_raw:12,.0f} rows/s  (executemany of the pre-built compact rows, "
              "same schema)")
        pairs = sorted(o / r for o, r in zip(ours, raws))  # each repetition's writer and raw saw the same machine
        print(f"writer / raw        : {best_ours / best_raw:12.0%}      best against best; per repetition "
              f"{', '.join(f'{x:.0%}' for x in pairs)}, median {statistics.median(pairs):.0%}")
        print(f"                                  (target >= 80%; by CPU time "
              f"{max(CPU_RATES['writer']) / max(CPU_RATES['raw']):.0%}: writer {max(CPU_RATES['writer']):,.0f}, raw "
              f"{max(CPU_RATES['raw']):,.0f} rows per CPU second)  [load {' / '.join(f'{x:.1f}' for x in os.getloadavg())}]")
        print(f"bytes per fired row : {bytes_per_row(path):12.1f}      (fired_compact, fired_rules_wide and "
              f"dictionary b-tree pages / rows; whole file {path.stat().st_size / rows:.1f})")
        if not args.skip_runs:
            report_runs(directory, args.repeat)
        if args.rows:
            fetch_report(records, directory, args.rows)


def report_runs(directory: Path, repeat: int) -> None:
    runs, lifetimes, fired = run_overhead(directory, repeat)
    plain = min(runs["plain"])
    print(f"run without store   : {plain:12.3f} s   (default configuration, {fired:,} fired rules; best of "
          f"{repeat}, median {statistics.median(runs['plain']):.3f} s)")
    for mode in ("in-process", "background"):
        best, median = min(runs[mode]), statistics.median(runs[mode])
        print(f"run, {mode + ' writer':18s}: {best:8.3f} s   overhead {best / plain - 1:4.0%} best, "
              f"{median / statistics.median(runs['plain']) - 1:4.0%} median  (target <= 20%; open + close "
              f"{min(lifetimes[mode]):.3f} s)")


def fetch_report(records, directory: Path, rows: int) -> None:
    big, total, build = big_database(records, directory, rows)
    runs = -(-total // sum(r.fired_count for r in records))
    print(f"big database        : {total:,} fired-rule rows in {runs} runs, built by raw executemany "
          f"in {build:.0f} s in a temp dir ({os.path.getsize(big) / 1e6:,.0f} MB)")
    median, p95, first, count, cpu = fetch_time(big, runs, len(records))
    print(f"fetch one iteration : {median:12.2f} ms median, {p95:.2f} ms p95, {first:.2f} ms first (cold), "
          f"{cpu:.2f} ms CPU median  (~{count} rows, through the view fired_rules; target < 10 ms)  "
          f"[load {' / '.join(f'{x:.1f}' for x in os.getloadavg())}]")


if __name__ == "__main__":
    main()
