"""The database side of a replay (:mod:`truss_des.replay`): what is stored of a run, read for the comparison,
and the changes of the one transaction that stores a replayed trace.

Nothing here simulates. The fired rules are only counted here (through the ``fired_rules`` table, or a view
of that name) and written only through :func:`truss_des.db.writer.write_entries`, the writer of every run,
so this module works whatever stores them.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import Connection, bindparam, delete, func, select, update

from truss_des.db.database import Database
from truss_des.db.models import (
    Deadlock,
    DeadlocksWide,
    DeadlockSnapshot,
    DeadlockWait,
    DeadlockWaitsWide,
    FiredRule,
    Iteration,
    Run,
    RuleStrength,
)
from truss_des.db.writer import DEADLOCK_COLUMNS, ITERATION_COLUMNS, WAIT_COLUMNS, write_entries
from truss_des.errors import StoreError
from truss_des.vocabulary import TraceLevel

StoredRule = namedtuple("StoredRule", "hosv rule_id condition action initial_strength final_strength")


# -- what is stored of a run ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class StoredRun:
    """The ``runs`` row of the run to replay: what rebuilds it and what says who computed it."""

    id: int
    status: str
    config: dict
    fingerprint: str
    package_version: str
    git_commit: str | None
    trace_level: str | None
    iterations: int  # iteration rows stored (1..iterations: stored batches hold whole iterations, in order)
    convergence_iteration: int | None
    frozen_at: int | None


@dataclass
class StoredTrace:
    """What is stored of iterations 1..``last`` of a run, as the writer's row tuples (for the comparison)."""

    iterations: dict[int, tuple] = field(default_factory=dict)  # number -> ITERATION_COLUMNS row
    deadlocks: dict[int, tuple] = field(default_factory=dict)  # number -> DEADLOCK_COLUMNS row
    waits: dict[int, list[tuple]] = field(default_factory=dict)  # number -> WAIT_COLUMNS rows by HOSV
    fired: dict[int, int] = field(default_factory=dict)  # number -> fired-rule rows stored (absent: none)
    rules: list[StoredRule] = field(default_factory=list)


def stored_run(conn: Connection, run_id: int) -> StoredRun:
    """The run's row, or :class:`LookupError` with a message naming the runs the database holds."""
    runs = Run.__table__
    row = conn.execute(select(runs.c.id, runs.c.status, runs.c.config, runs.c.config_fingerprint,
                              runs.c.package_version, runs.c.git_commit, runs.c.trace_level,
                              runs.c.convergence_iteration, runs.c.frozen_at).where(runs.c.id == run_id)).first()
    if row is None:
        low, high, count = conn.execute(select(func.min(runs.c.id), func.max(runs.c.id), func.count())).one()
        there = "no runs" if not count else f"{count} run{'s' if count != 1 else ''} (ids {low}–{high})"
        raise LookupError(f"no run {run_id} in this database; it holds {there}")
    its = Iteration.__table__
    count = conn.scalar(select(func.count()).select_from(its).where(its.c.run_id == run_id)) or 0
    return StoredRun(id=row.id, status=row.status, config=row.config or {}, fingerprint=row.config_fingerprint,
                     package_version=row.package_version, git_commit=row.git_commit, trace_level=row.trace_level,
                     iterations=count, convergence_iteration=row.convergence_iteration, frozen_at=row.frozen_at)


def stored_trace(conn: Connection, run_id: int, last: int) -> StoredTrace:
    """Iteration, deadlock, wait and rule rows of iterations 1..``last``, and how many fired rows each has.

    Fired rules are only counted (through the ``fired_rules`` table or view, whatever stores them)."""
    its, heads, waits, fired = Iteration.__table__, Deadlock.__table__, DeadlockWait.__table__, FiredRule.__table__
    trace = StoredTrace()
    query = select(*(its.c[name] for name in ITERATION_COLUMNS)).where(its.c.run_id == run_id, its.c.number <= last)
    trace.iterations = {row[1]: tuple(row) for row in conn.execute(query)}
    query = select(*(heads.c[name] for name in DEADLOCK_COLUMNS)).where(heads.c.run_id == run_id,
                                                                        heads.c.iteration <= last)
    trace.deadlocks = {row[1]: tuple(row) for row in conn.execute(query)}
    query = (select(*(waits.c[name] for name in WAIT_COLUMNS))
             .where(waits.c.run_id == run_id, waits.c.iteration <= last).order_by(waits.c.iteration, waits.c.hosv))
    for row in conn.execute(query):
        trace.waits.setdefault(row[1], []).append(tuple(row))
    query = (select(fired.c.iteration, func.count()).where(fired.c.run_id == run_id, fired.c.iteration <= last)
             .group_by(fired.c.iteration))
    trace.fired = {number: count for number, count in conn.execute(query)}
    rules = RuleStrength.__table__
    query = select(rules.c.hosv, rules.c.rule_id, rules.c.condition, rules.c.action, rules.c.initial_strength,
                   rules.c.final_strength).where(rules.c.run_id == run_id).order_by(rules.c.hosv, rules.c.rule_id)
    trace.rules = [StoredRule(*row) for row in conn.execute(query)]
    return trace


# -- the replay's transaction ----------------------------------------------------------------------

def prepare_replay(conn: Connection, run_id: int, todo: list[int]) -> None:
    """In the replay's transaction, first: the rows of ``todo`` that are stored (the iteration rows; the
    deadlock and wait rows at level ``iterations``) are deleted, children first, to be written again —
    equal, checked — with their fired rules by :func:`write_entries`, which writes whole iterations.

    Nothing of another iteration is touched, and the fired rules of ``todo`` are checked to be still
    absent under the write lock (on PostgreSQL the run's row is locked: one replay of a run at a time)."""
    its, fired, runs = Iteration.__table__, FiredRule.__table__, Run.__table__
    # the deadlock rows are stored in these (the views deadlocks and deadlock_waits read them); the run's
    # deadlock_texts stay: the rows written again are equal, so they use the same texts
    stored = [DeadlockWaitsWide.__table__, DeadlocksWide.__table__, DeadlockSnapshot.__table__]
    conn.execute(select(runs.c.id).where(runs.c.id == run_id).with_for_update())
    present = conn.scalars(select(fired.c.iteration).where(
        fired.c.run_id == run_id, fired.c.iteration.between(todo[0], todo[-1])).group_by(fired.c.iteration))
    if set(todo).intersection(present):
        raise StoreError(f"run {run_id}: another replay stored fired rules of these iterations meanwhile; "
                         "nothing was written, run the command again")
    for start in range(0, len(todo), 500):
        chunk = todo[start:start + 500]
        for table, column in (*((t, t.c.iteration) for t in stored), (its, its.c.number)):
            conn.execute(delete(table).where(table.c.run_id == run_id, column.in_(chunk)))


def iterations_without_trace(conn: Connection, run_id: int) -> list[int]:
    """The run's iterations that fired rules but have none stored, in order."""
    its, fired = Iteration.__table__, FiredRule.__table__
    stored = select(fired.c.iteration).where(fired.c.run_id == its.c.run_id, fired.c.iteration == its.c.number)
    return list(conn.scalars(select(its.c.number).where(its.c.run_id == run_id, its.c.fired_count > 0,
                                                        ~stored.exists()).order_by(its.c.number)))


def lacking_trace(conn: Connection, run_id: int, numbers: list[int]) -> list[int]:
    """Which of the iterations ``numbers`` have no fired rules stored, one indexed look-up each.

    Why not one query: the view ``fired_rules`` is a UNION ALL, into which SQLite pushes a constant
    ``run_id``/``iteration`` filter (the key of its tables) but neither a correlated one nor a GROUP BY,
    which then decode every stored firing — 0.7 s for a 1000-iteration run, against ~20 ms for a
    thousand look-ups."""
    fired = FiredRule.__table__
    one = (select(fired.c.iteration).where(fired.c.run_id == bindparam("run"), fired.c.iteration == bindparam("number"))
           .limit(1))
    return [number for number in numbers if conn.execute(one, {"run": run_id, "number": number}).first() is None]


def finish_replay(conn: Connection, run_id: int, lacking: list[int] | None = None) -> None:
    """In the replay's transaction, last: once every iteration of the run has its fired rules, its
    ``trace_level`` becomes ``full`` — it then holds exactly what a run stored in full holds.

    ``lacking``: the iterations outside the replay that had no fired rules when it read the run (None: not
    known, every iteration is looked at). Only they can lack them still — stored fired rules are never
    removed from a finished run, and the replay wrote its own — so only they are looked up, under the lock."""
    runs = Run.__table__
    if not (iterations_without_trace(conn, run_id) if lacking is None else lacking_trace(conn, run_id, lacking)):
        conn.execute(update(runs).where(runs.c.id == run_id, runs.c.trace_level.is_distinct_from(
            TraceLevel.FULL.value)).values(trace_level=TraceLevel.FULL.value))


def check_writable(database: Database) -> None:
    """Refuse, as a store would, a database the replay could not write (read-only, another schema): a write
    that changes nothing, before anything is simulated."""
    with database.connect(check_schema=True, doing="storing the replayed trace in"):
        pass


def write_replayed(database: Database, run_id: int, todo: list[int], entries: list,
                   progress: Callable[[str, int, int], None] | None = None, lacking: list[int] | None = None) -> int:
    """The in-process form of the replay's transaction: :func:`prepare_replay`, the entries through
    :func:`write_entries` (a hundred iterations at a time, reported to ``progress``), :func:`finish_replay`,
    committed together (``lacking``: as :func:`finish_replay` takes it). Returns the fired-rule rows written."""
    fired = 0
    with database.connect(doing="storing the replayed trace in") as conn, conn.begin():
        prepare_replay(conn, run_id, todo)
        for start in range(0, len(entries), 100):
            fired += write_entries(conn, entries[start:start + 100])
            if progress is not None:
                progress("writing", min(start + 100, len(entries)), len(entries))
        finish_replay(conn, run_id, lacking)
    return fired
