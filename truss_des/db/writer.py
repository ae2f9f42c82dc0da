"""The trace writer: the simulation's records become rows, buffered and written in bulk.

A default run fires ~60 000 rules in well under a second of simulation, so one ORM object (or one
INSERT round trip) per row would cost more than the simulation itself. Instead each iteration is
kept in a buffer as plain tuples — its fired rules as the columns the simulation produced, zipped
into rows only when written — and written in one transaction per batch through the DBAPI's
``executemany``. Fired-rule rows go as multi-row
``INSERT ... VALUES (...), (...)`` statements (500 rows each), which on SQLite roughly halves the
per-row cost of executemany by amortising statement reset and the GIL round trip.

A batch only ever holds whole iterations, and a batch is written in one transaction, so a crash or
Ctrl-C leaves no half-written iteration: what is in the database is exactly the iterations that
completed, and the run's status says how far it got.

Trace levels (:mod:`truss_des.trace`) are applied in :meth:`TraceWriter.add`, where a record becomes
an entry: at ``iterations`` an entry carries no fired-rule columns, at ``outcomes`` no deadlock or wait
rows either. What a level leaves out is never built, never pickled to a background writer and never
written, so a lower level saves time as well as space; :func:`write_entries` writes whatever an entry
holds and needs to know no level.

Deadlocks are stored compact too (:mod:`truss_des.db.compact_deadlocks`): a deadlock and its waits become
one ``deadlock_snapshots`` row plus the run's new texts (:func:`run_texts` keeps the run's dictionary on
the connection, checked against the database once a batch as the fired-rule dictionaries are).

Fired rules are stored compact (:mod:`truss_des.db.compact`): :func:`write_entries` encodes a batch's
columns with numpy into ``fired_compact`` rows (up to four firings a row) plus the run's new dictionary values,
and the rare firing no code can hold into ``fired_rules_wide``. The run's dictionaries are kept on the
connection between batches (:func:`run_values`), checked against the database once a batch, so a
rolled-back batch, a replay that adds iterations to a stored run, or another writer is never trusted
from memory.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from itertools import chain, repeat
from typing import Any

import numpy as np
from sqlalchemy import Connection, func, insert, select, text

from truss_des.db import compact, compact_deadlocks
from truss_des.db.models import (
    DeadlockSnapshot,
    DeadlocksWide,
    DeadlockText,
    DeadlockWaitsWide,
    DeltaValue,
    Fault,
    FiredCompact,
    FiredRuleWide,
    Iteration,
    StrengthValue,
)
from truss_des.sim import records
from truss_des.sim.records import IterationRecord
from truss_des.trace import DEFAULT_TRACE, check_trace, keeps_deadlocks, keeps_fired_rules

FIRED_COLUMNS = ("run_id", "iteration", *records.FIRED_COLUMNS)  # the key, then FiredRule's columns
assert FIRED_COLUMNS == compact.WIDE_COLUMNS  # the view's columns, and fired_rules_wide's
ITERATION_COLUMNS = ("run_id", "number", "outcome", "steps", "fired_count", "deadlock_kind", "beams_placed",
                     "vertices_connected", "simpy_events", "deadlock_subkind")
DEADLOCK_COLUMNS = compact_deadlocks.HEAD_COLUMNS  # the view deadlocks's columns (deadlock_rows' heads)
WAIT_COLUMNS = compact_deadlocks.WAIT_COLUMNS  # the view deadlock_waits's (deadlock_rows' waits)
FAULT_COLUMNS = ("run_id", "iteration", "hosv", "event", "step", "mode", "origin", "factor", "field", "value",
                 "recover_after", "holding", "place", "position")

# values bound per multi-row statement (fired-rule tables): 500 compact rows of 6 columns. Fewer, larger
# statements cost less per row (measured on SQLite 3.40: ~10% less insert time than 100 rows each), and
# 3000 stays far below SQLite's limit (32766 since 3.32) and PostgreSQL's (65535)
PARAMETERS_PER_STATEMENT = 3000
# multi-row statements whose parameters an int64 array gives at a time (see _execute_rows): 16 x 3000 values
STATEMENTS_PER_CALL = 16


NO_FIRED: tuple[tuple, ...] = ()  # an entry's fired-rule columns at a level that stores none


def iteration_row(run_id: int, record: IterationRecord) -> tuple:
    """The iteration's row; its deadlock's kind and sub-kind are on it at every trace level."""
    deadlock = record.deadlock
    kind = subkind = None
    if deadlock is not None:
        kind = deadlock.kind.value
        subkind = deadlock.subkind.value if deadlock.subkind is not None else None
    return (run_id, record.number, record.outcome.value, record.steps, record.fired_count, kind,
            record.beams_placed, record.vertices_connected, record.simpy_events, subkind)


def fired_rows(run_id: int, record: IterationRecord) -> list[tuple]:
    """The iteration's fired-rule rows as the view ``fired_rules`` shows them: the key, then the trace's
    columns (in the view's order)."""
    return rows_of(run_id, record.number, record.fired_columns)


def rows_of(run_id: int, number: int, columns: tuple[tuple, ...]) -> list[tuple]:
    n = len(columns[0])
    return list(zip(repeat(run_id, n), repeat(number, n), *columns))


def deadlock_rows(run_id: int, record: IterationRecord) -> tuple[list[tuple], list[tuple]]:
    deadlock = record.deadlock
    if deadlock is None:
        return [], []
    subkind = deadlock.subkind.value if deadlock.subkind is not None else None
    head = [(run_id, record.number, deadlock.time, deadlock.kind.value, deadlock.detected_by, deadlock.reason,
             subkind)]
    waits = [
        (run_id, record.number, w.hosv, w.position, w.location, w.place, w.holding, w.task, w.waiting_for,
         w.target, w.since, ",".join(map(str, w.blocked_by)) or None, w.fault)
        for w in deadlock.waits
    ]
    return head, waits


def fault_rows(run_id: int, record: IterationRecord) -> list[tuple]:
    """The iteration's fault rows (issue 15), kept at every trace level: a few rows, and the study needs them."""
    rows = []
    for fault in record.faults:
        parameters = fault.parameters
        rows.append((run_id, record.number, fault.hosv, fault.event, fault.step, fault.mode, fault.origin,
                     parameters.get("factor"), parameters.get("field"), parameters.get("value"),
                     parameters.get("recover_after"), fault.holding, fault.place, fault.position))
    return rows


def _placeholder(paramstyle: str) -> str | None:
    return {"qmark": "?", "format": "%s", "pyformat": "%s"}.get(paramstyle)


class TraceWriter:
    """Buffers whole iterations and writes them in bulk; the caller owns the transaction.

    ``trace`` is the level (:mod:`truss_des.trace`): which of a record's rows are kept at all."""

    def __init__(self, batch_rows: int = 50_000, batch_seconds: float = 2.0, trace: str = DEFAULT_TRACE) -> None:
        self.batch_rows = batch_rows
        self.batch_seconds = batch_seconds
        self.trace = check_trace(trace, "trace level")
        self._fired = keeps_fired_rules(self.trace)
        self._deadlocks = keeps_deadlocks(self.trace)
        self._pending: list[tuple[tuple, tuple[tuple, ...], list[tuple], list[tuple]]] = []
        self._pending_rows = 0
        self._since = time.monotonic()

    def add(self, run_id: int, record: IterationRecord) -> None:
        """Buffer one iteration (one append: never half-buffered).

        Its fired rules stay columns until :func:`write_entries` makes them rows: columns are what
        a background writer is sent (much cheaper to pickle than rows), and it builds the rows on
        its own core. Below ``full`` the rows the level leaves out are not built at all; a batch then
        counts the rows it does write.
        """
        heads, waits = deadlock_rows(run_id, record) if self._deadlocks else ([], [])
        # an iteration with faults (issue 15) carries its fault rows as a fifth element; one without keeps the
        # four-element entry it always had
        faults = (fault_rows(run_id, record),) if record.faults else ()
        if self._fired:
            self._pending.append((iteration_row(run_id, record), record.trace, heads, waits, *faults))
            self._pending_rows += record.fired_count
        else:
            self._pending.append((iteration_row(run_id, record), NO_FIRED, heads, waits, *faults))
            self._pending_rows += 1 + len(heads) + len(waits)

    @property
    def pending(self) -> int:
        """Buffered iterations not yet written."""
        return len(self._pending)

    def due(self) -> bool:
        """Time to write: enough rows buffered, or the oldest buffered row is getting old."""
        if not self._pending:
            return False
        return self._pending_rows >= self.batch_rows or time.monotonic() - self._since >= self.batch_seconds

    def pending_runs(self) -> set[int]:
        return {entry[0][0] for entry in self._pending}

    def write(self, connection: Connection) -> int:
        """Write every buffered iteration on ``connection`` (inside the caller's transaction).

        The buffer is cleared by :meth:`written` once the caller has committed, so a failed or
        interrupted transaction can be retried with nothing lost.
        """
        return write_entries(connection, self._pending)

    def entries(self) -> list[tuple[tuple, tuple[tuple, ...], list[tuple], list[tuple]]]:
        """The buffered iterations as plain tuples (what a background writer is handed)."""
        return self._pending

    def written(self) -> None:
        """The caller committed: forget the buffered iterations."""
        self._pending = []
        self._pending_rows = 0
        self._since = time.monotonic()


def write_entries(connection: Connection,
                  entries: list[tuple[tuple, tuple[tuple, ...], list[tuple], list[tuple]]]) -> int:
    """Write buffered iterations (an iteration row, its fired rules as columns, its deadlock and wait
    rows) inside the caller's transaction; returns the number of fired-rule rows."""
    if not entries:
        return 0
    iterations = [entry[0] for entry in entries]
    heads = list(chain.from_iterable(entry[2] for entry in entries))
    waits = list(chain.from_iterable(entry[3] for entry in entries))
    faults = list(chain.from_iterable(entry[4] for entry in entries if len(entry) > 4))
    bulk_insert(connection, Iteration.__tablename__, ITERATION_COLUMNS, iterations)
    fired = 0
    for run_id, blocks in _fired_by_run(entries).items():
        encoded = compact.encode(run_id, blocks, run_values(connection, run_id))
        bulk_insert(connection, StrengthValue.__tablename__, compact.VALUE_COLUMNS, encoded.strengths)
        bulk_insert(connection, DeltaValue.__tablename__, compact.VALUE_COLUMNS, encoded.deltas)
        bulk_insert(connection, FiredCompact.__tablename__, compact.COMPACT_COLUMNS, encoded.compact)
        bulk_insert(connection, FiredRuleWide.__tablename__, FIRED_COLUMNS, encoded.wide)
        fired += sum(len(columns[0]) for _, columns in blocks)
    if heads:
        encoded = compact_deadlocks.encode(heads, waits, lambda run_id: run_texts(connection, run_id))
        bulk_insert(connection, DeadlockText.__tablename__, compact_deadlocks.TEXT_COLUMNS, encoded.texts)
        bulk_insert(connection, DeadlockSnapshot.__tablename__, compact_deadlocks.SNAPSHOT_COLUMNS,
                    encoded.snapshots)
        bulk_insert(connection, DeadlocksWide.__tablename__, DEADLOCK_COLUMNS, encoded.wide_heads)
        bulk_insert(connection, DeadlockWaitsWide.__tablename__, WAIT_COLUMNS, encoded.wide_waits)
    bulk_insert(connection, Fault.__tablename__, FAULT_COLUMNS, faults)
    return fired


def _fired_by_run(entries: list[tuple]) -> dict[int, list[tuple[int, tuple[tuple, ...]]]]:
    """(iteration number, trace columns) of every entry that holds fired rules, by run."""
    runs: dict[int, list[tuple[int, tuple[tuple, ...]]]] = {}
    for entry in entries:  # (iteration row, trace columns, deadlock heads, waits[, faults])
        row, columns = entry[0], entry[1]
        if columns and columns[0]:  # an entry of a level without fired rules holds NO_FIRED
            runs.setdefault(row[0], []).append((row[1], columns))
    return runs


def run_values(connection: Connection, run_id: int) -> compact.RunValues:
    """The run's strength and delta dictionaries: the connection's copy if the database still holds exactly
    its values (same largest ids), otherwise read from the database (and kept on the connection)."""
    cache = connection.info.setdefault("fired_values", {})
    stored = connection.execute(
        text("SELECT (SELECT MAX(id) FROM strength_values WHERE run_id = :run), "
             "(SELECT MAX(id) FROM delta_values WHERE run_id = :run)"), {"run": run_id}).one()
    sizes = tuple(2 if top is None else top + 1 for top in stored)
    values = cache.get(run_id)
    if values is not None and (values.strengths.size, values.deltas.size) == sizes:
        return values
    values = compact.RunValues()
    for table, dictionary in ((StrengthValue, values.strengths), (DeltaValue, values.deltas)):
        for ident, value in connection.execute(select(table.id, table.value).where(table.run_id == run_id)):
            dictionary.add_stored(ident, value)
    if len(cache) > 64:  # a long-lived connection that wrote many runs: keep the recent ones
        cache.clear()
    cache[run_id] = values
    return values


def run_texts(connection: Connection, run_id: int) -> compact_deadlocks.RunTexts:
    """The run's deadlock dictionary: the connection's copy if the database holds exactly as many texts,
    otherwise read from the database (and kept on the connection). Texts are only ever added, so an equal
    count is the same dictionary."""
    cache = connection.info.setdefault("deadlock_texts", {})
    stored = connection.execute(select(func.count()).select_from(DeadlockText)
                                .where(DeadlockText.run_id == run_id)).scalar_one()
    texts = cache.get(run_id)
    if texts is not None and texts.size == stored:
        return texts
    texts = compact_deadlocks.RunTexts()
    for ident, value in connection.execute(select(DeadlockText.id, DeadlockText.value)
                                           .where(DeadlockText.run_id == run_id)):
        texts.add_stored(ident, value)
    if len(cache) > 64:  # a long-lived connection that wrote many runs: keep the recent ones
        cache.clear()
    cache[run_id] = texts
    return texts


def bulk_insert(connection: Connection, table: str, columns: tuple[str, ...], rows: Sequence[tuple],
                rows_per_statement: int | None = None) -> None:
    """INSERT ``rows`` through the DBAPI cursor's executemany, ``rows_per_statement`` rows per statement
    (default: as many as :data:`PARAMETERS_PER_STATEMENT` values allow).

    Falls back to SQLAlchemy Core for drivers whose parameter style we do not render.
    """
    if not rows:
        return
    mark = _placeholder(connection.dialect.paramstyle)
    if mark is None:  # pragma: no cover - only for drivers other than sqlite3 / psycopg
        model_table = {t.name: t for t in _tables()}[table]
        connection.execute(insert(model_table), [dict(zip(columns, row)) for row in rows])
        return
    if isinstance(rows, compact.CompactRows):  # the parameters cut straight from its array, part by part
        for width, part in rows.parts():
            _execute_rows(connection, mark, table, columns[:width], part, rows_per_statement)
        return
    _execute_rows(connection, mark, table, columns, rows, rows_per_statement)


def _execute_rows(connection: Connection, mark: str, table: str, columns: tuple[str, ...], rows,
                  rows_per_statement: int | None) -> None:
    """INSERT ``rows`` (tuples, or an int64 array) in statements of ``rows_per_statement`` rows.

    An array's parameters are made Python ints :data:`STATEMENTS_PER_CALL` statements at a time, not all at
    once: a batch's ~800 000 ints would be ~25 MB of objects alive together, the memory faulted in afresh
    each batch, where a few hundred kB are reused from the processor's cache."""
    width = len(columns)
    one = "(" + ", ".join([mark] * width) + ")"
    head = f"INSERT INTO {table} ({', '.join(columns)}) VALUES "
    k = max(1, PARAMETERS_PER_STATEMENT // width if rows_per_statement is None else rows_per_statement)
    whole = len(rows) - len(rows) % k if k > 1 else 0
    cursor = connection.connection.cursor()
    try:
        if isinstance(rows, np.ndarray):  # the flat parameters of k rows are a reshape of the array
            step = k * STATEMENTS_PER_CALL
            for start in range(0, whole, step):
                cursor.executemany(head + ", ".join([one] * k),
                                   rows[start:min(start + step, whole)].reshape(-1, k * width).tolist())
            rest = rows[whole:].tolist()
        else:
            flat = [tuple(chain.from_iterable(rows[i:i + k])) for i in range(0, whole, k)]
            if flat:
                cursor.executemany(head + ", ".join([one] * k), flat)
            rest = rows[whole:]
        if rest:
            cursor.executemany(head + one, rest)
    finally:
        cursor.close()


def _tables() -> list[Any]:  # pragma: no cover - fallback path only
    from truss_des.db.models import Base

    return list(Base.metadata.tables.values())
