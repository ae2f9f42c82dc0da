"""A sweep as library functions: plan the runs, execute what is missing, collect the results.

The command line (``truss-des sweep``) only parses options and prints; everything a sweep decides
is here, so notebooks and tests drive sweeps the same way.

Exactly once. Every run has a key (the fingerprint of its resolved configuration, unique in the
``runs`` table). Planning asks the database which keys are already ``complete`` and skips them; every
other run is computed, and storing it goes through ``begin_run``, which removes a stale
``running``/``interrupted``/``failed`` run of the same key first. A run's rows are committed with its
final status, so after ``kill -9`` or a power cut the database holds complete runs and at most a few
unfinished ones, which the next invocation of the same command redoes. Nothing depends on which
worker computed what: a run's seed comes from the sweep's root seed and its replicate
(:mod:`truss_des.sweep.seeds`).

Who writes. SQLite has one writer, so the sweep process does all writes: workers return each run
as a private SQLite file that the database package merges in one transaction (:mod:`truss_des.db.merge`).
With a server database (PostgreSQL) every worker opens its own store and writes its own runs.

The database is a :class:`~truss_des.db.database.Database` value from here down: :func:`run_sweep`,
:func:`preview` and :func:`collect` accept a path or URL too and make the value once; everything they
call, and every worker, gets that value.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from truss_des.config import ConfigError
from truss_des.errors import StoreError
from truss_des.sweep.executors import WorkerLost, make_executor
from truss_des.sweep.grid import PlannedRun, SweepSpec, expand
from truss_des.sweep.worker import RunOutcome, RunTask, compute

if TYPE_CHECKING:  # pragma: no cover - imported where used, so that the CLI starts without SQLAlchemy
    from truss_des.db.database import Database, Target

RETRIES_AFTER_WORKER_LOSS = 1


@dataclass(frozen=True)
class Plan:
    """The runs of a sweep, split into those to compute and those already complete in the database."""

    spec: SweepSpec
    runs: list[PlannedRun]
    stored: frozenset[str]

    @property
    def todo(self) -> list[PlannedRun]:
        return [run for run in self.runs if run.key not in self.stored]

    @property
    def reused(self) -> list[PlannedRun]:
        return [run for run in self.runs if run.key in self.stored]


@dataclass
class SweepReport:
    """What a sweep did: which runs it reused, computed and failed, and how long it took."""

    plan: Plan
    sweep_id: int | None
    executor: str
    workers: int
    outcomes: dict[str, RunOutcome] = field(default_factory=dict)
    wall_time: float = 0.0

    @property
    def computed(self) -> list[RunOutcome]:
        return [o for o in self.outcomes.values() if o.status in ("complete", "stored")]

    @property
    def failed(self) -> list[RunOutcome]:
        return [o for o in self.outcomes.values() if o.status not in ("complete", "stored")]


def plan(spec: SweepSpec, store) -> Plan:
    """Expand ``spec`` and look up which of its runs are complete in ``store``."""
    runs = expand(spec)
    return Plan(spec, runs, frozenset(store.completed_run_keys([run.key for run in runs])))


def preview(spec: SweepSpec, db: Target) -> Plan:
    """The plan against ``db`` without creating or changing it (``--dry-run``)."""
    from truss_des.db.database import Database

    database = Database.of(db)
    path = database.sqlite_path
    if path is not None and not path.exists():
        return Plan(spec, expand(spec), frozenset())
    from truss_des.db.store import open_store

    with open_store(database) as store:
        return plan(spec, store)


def longest_first(runs: list[PlannedRun]) -> list[PlannedRun]:
    """Submission order: the likely longest runs first, so the sweep does not end on one worker
    finishing a big run while the others idle. Only the tail changes — a run's result does not
    depend on when or where it runs. The estimate is team size x iteration budget x step cap."""
    def cost(run: PlannedRun) -> int:
        config = run.config
        return config.hosv * config.convergence.max_iterations * config.iteration.max_steps

    return sorted(runs, key=cost, reverse=True)


def choose_transport(executor: str, db: Database) -> str:
    """How finished runs reach ``db`` for this executor (see :mod:`truss_des.sweep.worker`)."""
    if executor == "local" or not db.is_sqlite:
        return "direct"
    if db.in_memory:
        raise ConfigError(f"--db {db}: an in-memory SQLite database lives in one process; "
                          "use --executor local or a database file")
    return "bytes" if executor == "dask" else "file"


def run_sweep(
    spec: SweepSpec,
    db: Target,
    *,
    executor: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    transport: str | None = None,
    on_plan: Callable[[Plan], None] | None = None,
    on_result: Callable[[PlannedRun, RunOutcome], None] | None = None,
) -> SweepReport:
    """Compute every run of ``spec`` that ``db`` does not hold complete, and store it there.

    Validation happens before the database is touched: an unusable executor, worker count or
    scheduler address raises :class:`ConfigError` with nothing written.
    """
    started = time.perf_counter()
    pool = make_executor(executor, workers, scheduler)
    from truss_des.db.database import Database

    database = Database.of(db)
    mode = transport or choose_transport(executor, database)
    if mode == "file" and executor == "dask":
        raise ConfigError("transport 'file' needs the workers on this machine; use 'bytes' with Dask")
    from truss_des.db.store import open_store

    # the store of this process stores at the sweep's level what it stores itself (the 'records' transport,
    # the local executor); workers get the level in their RunTask, and a run file merged here carries it
    with (pool, open_store(database, trace=spec.trace) as store,
          tempfile.TemporaryDirectory(prefix="truss-des-sweep-") as scratch):
        sweep_id = store.begin_sweep(spec.name, spec.to_dict(), spec.root_seed)
        the_plan = plan(spec, store)
        report = SweepReport(the_plan, sweep_id, pool.name, pool.workers)
        if on_plan is not None:
            on_plan(the_plan)
        by_key = {run.key: run for run in the_plan.todo}
        tasks = [RunTask(run.key, run.config, sweep_id, mode, database if mode == "direct" else None, scratch,
                         spec.trace)
                 for run in longest_first(the_plan.todo)]
        deliver = _Delivery(store, sweep_id, by_key, Path(scratch))
        fn = partial(compute, store=store) if executor == "local" else compute
        try:
            for attempt in range(1 + RETRIES_AFTER_WORKER_LOSS):
                lost = []
                for task, result in pool.map(fn, tasks):
                    if isinstance(result, WorkerLost) and attempt < RETRIES_AFTER_WORKER_LOSS:
                        lost.append(task)
                        continue
                    outcome = deliver(task, result)
                    report.outcomes[task.key] = outcome
                    if on_result is not None:
                        on_result(by_key[task.key], outcome)
                tasks = lost
                if not tasks:
                    break
        except KeyboardInterrupt:
            pool.abort()
            # a Dask worker writing into a server database goes on with its run and stores it: not cut short
            deliver.salvage([task.key for task in tasks if task.key not in report.outcomes],
                            mark_running=mode != "direct" or pool.abort_stops_runs)
            raise
    report.wall_time = time.perf_counter() - started
    return report


class _Delivery:
    """Stores what a worker returned, by its transport; turns worker exceptions into outcomes."""

    def __init__(self, store, sweep_id: int | None, runs: dict[str, PlannedRun], scratch: Path) -> None:
        self.store, self.sweep_id, self.runs, self.scratch = store, sweep_id, runs, scratch
        self.database: Database = store.database
        self.main = self.database.sqlite_path  # where run files are merged (None: workers write themselves)
        self.reopenable = not self.database.in_memory

    def __call__(self, task: RunTask, result: Any) -> RunOutcome:
        if isinstance(result, (StoreError, ConfigError)):
            raise result  # the database or configuration is unusable: every other run would fail too
        if isinstance(result, BaseException):
            return RunOutcome(task.key, "failed", None, 0.0, 0, 0, error=f"{type(result).__name__}: {result}")
        config = self.runs[task.key].config
        if result.part is not None or result.payload is not None:
            return self._merge(task, result, config)
        if result.records is not None or (task.transport == "records" and result.status == "failed"):
            run_id = self.store.begin_run(config, sweep_id=self.sweep_id, run_key=task.key)
            for record in result.records or ():
                self.store.add_iteration(run_id, record)
            self.store.finish_run(run_id, result.summary, result.status, result.wall_time)
            return _with_run(result, run_id)
        return result

    def salvage(self, keys: list[str], *, mark_running: bool = True) -> None:
        """After an interruption, for the runs of ``keys`` (those with no outcome yet):

        1. store the runs left in files in the scratch directory — by stopped workers (marked
           ``interrupted`` by them, ``complete`` if they had finished, or still ``running`` if the stop
           landed while they were finishing it) and by a delivery the interruption cut short (a whole
           run, stored as what it is);
        2. mark ``interrupted`` every one of them still ``running`` (its worker was killed or stopped while
           finishing it, or its delivery was cut short), its ``iterations`` counted from the iterations
           stored for it in the transaction that changes its status (:meth:`RunStore.mark_interrupted`),
           on SQLite and on a server database alike. ``mark_running`` is false when the workers go on
           writing runs themselves (Dask into a server database: a run already running there finishes
           and is stored), so their rows are not touched.

        The database then says which runs were cut short and how far each got; the next sweep redoes
        them. Best effort: nothing here may mask the interruption.
        """
        if self.main is not None:
            for key in keys:
                for part in self._parts(key):
                    try:
                        from truss_des.db.merge import runs_in

                        if runs_in(part) != 1:
                            continue  # the worker was stopped before it began the run
                        task = RunTask(key, self.runs[key].config, self.sweep_id, "file", trace=self.store.trace)
                        self._merge(task, RunOutcome(key, "interrupted", None, 0.0, 0, 0, part=str(part)), task.config)
                    except (Exception, KeyboardInterrupt):  # noqa: BLE001 - see the docstring
                        continue
        if not mark_running:
            return
        try:
            self.store.mark_interrupted(keys)
        except (Exception, KeyboardInterrupt):  # noqa: BLE001 - see the docstring
            try:  # the store's connection may be unusable after the interruption: a connection of its own
                if self.reopenable:
                    from truss_des.db.store import mark_interrupted_in

                    mark_interrupted_in(self.database, keys)
            except (Exception, KeyboardInterrupt):  # noqa: BLE001 - see the docstring
                pass

    def _parts(self, key: str) -> list[Path]:
        """The run files of ``key`` in the scratch directory: a worker's (``file``) or a received one's."""
        return sorted(self.scratch.glob(f"run-{key}-*.db")) + sorted(self.scratch.glob(f"received-{key}.db"))

    def _merge(self, task: RunTask, result: RunOutcome, config) -> RunOutcome:
        part = Path(result.part) if result.part is not None else self.scratch / f"received-{task.key}.db"
        keep = False
        try:
            if result.payload is not None:
                part.write_bytes(result.payload)
            run_id = self.store.begin_run(config, sweep_id=self.sweep_id, run_key=task.key)
            from truss_des.db import merge

            merge.merge_run(self.database, part, run_id)  # a full disk, say: rolled back, the run stays 'running'
        except KeyboardInterrupt:
            keep = True  # the sweep is being stopped: salvage() stores the run from this file
            raise
        finally:
            if not keep:
                for suffix in ("", "-wal", "-shm"):
                    Path(f"{part}{suffix}").unlink(missing_ok=True)
        return _with_run(result, run_id)


def _with_run(outcome: RunOutcome, run_id: int) -> RunOutcome:
    from dataclasses import replace

    return replace(outcome, run_id=run_id, part=None, payload=None, records=None)


SUMMARY_COLUMNS = ("run_key", "status", "converged", "iterations", "convergence_iteration", "learned_steps",
                   "best_steps", "wall_time")


def collect(db: Target, the_plan: Plan) -> dict[str, dict[str, Any]]:
    """The stored summary of every run of the plan, by run key, whichever sweep first stored it.

    Read with plain SQL on the documented ``runs`` table, by key rather than by sweep: a run reused
    from an earlier, different grid belongs to that sweep's row but is just as much this sweep's result.
    """
    from sqlalchemy import bindparam, text

    keys = [run.key for run in the_plan.runs]
    query = text(f"SELECT {', '.join(SUMMARY_COLUMNS)} FROM runs WHERE run_key IN :keys").bindparams(
        bindparam("keys", expanding=True))
    from truss_des.db.database import reading

    rows: dict[str, dict[str, Any]] = {}
    with reading(db) as connection:
        for start in range(0, len(keys), 500):
            for row in connection.execute(query, {"keys": keys[start:start + 500]}).mappings():
                rows[row["run_key"]] = dict(row)
    return rows


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def _shown(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f}"


def summary_points(the_plan: Plan, rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One dict per grid point: its field values (``values``), its runs, those stored complete, those
    converged, and the paper's two measures.

    ``iterations_to_converge`` and ``learned_steps`` are means over the converged runs only (the paper
    marks a case that does not converge instead of averaging it in), None when none converged;
    ``fewest_steps`` is the mean over the complete runs of each run's fewest steps of any completed
    iteration, None when no iteration of them completed.
    """
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for run in the_plan.runs:
        groups.setdefault(run.values(the_plan.spec.fields), []).append(rows.get(run.key, {}))
    points = []
    for point, members in groups.items():
        complete = [m for m in members if m.get("status") == "complete"]
        converged = [m for m in complete if m.get("converged")]
        points.append({
            "values": dict(zip(the_plan.spec.fields, point)), "runs": len(members), "complete": len(complete),
            "converged": len(converged),
            "iterations_to_converge": _mean([m["convergence_iteration"] for m in converged]),
            "learned_steps": _mean([m["learned_steps"] for m in converged]),
            "fewest_steps": _mean([m["best_steps"] for m in complete if m.get("best_steps") is not None]),
        })
    return points


def summary_rows(the_plan: Plan, rows: dict[str, dict[str, Any]]) -> list[tuple[Any, ...]]:
    """:func:`summary_points` as table rows: the values, "complete/runs", "converged/complete", and the
    three means with one decimal ("—" where there is nothing to average)."""
    return [(*point["values"].values(), f"{point['complete']}/{point['runs']}",
             f"{point['converged']}/{point['complete']}", _shown(point["iterations_to_converge"]),
             _shown(point["learned_steps"]), _shown(point["fewest_steps"]))
            for point in summary_points(the_plan, rows)]
