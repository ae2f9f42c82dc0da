"""Copying one run from a worker's private SQLite file into the sweep's database, in one transaction.

It lives in the database package, beside the store, because the database package is the only code that
writes rows; the sweep (:mod:`truss_des.sweep.sweep`) calls :func:`merge_run` and :func:`runs_in`.

With SQLite only the sweep process writes (SQLite has one writer at a time; many processes queueing
for the lock would serialise the runs' writes anyway). Workers therefore store each run with the
normal store into a private file of the same schema, and the sweep process copies it here: the run
row was created by ``RunStore.begin_run`` (which also removes a stale unfinished run with the same
key), and this fills in everything else. Children rows are ``INSERT ... SELECT`` from the attached
file, all in one ``BEGIN IMMEDIATE`` transaction that also sets the run's final status — so a crash
at any moment leaves either the whole run or a ``running`` row the next sweep redoes. The connection is
the store's (:meth:`Database.connect <truss_des.db.database.Database.connect>`: its pragmas, its
``BEGIN IMMEDIATE``, its error messages), with two settings of the merge's own: a longer busy timeout,
and no per-row foreign-key checks.

Foreign keys are checked once per file instead (:func:`broken_references`): a worker's scratch store
writes without per-row checks (:func:`truss_des.db.engine.make_scratch`; a check is a b-tree seek for
every row, ~1 % of a run's simulation time), so before anything is copied, every distinct key a table
refers by is looked up in its parent table — a thousand look-ups for a run's thousand iterations, not one
for each of its ~80 000 fired-rule rows. A file that fails is a bug of the writer, refused whole.

The copy follows the schema rather than naming its columns: every table whose foreign keys lead
(directly or through other tables) to ``runs.id`` has those columns rewritten to the new run id, and
every other column is copied as it is. A table added by a later migration is copied without a change
here; a table the copy cannot place (rows in a table unrelated to runs) is an error, not a loss.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from truss_des.db.database import Database

RUNS = "runs"
KEPT_RUN_COLUMNS = ("id", "sweep_id", "run_key")  # set by begin_run in the main database
SKIPPED_TABLES = ("alembic_version", "sweeps")
BUSY_TIMEOUT_MS = 60_000  # longer than the store's: a merge waits behind other sweeps' whole runs


class MergeError(RuntimeError):
    """The worker's file cannot be copied into the main database (a schema mismatch: a bug)."""


def _tables(connection: sqlite3.Connection, schema: str) -> list[str]:
    rows = connection.execute(
        f"SELECT name FROM {schema}.sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name"
    )
    return [name for (name,) in rows]


def _columns(connection: sqlite3.Connection, schema: str, table: str) -> list[str]:
    return [row[1] for row in connection.execute(f'PRAGMA {schema}.table_info("{table}")')]


ForeignKey = tuple[str, list[tuple[str, str | None]]]  # the referred table, and (column, referred column) pairs


def _foreign_keys(connection: sqlite3.Connection, schema: str, table: str) -> list[ForeignKey]:
    """``table``'s foreign keys: for each, the table it refers to and its ``(column, referred column)`` pairs
    (the referred column None where the parent's primary key is implied)."""
    keys: dict[int, ForeignKey] = {}
    for row in connection.execute(f'PRAGMA {schema}.foreign_key_list("{table}")'):  # id, seq, table, from, to
        keys.setdefault(row[0], (row[2], []))[1].append((row[3], row[4]))
    return list(keys.values())


def run_id_columns(connection: sqlite3.Connection, schema: str = "main") -> dict[str, set[str]]:
    """For every table, the columns that hold a ``runs.id`` (followed through composite foreign keys)."""
    links = [(table, column, referred, to) for table in _tables(connection, schema)
             for referred, pairs in _foreign_keys(connection, schema, table) for column, to in pairs]
    holds: dict[str, set[str]] = {RUNS: {"id"}}
    changed = True
    while changed:
        changed = False
        for table, column, referred, to in links:
            if to in holds.get(referred, set()) and column not in holds.setdefault(table, set()):
                holds[table].add(column)
                changed = True
    holds.pop(RUNS)
    return {table: columns for table, columns in holds.items() if columns}


def broken_references(connection: sqlite3.Connection, schema: str) -> list[str]:
    """The foreign keys of ``schema``'s tables that some row breaks (its key, all columns not NULL, is not
    in the parent table), as ``"table(columns) -> parent(columns)"``; empty when every row has its parent.

    Each distinct key is looked up once (``SELECT DISTINCT`` over the referring columns, which for the trace
    tables are a prefix of their primary key, so SQLite reads them in order, without sorting)."""
    broken = []
    for table in _tables(connection, schema):
        for parent, pairs in _foreign_keys(connection, schema, table):
            if any(to is None for _, to in pairs):  # the parent's primary key, implied
                primary = [r[1] for r in sorted(connection.execute(f'PRAGMA {schema}.table_info("{parent}")'),
                                                key=lambda r: r[5]) if r[5]]
                pairs = [(column, to) for (column, _), to in zip(pairs, primary)]
            own = ", ".join(f'"{column}"' for column, _ in pairs)
            present = " AND ".join(f'k."{column}" IS NOT NULL' for column, _ in pairs)
            match = " AND ".join(f'p."{to}" = k."{column}"' for column, to in pairs)
            found = connection.execute(
                f'SELECT 1 FROM (SELECT DISTINCT {own} FROM {schema}."{table}") k WHERE {present} AND NOT EXISTS '
                f'(SELECT 1 FROM {schema}."{parent}" p WHERE {match}) LIMIT 1').fetchone()
            if found:
                referring, referred = ", ".join(c for c, _ in pairs), ", ".join(t for _, t in pairs)
                broken.append(f"{table}({referring}) -> {parent}({referred})")
    return broken


def merge_run(main: Database, part: Path, run_id: int) -> int:
    """Copy the single run stored in ``part`` into ``main`` (a SQLite file) as run ``run_id``; return rows copied.

    A database or OS error (a full disk, say) rolls the copy back and is raised as a StoreError; the run's
    row stays ``running``."""
    with main.connect(doing="storing a run in") as connection:
        raw = connection.connection.driver_connection  # ATTACH cannot run inside a transaction
        raw.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        raw.execute("PRAGMA foreign_keys = OFF")
        raw.execute("ATTACH DATABASE ? AS part", (str(part),))
        broken = broken_references(raw, "part")  # before BEGIN IMMEDIATE: the main database is not locked meanwhile
        if broken:
            raise MergeError(f"a worker's run file has rows without their parent row: {'; '.join(broken)}")
        with connection.begin():  # BEGIN IMMEDIATE; rolled back on any exception, an interruption included
            copied = _copy(raw, run_id)
        raw.execute("DETACH DATABASE part")
        return copied


def runs_in(part: Path) -> int:
    """How many runs a worker's file holds (0: the worker was stopped before it began its run)."""
    with Database.of(part).connect(read_only=True, must_exist=True) as connection:
        return connection.exec_driver_sql("SELECT count(*) FROM runs").scalar_one()


def _copy(connection: sqlite3.Connection, run_id: int) -> int:
    runs = connection.execute("SELECT id FROM part.runs").fetchall()
    if len(runs) != 1:
        raise MergeError(f"a worker's run file must hold exactly one run, found {len(runs)}")
    if connection.execute("SELECT count(*) FROM main.runs WHERE id = ?", (run_id,)).fetchone()[0] != 1:
        raise MergeError(f"run {run_id} was not begun in the main database")
    source_tables = set(_tables(connection, "part"))
    missing = source_tables - set(_tables(connection, "main"))
    if missing:
        raise MergeError(f"the main database has no table {', '.join(sorted(missing))}: different schema versions")
    run_columns = run_id_columns(connection, "part")
    copied = 0
    for table in sorted(source_tables - {RUNS, *SKIPPED_TABLES}, key=lambda t: _depth(connection, t)):
        if table not in run_columns:
            if connection.execute(f'SELECT count(*) FROM part."{table}"').fetchone()[0]:
                raise MergeError(f"table {table} has rows that belong to no run; cannot copy them")
            continue
        columns = _columns(connection, "part", table)
        selected = ", ".join("?" if column in run_columns[table] else f'"{column}"' for column in columns)
        names = ", ".join(f'"{column}"' for column in columns)
        params = [run_id] * sum(column in run_columns[table] for column in columns)
        cursor = connection.execute(f'INSERT INTO main."{table}" ({names}) SELECT {selected} FROM part."{table}"',
                                    params)
        copied += cursor.rowcount
    columns = [c for c in _columns(connection, "part", RUNS) if c not in KEPT_RUN_COLUMNS]
    names = ", ".join(f'"{column}"' for column in columns)
    connection.execute(f"UPDATE main.runs SET ({names}) = (SELECT {names} FROM part.runs) WHERE id = ?", (run_id,))
    return copied


def _depth(connection: sqlite3.Connection, table: str, seen: frozenset[str] = frozenset()) -> int:
    """Parents before children, so the foreign keys hold at every insert."""
    referred = {parent for parent, _ in _foreign_keys(connection, "part", table)} - {table}
    if not referred or table in seen:
        return 0
    return 1 + max(_depth(connection, parent, seen | {table}) for parent in referred)
