"""RunStore: the :class:`~truss_des.runner.RunSink` that keeps runs in the experiment database.

Other parts of the project code against exactly this surface: :func:`open_store`, ``begin_sweep``,
``begin_run``, ``add_iteration``, ``finish_run``, ``mark_interrupted``, ``completed_run_keys`` and
``run_summaries``.

The store holds one connection for its lifetime (SQLite allows one writer at a time; parallel sweep
workers each hold their own store and queue on the busy timeout). Every write happens inside one
transaction (``BEGIN IMMEDIATE`` on SQLite), so a run's rows are always whole iterations, and its
``status`` column says how far it got: ``running`` while (or if the process died while) it runs,
then ``complete``, ``interrupted`` or ``failed``.

With ``open_store(..., background=True)`` the iterations' rows are committed by a writer process of
their own (:mod:`truss_des.db.background`) while the run goes on; the store keeps its connection for
everything else and, before it writes or reads anything itself (``begin_run``, ``finish_run``, ``flush``,
queries, ``close``), waits until the writer has committed every batch it was handed. The guarantees
above hold unchanged: batches are whole iterations, each one transaction, and a cut-short run's
``iterations`` is counted from what is stored.
"""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Iterable, Iterator
from datetime import datetime, timezone
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, delete, func, insert, select, update
from sqlalchemy.exc import IntegrityError

from truss_des.config import Config, fingerprint
from truss_des.db.background import BackgroundWriter
from truss_des.db.database import Database, Target
from truss_des.db.engine import DATABASE_ERRORS, make_scratch, translate
from truss_des.db.models import (
    RUN_STATUSES,
    DeadlockSnapshot,
    DeadlocksWide,
    DeadlockText,
    DeadlockWaitsWide,
    DeltaValue,
    Fault,
    FiredCompact,
    FiredRuleWide,
    Iteration,
    Run,
    RuleStrength,
    StrengthValue,
    Sweep,
)
from truss_des.db.writer import TraceWriter
from truss_des.errors import StoreError
from truss_des.sim.records import SUMMARY_COLUMNS, IterationRecord, RunSummary, summary_columns
from truss_des.trace import DEFAULT_TRACE, check_trace


def _now() -> datetime:
    """Naive UTC: the same value on SQLite and PostgreSQL (``timestamp without time zone``)."""
    return datetime.now(timezone.utc).replace(tzinfo=None)


@lru_cache(maxsize=1)
def package_version() -> str:
    try:
        return version("truss-des")
    except PackageNotFoundError:  # pragma: no cover - running from a tree that is not installed
        return "unknown"


@lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit of the source tree the package runs from, or None (installed wheel, no git)."""
    here = Path(__file__).resolve().parent
    try:
        done = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    commit = done.stdout.strip()
    return commit if done.returncode == 0 and len(commit) >= 7 else None


def run_columns(config: Config) -> dict[str, Any]:
    """The parameters stored as their own columns (all of them are also in ``runs.config``)."""
    return {
        "method": config.learning.method, "hosv": config.hosv, "seed": config.seed,
        "r": config.learning.R, "g": config.learning.G, "firing": config.rules.firing,
        "rule_set": config.rules.rule_set, "deadlock_period": effective_deadlock_period(config),
        "max_steps": config.iteration.max_steps, "max_iterations": config.convergence.max_iterations,
        "triangles": config.truss.triangles, "bay_capacity": config.space.bay_capacity,
    }


def effective_deadlock_period(config: Config) -> int:
    """The period the run used: the configured one, or the default the configuration derives."""
    derived = getattr(config, "deadlock_period", None)
    return derived if derived is not None else config.iteration.deadlock_period


class RunStore:
    """Runs, their iterations and traces in one database; use through :func:`open_store`.

    Every run it stores is stored at the store's trace level (``trace``, :mod:`truss_des.trace`),
    recorded in ``runs.trace_level``; its writer leaves out the rows the level does not keep."""

    def __init__(self, database: Database, connection: Connection, closer: contextlib.ExitStack,
                 writer: TraceWriter, background: BackgroundWriter | None = None) -> None:
        self.database = database
        self.engine = connection.engine
        self._conn = connection
        self._closer = closer  # leaves the Database.connect() block: closes the connection, disposes the engine
        self._writer = writer
        self._background = background
        self.trace = writer.trace

    # -- plumbing -------------------------------------------------------------------------------

    @contextlib.contextmanager
    def _transaction(self, doing: str, *, read: bool = False, retry_conflicts: bool = False) -> Iterator[Connection]:
        """One transaction; database errors become StoreError. Reads skip SQLite's write lock.

        With ``retry_conflicts`` an IntegrityError is passed on so the caller can retry a
        get-or-create that raced another worker.
        """
        if self._conn.closed:
            raise StoreError("the store is closed")
        self._conn.info["deferred"] = read
        try:
            with self._conn.begin():
                yield self._conn
        except IntegrityError as exc:
            if retry_conflicts:
                raise
            raise translate(exc, self.database, doing) from None
        except DATABASE_ERRORS as exc:
            raise translate(exc, self.database, doing) from None
        finally:
            self._conn.info["deferred"] = False

    def _flush(self, connection: Connection) -> None:
        self._writer.write(connection)

    def _hand_over(self) -> None:
        """A batch is due: write it now, or hand it to the background writer without waiting."""
        if self._background is None:
            self.flush()
        elif self._writer.pending:
            if not self._background.holds(self._writer.entries()):  # else handed, then cut before forgotten
                self._background.submit(self._writer.entries())
            self._writer.written()

    def flush(self) -> None:
        """Write every buffered iteration now, in one transaction (with a background writer: hand them
        over and wait until it has committed everything; its failure is raised here)."""
        if self._background is not None:
            self._hand_over()
            self._background.wait()
            return
        if self._writer.pending:
            with self._transaction("writing iterations to"):
                self._writer.write(self._conn)
            self._writer.written()

    # -- the API --------------------------------------------------------------------------------

    def begin_sweep(self, name: str, spec: dict, root_seed: int) -> int:
        """The id of the sweep with this spec and root seed, creating it on first use (resumable)."""
        key = fingerprint({"spec": spec, "root_seed": root_seed})
        for _ in range(2):  # a concurrent worker may create it between our select and insert
            try:
                with self._transaction("recording the sweep in", retry_conflicts=True) as conn:
                    found = conn.scalar(select(Sweep.id).where(Sweep.spec_fingerprint == key))
                    if found is not None:
                        return found
                    result = conn.execute(insert(Sweep).values(
                        name=name, spec=spec, spec_fingerprint=key, root_seed=root_seed, created_at=_now()))
                    return result.inserted_primary_key[0]
            except IntegrityError:
                continue
        raise StoreError(f"could not record sweep {name!r} in {self.database.shown}")  # pragma: no cover

    def begin_run(self, config: Config, *, sweep_id: int | None = None, run_key: str | None = None) -> int:
        """Insert a run with status 'running'; a not-complete run with the same key is replaced."""
        self.flush()
        values = dict(
            sweep_id=sweep_id, run_key=run_key, status="running", **run_columns(config), config=config.to_dict(),
            config_fingerprint=config.fingerprint(), package_version=package_version(), git_commit=git_commit(),
            started_at=_now(), trace_level=self.trace,
        )
        with self._transaction("starting a run in") as conn:
            if run_key is not None:
                self._replace_unfinished(conn, run_key)
            return conn.execute(insert(Run).values(**values)).inserted_primary_key[0]

    def _replace_unfinished(self, conn: Connection, run_key: str) -> None:
        row = conn.execute(select(Run.id, Run.status).where(Run.run_key == run_key)).first()
        if row is None:
            return
        if row.status == "complete":
            raise StoreError(f"run {run_key!r} is already stored complete (run {row.id}) in {self.database.shown}; "
                             "it is not run again")
        delete_run(conn, row.id)

    def add_iteration(self, run_id: int, record: IterationRecord) -> None:
        """Buffer one iteration; the buffer is written in one transaction when a batch is due."""
        self._writer.add(run_id, record)
        if self._writer.due():
            self._hand_over()
        elif self._background is not None:
            self._background.pump()

    def finish_run(self, run_id: int, summary: RunSummary | None, status: str, wall_time: float) -> None:
        """Write buffered iterations, the summary, the rule strengths and the final status; commit.

        With a background writer, first wait until it has committed every batch it was handed. For a
        run cut short a failure of the writer does not prevent recording the status (counted from what
        is stored; iterations after a lost batch are dropped, so the stored ones have no gap); the
        failure is raised afterwards unless a store call raised it already.
        """
        if status not in RUN_STATUSES:
            raise ValueError(f"unknown run status {status!r}; allowed: {', '.join(RUN_STATUSES)}")
        failure = None
        if self._background is not None:
            if self._background.holds(self._writer.entries()):
                self._writer.written()  # an interruption came between handing them over and forgetting them
            if status == "complete":
                self._background.wait()
            else:
                failure = self._background.settle()
                if self._background.failure() is not None:
                    self._writer.written()
        values: dict[str, Any] = {"status": status, "finished_at": _now(), "wall_time": wall_time}
        if summary is not None:
            values.update(summary_columns(summary))
        with self._transaction("finishing a run in") as conn:
            self._writer.write(conn)
            if status != "complete":  # cut short: count what is stored, wherever the interruption landed
                values["iterations"] = conn.scalar(
                    select(func.count()).select_from(Iteration).where(Iteration.run_id == run_id))
            conn.execute(update(Run).where(Run.id == run_id).values(**values))
            if summary is not None and summary.rules:
                conn.execute(delete(RuleStrength).where(RuleStrength.run_id == run_id))
                conn.execute(insert(RuleStrength), [
                    {"run_id": run_id, "hosv": r.hosv, "rule_id": r.rule_id, "condition": r.condition,
                     "action": r.action, "initial_strength": r.initial_strength, "final_strength": r.final_strength}
                    for r in summary.rules
                ])
        self._writer.written()
        if failure is not None:
            raise failure

    def mark_interrupted(self, run_keys: Iterable[str]) -> int:
        """Mark ``interrupted`` every run of ``run_keys`` still ``running`` (cut short where it could not
        mark itself), each with ``iterations`` counted from what is stored, in the transaction that
        changes its status; buffered iterations are written first. Returns the number of runs marked."""
        self.flush()
        with self._transaction("marking interrupted runs in") as conn:
            return mark_interrupted(conn, run_keys)

    def completed_run_keys(self, keys: Iterable[str]) -> set[str]:
        """Which of ``keys`` are stored with status 'complete' (a resumed sweep skips those)."""
        wanted = list(dict.fromkeys(keys))
        self.flush()
        found: set[str] = set()
        with self._transaction("reading runs from", read=True) as conn:
            for start in range(0, len(wanted), 500):
                chunk = wanted[start:start + 500]
                query = select(Run.run_key).where(Run.run_key.in_(chunk), Run.status == "complete")
                found.update(conn.scalars(query))
        return found

    def run_summaries(self, sweep_id: int) -> list[dict[str, Any]]:
        """One dict per run of the sweep, in run order: key, status, parameters and summary columns."""
        self.flush()
        columns = [Run.id.label("run_id"), Run.run_key, Run.status, Run.method, Run.hosv, Run.seed,
                   Run.config_fingerprint, Run.wall_time] + [getattr(Run, name) for name in SUMMARY_COLUMNS]
        with self._transaction("reading runs from", read=True) as conn:
            rows = conn.execute(select(*columns).where(Run.sweep_id == sweep_id).order_by(Run.id))
            return [dict(row._mapping) for row in rows]

    # -- lifetime -------------------------------------------------------------------------------

    def close(self) -> None:
        """Write what is buffered, then release the connection (SQLite checkpoints its WAL here).

        A background writer is first let commit everything and exit; a failure of it that no store
        call has raised yet is raised here, after the connection is released."""
        failure = None
        try:
            if self._conn.closed:
                pass
            elif self._background is None:
                self.flush()
            elif self._background.failure() is None:  # after a failure there is nothing left to hand over
                self._hand_over()
        finally:
            if self._background is not None:  # it exits first, so our connection is the last to close
                background, self._background = self._background, None
                failure = background.close()
            self._closer.close()
        if failure is not None:
            raise failure

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
            return
        with contextlib.suppress(StoreError):  # keep the original exception, not a follow-up one
            self.close()
        if not self._conn.closed:  # pragma: no cover - close failed before releasing
            self._conn.close()


def delete_run(conn: Connection, run_id: int) -> None:
    """Remove a run and every row that belongs to it, children first (no reliance on cascades)."""
    for model in (Fault, DeadlockWaitsWide, DeadlocksWide, DeadlockSnapshot, DeadlockText, FiredCompact,
                  FiredRuleWide, StrengthValue, DeltaValue, Iteration, RuleStrength):
        conn.execute(delete(model).where(model.run_id == run_id))
    conn.execute(delete(Run).where(Run.id == run_id))


def mark_interrupted(conn: Connection, run_keys: Iterable[str]) -> int:
    """In the caller's transaction: every run of ``run_keys`` whose status is still ``running`` becomes
    ``interrupted`` with ``iterations`` = the iterations stored for it, counted in this transaction.

    A ``running`` row is never a finished run: ``finish_run`` writes a run's summary and its status
    ``complete`` in one transaction (and a merged run file carries both), so only the status needs
    changing here, and its summary columns other than ``iterations`` stay empty. On PostgreSQL the rows
    are locked first (``FOR UPDATE`` waits for any transaction still inserting iterations of them, whose
    foreign-key check holds a share lock on the run), so the count is the one the status change sees.
    Returns the number of runs marked.
    """
    wanted = list(dict.fromkeys(run_keys))
    stored = (select(func.count()).select_from(Iteration).where(Iteration.run_id == Run.id)
              .correlate(Run).scalar_subquery())
    marked = 0
    for start in range(0, len(wanted), 500):
        chunk = wanted[start:start + 500]
        ids = list(conn.scalars(select(Run.id).where(Run.run_key.in_(chunk), Run.status == "running")
                                .order_by(Run.id).with_for_update()))
        if ids:
            marked += conn.execute(update(Run).where(Run.id.in_(ids), Run.status == "running").values(
                status="interrupted", iterations=stored, finished_at=_now())).rowcount
    return marked


def mark_interrupted_in(target: Target, run_keys: Iterable[str]) -> int:
    """:func:`mark_interrupted` on a connection of its own, in one transaction (for cleanup code that
    cannot rely on a store's connection, e.g. after an interruption landed in one of its calls)."""
    database = Database.of(target)
    with database.connect(must_exist=True, doing="marking interrupted runs in") as connection, connection.begin():
        return mark_interrupted(connection, run_keys)


def open_store(target: Target, *, batch_rows: int | None = None, batch_seconds: float | None = None,
               background: bool = False, trace: str = DEFAULT_TRACE, scratch: bool = False) -> RunStore:
    """Open (creating at the current schema if new) the database ``target`` for storing runs.

    ``target`` is a :class:`~truss_des.db.database.Database`, a SQLite file path or any SQLAlchemy URL.
    Refuses, with a StoreError that says what to do, anything it cannot safely write to: see
    :mod:`truss_des.db.database`, :mod:`truss_des.db.engine` and :mod:`truss_des.db.migrate` for the cases.

    ``background=True`` commits the iterations from a writer process of its own (see
    :mod:`truss_des.db.background`), in smaller batches by default (10 000 rows or 0.5 s instead of
    50 000 rows or 2 s) so the writer works while the run goes on. It is a speed-up, not a
    requirement: an in-memory SQLite database (which no other process can see), or a writer process
    that cannot be started, gives the in-process writer.

    ``trace`` is the level its runs are stored at (``full``, ``iterations`` or ``outcomes``; see
    :mod:`truss_des.trace`); an unknown level is a ConfigError before the database is opened.

    ``scratch=True`` is for a SQLite file that only this store writes and nobody needs after a crash of the
    machine, a sweep worker's run file (:func:`truss_des.db.engine.make_scratch`: no fsync); it has no
    background writer.
    """
    trace = check_trace(trace)
    if scratch and background:
        raise ValueError("a scratch store has no background writer")
    database = Database.of(target)
    use_background = background and not database.in_memory
    if batch_rows is None:
        batch_rows = 10_000 if use_background else 50_000
    if batch_seconds is None:
        batch_seconds = 0.5 if use_background else 2.0
    closer = contextlib.ExitStack()
    connection = closer.enter_context(database.connect(check_schema=True, doing="opening"))
    if scratch:
        try:
            make_scratch(connection)
        except DATABASE_ERRORS as exc:
            closer.close()
            raise translate(exc, database, "opening") from None
    writer = None
    if use_background:
        try:
            writer = BackgroundWriter(database)
        except (OSError, ValueError):  # no processes left under ulimit, no pass_fds (Windows): in-process
            writer = None
        except BaseException:  # a KeyboardInterrupt while it started (it stopped its child)
            closer.close()
            raise
    return RunStore(database, connection, closer, TraceWriter(batch_rows, batch_seconds, trace), writer)
