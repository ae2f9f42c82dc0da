"""What a worker does with one run: compute it, and either store it or hand it back to the sweep.

How a finished run reaches the database depends on the database (the *transport*):

* ``direct`` — the worker opens the store itself and writes the run as it goes (PostgreSQL, where
  many writers are normal; and the in-process executor, where the worker *is* the sweep process).
* ``file`` — SQLite has one writer, the sweep process. The worker writes its run into a private,
  temporary SQLite file with the normal store, and returns the file's path; the sweep process copies
  the rows into the main database in one transaction (:mod:`truss_des.db.merge`). The expensive
  part — turning a run into rows — happens in parallel in the workers; the parent's copy is a
  C-level ``INSERT ... SELECT``. Chosen over pickling the records back by measurement:
  ``benchmarks/bench_sweep.py --transports`` and docs/sweep.md give the figures.
* ``bytes`` — the same, for workers on other machines (Dask): the worker returns the file's content.
* ``records`` — the worker returns the :class:`IterationRecord` objects and the parent stores them.
  Kept for the measurement and as the simplest correct fallback.

A run that raises is not fatal to the sweep: its outcome says ``failed`` with the traceback (the
run's partial trace is stored as ``failed``, so the next sweep redoes it). An interruption is not
swallowed.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import socket
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from typing import TYPE_CHECKING

from truss_des.config import Config
from truss_des.errors import EXIT_INTERRUPTED
from truss_des.runner import execute
from truss_des.sim.records import IterationRecord, RunSummary
from truss_des.stopping import WorkerStopper, installed

if TYPE_CHECKING:  # pragma: no cover - the database package is imported only by what opens one
    from truss_des.db.database import Database

TRANSPORTS = ("direct", "file", "bytes", "records")


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run; small and picklable."""

    key: str
    config: Config
    sweep_id: int | None
    transport: str
    db: Database | None = None  # for 'direct': the database the worker writes to (it pickles)
    scratch: str | None = None  # for 'file': the sweep's scratch directory (same machine)
    # the sweep's trace level (truss_des.trace): the worker's own store leaves out what it does not keep,
    # so a run file ('file', 'bytes') or a worker's own writes ('direct') hold only the level's rows
    trace: str = "full"


@dataclass(frozen=True)
class RunOutcome:
    """What came back from a worker. Exactly one of run_id / part / payload / records is set on success."""

    key: str
    status: str  # 'complete', 'failed', or 'stored' (found complete in the database on a retry)
    summary: RunSummary | None
    wall_time: float
    fired_rules: int
    iterations: int
    run_id: int | None = None
    part: str | None = None
    payload: bytes | None = None
    records: tuple[IterationRecord, ...] | None = None
    error: str | None = None
    worker: str = ""


class _Collector:
    """A sink that keeps the records in memory (the 'records' transport)."""

    def __init__(self) -> None:
        self.records: list[IterationRecord] = []

    def begin_run(self, config, *, sweep_id=None, run_key=None) -> int:  # noqa: ARG002 - sink protocol
        return 0

    def add_iteration(self, run_id: int, record: IterationRecord) -> None:  # noqa: ARG002
        self.records.append(record)

    def finish_run(self, run_id, summary, status, wall_time) -> None:  # noqa: ARG002
        pass


_template_path: Path | None = None  # this process's empty database at the current schema (_template)


def init_worker() -> None:
    """Process-pool initializer: the sweep process alone decides when to stop (:class:`WorkerStopper`:
    Ctrl-C ignored, SIGTERM unwinds the run in progress once, and the worker dies with its sweep).

    SQLAlchemy logs an exception raised while it closes a connection, traceback and all, and then
    re-raises it; SIGTERM's KeyboardInterrupt lands there often (each SQLite transaction closes its
    connection) and is handled like anywhere else, so it is not logged as an error.
    """
    stop = WorkerStopper().install()
    from sqlalchemy.pool import NullPool, QueuePool  # the pools of the store's engines (truss_des.db.engine)

    stop.quiet_loggers(f"{pool.__module__}.{pool.__name__}" for pool in (NullPool, QueuePool))


def _template() -> Path:
    """An empty database at the current schema, made once per worker process and copied per run.

    Creating a schema runs the migrations (tens to hundreds of ms); copying a file takes microseconds.
    """
    global _template_path
    if _template_path is None:
        from truss_des.db.store import open_store

        folder = tempfile.mkdtemp(prefix="truss-des-worker-")
        atexit.register(shutil.rmtree, folder, True)
        path = Path(folder) / "template.db"
        with open_store(str(path)):
            pass
        _template_path = path
    return _template_path


def _new_part(folder: Path, key: str) -> Path:
    part = folder / f"run-{key}-{os.getpid()}-{time.monotonic_ns()}.db"
    shutil.copyfile(_template(), part)
    return part


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def compute(task: RunTask, store=None) -> RunOutcome:
    """Run ``task`` and deliver it by its transport; ``store`` is the open store for in-process runs.

    The run stops on the stopper this process installed (a pool worker's, or the sweep command's for
    in-process runs): see :mod:`truss_des.stopping`."""
    stop = installed()
    with stop.running() if stop is not None else contextlib.nullcontext():
        try:
            return _compute(task, store)
        except KeyboardInterrupt:
            if store is None and isinstance(stop, WorkerStopper):
                os._exit(EXIT_INTERRUPTED)  # a pool worker told to stop: the run is marked, leave now
            raise


def _compute(task: RunTask, store) -> RunOutcome:
    if task.transport == "direct":
        if store is not None:
            return _run(task, store)
        from truss_des.db.store import open_store

        with open_store(task.db, trace=task.trace) as own:
            if own.completed_run_keys([task.key]):
                # a retry of a run whose worker stored it and then died before reporting back:
                # it is in the database already, exactly once; say so instead of failing on the key
                return RunOutcome(task.key, "stored", None, 0.0, 0, 0, worker=_worker_name())
            return _run(task, own)
    if task.transport == "records":
        collector = _Collector()
        outcome = _run(task, collector)
        return _replace(outcome, run_id=None, records=tuple(collector.records))
    if task.transport == "file":
        return _run_into_file(task, Path(task.scratch), keep=True)
    if task.transport == "bytes":
        folder = Path(tempfile.mkdtemp(prefix="truss-des-part-"))
        try:
            return _run_into_file(task, folder, keep=False)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    raise ValueError(f"unknown transport {task.transport!r}; known: {', '.join(TRANSPORTS)}")


def _run_into_file(task: RunTask, folder: Path, keep: bool) -> RunOutcome:
    from truss_des.db.store import open_store

    part = _new_part(folder, task.key)
    try:
        # the main database's sweep row is not in this file; nobody needs the file after a crash (scratch)
        with open_store(str(part), trace=task.trace, scratch=True) as own:
            outcome = _run(task, own, sweep_id=None)
    except KeyboardInterrupt:
        if not keep:
            part.unlink(missing_ok=True)
        raise  # kept: the file holds the run marked 'interrupted'; the sweep process stores it (sweep.py)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    if keep:
        return _replace(outcome, run_id=None, part=str(part))
    data = part.read_bytes()
    part.unlink(missing_ok=True)
    return _replace(outcome, run_id=None, payload=data)


def _replace(outcome: RunOutcome, **changes) -> RunOutcome:
    from dataclasses import replace

    return replace(outcome, **changes)


def _run(task: RunTask, sink, sweep_id: int | None | str = "task") -> RunOutcome:
    """``execute`` with failure as a value: a crashing run is recorded, not fatal to the sweep."""
    started = time.perf_counter()
    sweep = task.sweep_id if sweep_id == "task" else sweep_id
    try:
        result = execute(task.config, sink, sweep_id=sweep, run_key=task.key, stop=installed())
    except Exception:  # noqa: BLE001 - any model error becomes this run's 'failed' outcome
        return RunOutcome(task.key, "failed", None, time.perf_counter() - started, 0, 0,
                          error=traceback.format_exc(limit=8), worker=_worker_name())
    return RunOutcome(task.key, "complete", result.summary, result.wall_time, result.fired_rules,
                      result.summary.iterations, run_id=result.run_id, worker=_worker_name())
