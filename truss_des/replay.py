"""Replay: a stored run's trace recomputed from its configuration and seed, checked against what is stored.

A run is a function of its configuration and seed (:mod:`truss_des.sim.learner`), so the fired rules a
run stored at ``--trace iterations`` or ``outcomes`` left out can be had later, exactly: simulate the run
again and take them from the records. Two callers:

* :func:`replay_run` (``truss-des replay``) stores them: for iterations A..B (default: all) the rows
  ``--trace full`` would have stored — the fired rules, and for a run stored at ``outcomes`` the deadlock
  and wait rows too — through the writer every run uses (:func:`truss_des.db.writer.write_entries`).
* :func:`replay_iteration` and :func:`replay_deadlocks` (``truss-des audit``) keep them in memory: the
  audit opens the database read-only.

"The same run" is checked, never assumed. Before anything is simulated, the stored configuration must
give the stored fingerprint (which holds the model revision and the content of any rule file) and the
stored rule table's initial strengths. While simulating, every iteration up to the last one asked for —
the ones before the range too, which must be simulated anyway — must give exactly its stored iteration
row (outcome, steps, fired_count, deadlock kind and sub-kind, beams placed, vertices connected) and,
where stored, its deadlock and wait rows; a replay that reaches the run's last iteration also checks
where the run stopped (convergence, freezing) and its final strengths. The first difference stops the
replay with :class:`ReplayMismatch`, naming the iteration and what differs, before anything is written.

The simulation stops at the last iteration asked for (iterations A..B need the run up to B, no further),
and at none if every asked-for iteration has its fired rules stored already. Writing is one transaction,
so a replay stores all its iterations or none, whatever interrupts it.

This module is pure of the command line: :mod:`truss_des.cli.replay` parses, calls :func:`replay_run`
and prints. Like :mod:`truss_des.runner`, it is where the simulation meets storage: the rows it reads and
the changes of its transaction are in :mod:`truss_des.db.replayed`, the rows it writes go through
:func:`truss_des.db.writer.write_entries`. :func:`first_difference` and :func:`iteration_differences` are pure functions (rows in,
a difference or None out).
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from sqlalchemy import Connection

from truss_des.config import BUILTIN_RULE_SETS, Config, ConfigError, build_config
from truss_des.db.database import Database, Target, reading
from truss_des.db.replayed import (
    StoredRule,
    StoredRun,
    StoredTrace,
    finish_replay,
    iterations_without_trace,
    prepare_replay,
    write_replayed,
)
from truss_des.db.replayed import stored_run as _stored_run
from truss_des.db.replayed import stored_trace
from truss_des.db.writer import (
    DEADLOCK_COLUMNS,
    FIRED_COLUMNS,
    ITERATION_COLUMNS,
    WAIT_COLUMNS,
    TraceWriter,
    deadlock_rows,
    fired_rows,
    iteration_row,
)
from truss_des.errors import StoreError
from truss_des.sim.learner import LearningRun
from truss_des.sim.records import IterationRecord
from truss_des.trace import stored_level
from truss_des.vocabulary import TraceLevel

# columns a row stored before the schema revision that added them holds as NULL: NULL matches anything
_LENIENT = frozenset({"deadlock_subkind", "subkind"})
# statuses whose stored iterations are final (a `running` run may still be written by another process)
REPLAYABLE = ("complete", "interrupted", "failed")
# fired rules per batch handed to the writer (as the background writer of `truss-des run` batches them)
BATCH_ROWS = 10_000

# the iteration row's columns a replay compares: all but the SimPy event count (kept only by counting runs)
_COMPARED = [k for k, name in enumerate(ITERATION_COLUMNS) if name != "simpy_events"]
_COMPARED_NAMES = [ITERATION_COLUMNS[k] for k in _COMPARED]

FiredRow = namedtuple("FiredRow", FIRED_COLUMNS)
DeadlockRow = namedtuple("DeadlockRow", DEADLOCK_COLUMNS)
WaitRow = namedtuple("WaitRow", WAIT_COLUMNS)


class ReplayRequestError(ConfigError):
    """What was asked cannot be replayed as asked: no such run, a range outside its iterations, a malformed
    range, a run still ``running`` (a usage error, exit code 2; the message says what is there)."""


class ReplayMismatch(StoreError):
    """The stored run cannot be reproduced here: its configuration no longer builds or gives another
    fingerprint, or the re-simulation differs from a stored iteration (exit code 3; nothing was written)."""


def stored_run(conn: Connection, run_id: int) -> StoredRun:
    """The run's row, or :class:`ReplayRequestError` naming the runs the database holds."""
    try:
        return _stored_run(conn, run_id)
    except LookupError as exc:
        raise ReplayRequestError(str(exc)) from None


def has_trace(trace: StoredTrace, number: int) -> bool:
    """Whether iteration ``number`` has its fired rules stored (all of them; :func:`check_whole` refuses part)."""
    return trace.fired.get(number, 0) > 0 or trace.iterations[number][4] == 0  # fired_count 0: nothing to store


def check_whole(trace: StoredTrace, numbers: Sequence[int], run_id: int) -> None:
    """Refuse a database where an iteration has some but not all of its fired rules (never written so)."""
    for number in numbers:
        have, want = trace.fired.get(number, 0), trace.iterations[number][4]
        if 0 < have != want:
            raise ReplayMismatch(f"iteration {number} of run {run_id} has {have} of its {want} fired rules stored: "
                                 "the database was changed by hand; nothing was written")


# -- ranges -----------------------------------------------------------------------------------------

def parse_iterations(text: str | None) -> tuple[int, int] | None:
    """``--iterations``: ``A-B`` (A ≤ B) or ``N`` (just N), whole numbers from 1; None (all) when not given."""
    if text is None:
        return None
    parts = text.strip().split("-")
    bad = ReplayRequestError(f"--iterations: expected A-B (whole numbers, 1 ≤ A ≤ B) or N, got {text!r}; "
                             "e.g. --iterations 1-100 or --iterations 37")
    if len(parts) not in (1, 2) or not all(part.strip().isdigit() for part in parts):
        raise bad
    first, last = int(parts[0]), int(parts[-1])
    if first < 1 or last < first:
        raise bad
    return first, last


def check_range(run: StoredRun, wanted: tuple[int, int] | None) -> tuple[int, int]:
    """The iterations to replay: ``wanted`` within the run's stored ones, or all of them."""
    if run.status not in REPLAYABLE:
        raise ReplayRequestError(
            f"run {run.id} is {run.status!r}: another process may still be storing it (or it died; the next "
            f"sweep computes it again); replay a run that is {', '.join(REPLAYABLE[:-1])} or {REPLAYABLE[-1]}")
    if run.iterations == 0:
        raise ReplayRequestError(f"run {run.id} has no stored iterations (status {run.status}): nothing to replay")
    if wanted is None:
        return 1, run.iterations
    first, last = wanted
    if last > run.iterations:
        raise ReplayRequestError(f"run {run.id} has iterations 1–{run.iterations} (status {run.status}); "
                                 f"--iterations {first}-{last} goes beyond them")
    return first, last


# -- the comparison (pure) --------------------------------------------------------------------------

@dataclass(frozen=True)
class Difference:
    """The first thing a re-simulated iteration does differently from what is stored."""

    iteration: int
    what: str  # e.g. "steps", "deadlock reason", "wait of HOSV 3: since"
    stored: Any
    replayed: Any

    def __str__(self) -> str:
        return f"iteration {self.iteration}: {self.what} stored {self.stored!r}, re-simulated {self.replayed!r}"


def first_difference(columns: Sequence[str], stored: Sequence[Any], replayed: Sequence[Any]) -> tuple[str, Any, Any] | None:
    """The first column where two rows of the same table differ, as (column, stored, replayed), or None.

    A NULL stored in a column added by a later schema revision (``deadlock_subkind``, ``subkind``) matches
    anything: the row was stored before the column existed."""
    for name, have, got in zip(columns, stored, replayed, strict=True):
        if have is None and name in _LENIENT:
            continue
        if have != got:
            return name, have, got
    return None


def iteration_differences(trace: StoredTrace, record: IterationRecord, run_id: int) -> Difference | None:
    """Where the re-simulated ``record`` differs from its stored rows: the iteration row (every column but
    the SimPy event count, which is kept only by the benchmarks' counting runs), then the deadlock and wait
    rows if they are stored; None when it is the stored iteration."""
    number = record.number
    stored = trace.iterations.get(number)
    if stored is None:
        return Difference(number, "iteration row", None, "an iteration")
    replayed = iteration_row(run_id, record)
    found = first_difference(_COMPARED_NAMES, [stored[k] for k in _COMPARED], [replayed[k] for k in _COMPARED])
    if found is not None:
        return Difference(number, *found)
    head = trace.deadlocks.get(number)
    if head is None:
        return None  # not stored (level outcomes); the iteration row's deadlock kind matched above
    heads, waits = deadlock_rows(run_id, record)
    if not heads:
        return Difference(number, "deadlock", "a deadlock", None)
    found = first_difference(DEADLOCK_COLUMNS, head, heads[0])
    if found is not None:
        return Difference(number, f"deadlock {found[0]}", found[1], found[2])
    have = trace.waits.get(number, [])
    if len(have) != len(waits):
        return Difference(number, "deadlock waits", len(have), len(waits))
    for old, new in zip(have, sorted(waits, key=lambda w: w[2])):
        found = first_difference(WAIT_COLUMNS, old, new)
        if found is not None:
            return Difference(number, f"wait of HOSV {old[2]}: {found[0]}", found[1], found[2])
    return None


def rules_difference(stored: Sequence[StoredRule], run: LearningRun, *, final: bool) -> Difference | None:
    """The stored rule table against the rebuilt agents: conditions, actions and initial strengths (before
    any iteration), or the final strengths (``final``: after the run's last iteration). None: no rows stored."""
    if not stored:
        return None
    built = run.rules()
    if len(built) != len(stored):
        return Difference(0, "rule table rows", len(stored), len(built))
    for old, new in zip(stored, built):
        key = f"HOSV {old.hosv} rule {old.rule_id}"
        pairs = ([("final strength", old.final_strength, new.final_strength)] if final else
                 [("rule", (old.hosv, old.rule_id, old.condition, old.action), (new.hosv, new.rule_id,
                                                                            new.condition, new.action)),
                  ("initial strength", old.initial_strength, new.initial_strength)])
        for what, have, got in pairs:
            if have != got:
                return Difference(run.iterations, f"{key}: {what}", have, got)
    return None


# -- re-simulating ----------------------------------------------------------------------------------

def build_stored_config(run: StoredRun) -> Config:
    """The run's configuration as this version builds it, refused unless it gives the stored fingerprint."""
    try:
        config = build_config(dict(run.config))
    except ConfigError as exc:
        raise ReplayMismatch(f"run {run.id} cannot be replayed: this version does not accept its stored configuration "
                             f"({exc}); {_provenance(run)}") from None
    except Exception as exc:  # noqa: BLE001 - a rule file that cannot be read, say
        raise ReplayMismatch(f"run {run.id} cannot be replayed: its configuration does not build here ({exc}); "
                             f"{_provenance(run)}") from None
    missing = sorted(spec for spec in {config.rules.rule_set, *config.rules.per_hosv.values()}
                     if spec not in BUILTIN_RULE_SETS and not Path(spec).is_file())
    if missing:
        raise ReplayMismatch(
            f"run {run.id} cannot be replayed: its rule file {', '.join(map(repr, missing))} is not found from "
            f"{Path.cwd()} (a relative path is read from the directory a command runs in): run this command from "
            f"the directory the run was made in; nothing was written")
    try:
        now = config.fingerprint()
    except OSError as exc:
        raise ReplayMismatch(f"run {run.id} cannot be replayed: {exc}") from None
    if now != run.fingerprint:
        raise ReplayMismatch(
            f"run {run.id} cannot be replayed: its stored configuration gives fingerprint {now} here, it was stored "
            f"with {run.fingerprint} — computed at another model revision or with a rule file that changed since; "
            f"{_provenance(run)}; nothing was written")
    return config


def resimulate(run: StoredRun, trace: StoredTrace, last: int, *,
               on_record: Callable[[IterationRecord, LearningRun], None] | None = None,
               stop: Any = None) -> Iterator[IterationRecord]:
    """Iterations 1..``last`` of the run simulated again, each checked against ``trace`` before it is yielded.

    Raises :class:`ReplayMismatch` at the first difference (or when the re-simulated run stops before
    ``last``); ``stop`` (a :class:`~truss_des.stopping.Stopper`) interrupts it between iterations."""
    config = build_stored_config(run)
    try:
        learning = LearningRun(config)
    except ConfigError as exc:
        raise ReplayMismatch(f"run {run.id} cannot be replayed: {exc}; {_provenance(run)}") from None
    found = rules_difference(trace.rules, learning, final=False)
    if found is not None:
        raise _mismatch(run, found, "its rule table")
    for record in learning:
        if stop is not None:
            stop.raise_if_requested()
        found = iteration_differences(trace, record, run.id)
        if found is not None:
            raise _mismatch(run, found)
        if on_record is not None:
            on_record(record, learning)
        yield record
        if record.number == last:
            if last == run.iterations and run.status == "complete":
                _check_end(run, trace, learning)
            return
    raise _mismatch(run, Difference(learning.iterations + 1, "iteration", "stored",
                                    f"none: the run stops after iteration {learning.iterations}"))


def _check_end(run: StoredRun, trace: StoredTrace, learning: LearningRun) -> None:
    """A complete run replayed to its last iteration: it must stop there, as stored, with the stored strengths."""
    budget = learning.config.convergence.max_iterations
    stops = learning.converged_at is not None or learning.frozen_at is not None or learning.iterations >= budget
    for what, have, got in (("convergence iteration", run.convergence_iteration, learning.converged_at),
                            ("frozen at", run.frozen_at, learning.frozen_at),
                            ("the run's end", "stopped", "stopped" if stops else "goes on")):
        if have != got:
            raise _mismatch(run, Difference(learning.iterations, what, have, got))
    found = rules_difference(trace.rules, learning, final=True)
    if found is not None:
        raise _mismatch(run, found, "its final strengths")


def _version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:  # pragma: no cover - not installed
        return "unknown"


def _provenance(run: StoredRun) -> str:
    from truss_des.db.store import git_commit, package_version

    stored = f"truss-des {run.package_version}" + (f" (commit {run.git_commit[:10]})" if run.git_commit else "")
    here = f"truss-des {package_version()}" + (f" (commit {git_commit()[:10]})" if git_commit() else "")
    return (f"it was stored by {stored}; this is {here} with simpy {_version('simpy')} and numpy {_version('numpy')}"
            if stored != here else f"it was stored by this version ({here})")


def _mismatch(run: StoredRun, found: Difference, where: str = "") -> ReplayMismatch:
    stored_by_this = _provenance(run).startswith("it was stored by this version")
    cause = ("the stored rows were changed after the run was stored, or a package the simulation uses (simpy, "
             "numpy) computes differently here than when it was stored" if stored_by_this else
             "the model or a package the simulation uses (simpy, numpy) computes differently in this version; "
             "replay it with the version that stored it")
    what = f" ({where})" if where else ""
    return ReplayMismatch(f"run {run.id} does not replay: {found}{what}. A run is a function of its configuration "
                          f"and seed, so the likely cause: {cause}; {_provenance(run)}. Nothing was written")


# -- replaying into the database (truss-des replay) ---------------------------------------------------

@dataclass(frozen=True)
class ReplayResult:
    run_id: int
    first: int
    last: int
    replayed: tuple[int, ...]  # iterations whose rows were written
    skipped: tuple[int, ...]  # iterations in the range whose fired rules were stored already
    simulated: int  # iterations simulated (1..the last one needed; 0 when nothing was missing)
    fired_rows: int  # fired-rule rows written
    deadlock_rows: int  # deadlocks that were not stored before (a run stored at `outcomes` had none)
    trace_level: str  # the run's trace level afterwards


Progress = Callable[[str, int, int], None]  # (phase "simulating" or "writing", done, total)


def replay_run(target: Target, run_id: int, iterations: tuple[int, int] | None = None, *,
               progress: Progress | None = None, stop: Any = None, background: bool = True) -> ReplayResult:
    """Store the rows ``--trace full`` would have stored for iterations ``iterations`` (A, B) of run ``run_id``
    (default: all), checking first that the re-simulation is the stored run; see the module docstring.

    ``background`` (default): the rows are written by a writer process of their own while the run is
    simulated (:class:`~truss_des.db.background.BackgroundWriter` in one-transaction mode: it commits only
    when the last iteration is checked and written, and rolls everything back otherwise), as ``truss-des
    run`` writes its trace; else they are written in this process after the simulation, in one transaction.
    Either way the database holds all the replayed iterations or none of them.

    Raises :class:`ReplayRequestError` (exit 2) for a request the database cannot answer and
    :class:`ReplayMismatch` (exit 3) when the run does not replay; StoreError when the database cannot be
    read or written."""
    database = Database.of(target)
    with reading(database) as conn:
        run = stored_run(conn, run_id)
        first, last = check_range(run, iterations)
        trace = stored_trace(conn, run_id, last)
        missing = iterations_without_trace(conn, run_id)
    numbers = range(first, last + 1)
    check_whole(trace, numbers, run_id)
    skipped = tuple(n for n in numbers if has_trace(trace, n))
    todo = [n for n in numbers if not has_trace(trace, n)]
    if not todo:
        return ReplayResult(run_id, first, last, (), skipped, 0, 0, 0, stored_level(run.trace_level))
    # no write check up front: Database.connect's would switch a SQLite file to WAL, a change even on refusal
    lacking = sorted(set(missing) - set(todo))  # all finish_replay must look up: the others have their rules
    writer = _start_writer(database) if background else None
    records = _checked(run, trace, todo, progress, stop, None if writer is None else writer.pump)
    if writer is None:
        fired, heads = _write(database, run, todo, records, trace.deadlocks, progress, lacking)
    else:
        fired, heads = _write_behind(writer, run, todo, records, trace.deadlocks, lacking)
    # what finish_replay decided in the transaction: full once no iteration lacks its fired rules
    level = TraceLevel.FULL.value if set(missing) <= set(todo) else stored_level(run.trace_level)
    return ReplayResult(run_id, first, last, tuple(todo), skipped, todo[-1], fired, heads, level)


def _checked(run: StoredRun, trace: StoredTrace, todo: list[int], progress: Progress | None,
             stop: Any, pump: Callable[[], None] | None = None) -> Iterator[list]:
    """The re-simulation up to the last iteration of ``todo``, as batches of writer entries (what ``--trace
    full`` stores of each record) of the iterations in ``todo``; every simulated iteration checked first.

    ``pump`` is called after each iteration: a background writer's way to move on the bytes of a batch
    its socket did not take at once (a batch is ~10x a socket's buffer: moved only at the next batch, the
    writer was a batch behind the simulation and the replay waited for it at the end, as
    :meth:`truss_des.db.store.RunStore.add_iteration` pumps for a run)."""
    wanted, needed = set(todo), todo[-1]
    buffer = TraceWriter(trace=TraceLevel.FULL.value)
    rows = 0
    for record in resimulate(run, trace, needed, stop=stop):
        if record.number in wanted:
            buffer.add(run.id, record)
            rows += record.fired_count
        if progress is not None:
            progress("simulating", record.number, needed)
        if pump is not None:
            pump()
        if rows >= BATCH_ROWS or (record.number == needed and buffer.pending):
            yield buffer.entries()
            buffer.written()
            rows = 0


def _start_writer(database: Database):
    """A one-transaction background writer, or None where one cannot run (in-memory SQLite, no processes)."""
    if database.in_memory:
        return None
    from truss_des.db.background import BackgroundWriter

    try:
        return BackgroundWriter(database, one_transaction=True)
    except (OSError, ValueError):
        return None


def _write_behind(writer, run: StoredRun, todo: list[int], batches: Iterator[list], already: dict,
                  lacking: list[int]) -> tuple[int, int]:
    """Hand each checked batch to the background writer while the simulation goes on; commit at the end."""
    fired = heads = 0
    try:
        writer.call(prepare_replay, run.id, todo)
        for entries in batches:
            writer.submit(entries)
            fired += sum(len(entry[1][0]) for entry in entries if entry[1])
            heads += sum(len(entry[2]) for entry in entries if entry[0][1] not in already)
        writer.call(finish_replay, run.id, lacking)
        writer.commit()
    finally:
        failure = writer.close()
    if failure is not None:
        raise failure
    return fired, heads


def _write(database: Database, run: StoredRun, todo: list[int], batches: Iterator[list], already: dict,
           progress: Progress | None, lacking: list[int]) -> tuple[int, int]:
    """In this process: the checked batches, kept until the last one is checked, then written in one transaction."""
    entries = [entry for batch in batches for entry in batch]
    fired = write_replayed(database, run.id, todo, entries, progress, lacking)
    return fired, sum(len(entry[2]) for entry in entries if entry[0][1] not in already)


# -- replaying in memory (truss-des audit) ------------------------------------------------------------

@dataclass(frozen=True)
class ReplayedIteration:
    """One iteration's rows as :mod:`truss_des.audit.load` reads them, re-simulated instead of read."""

    head: DeadlockRow | None
    waits: list[WaitRow]
    fired: list[FiredRow]
    strengths: dict[tuple[int, int], float]  # (hosv, rule_id) -> strength at the start of the iteration


def replay_iteration(conn: Connection, run_id: int, number: int) -> ReplayedIteration:
    """Iteration ``number`` of the run simulated again (1..number, each checked against what is stored),
    with its fired rules, deadlock, waits and every rule's strength when it began; nothing is written."""
    run = stored_run(conn, run_id)
    trace = stored_trace(conn, run_id, number)
    if number not in trace.iterations:
        raise ReplayRequestError(f"run {run_id} has no iteration {number}")
    before: dict[tuple[int, int], float] = {}

    def remember(record: IterationRecord, learning: LearningRun) -> None:
        if record.number == number - 1:
            before.update(((a.id, k), s) for a in learning.agents for k, s in enumerate(a.strengths))

    records = resimulate(run, trace, number, on_record=remember)
    *_, record = records
    if not before:  # iteration 1: the initial strengths
        before = {(r.hosv, r.rule_id): r.initial_strength for r in LearningRun(build_stored_config(run)).rules()}
    heads, waits = deadlock_rows(run_id, record)
    return ReplayedIteration(head=DeadlockRow(*heads[0]) if heads else None,
                             waits=[WaitRow(*w) for w in sorted(waits, key=lambda w: w[2])],
                             fired=[FiredRow(*row) for row in fired_rows(run_id, record)], strengths=before)


def replay_deadlocks(conn: Connection, run_id: int) -> tuple[list[DeadlockRow], list[WaitRow]]:
    """Every stored iteration's deadlock and wait rows, re-simulated (a run stored at ``outcomes`` has none)."""
    run = stored_run(conn, run_id)
    if run.iterations == 0:
        return [], []
    trace = stored_trace(conn, run_id, run.iterations)
    heads: list[DeadlockRow] = []
    waits: list[WaitRow] = []
    for record in resimulate(run, trace, run.iterations):
        got, their = deadlock_rows(run_id, record)
        heads += [DeadlockRow(*h) for h in got]
        waits += [WaitRow(*w) for w in sorted(their, key=lambda w: w[2])]
    return heads, waits


__all__ = ["Difference", "ReplayMismatch", "ReplayRequestError", "ReplayResult", "ReplayedIteration", "StoredRun",
           "StoredTrace", "check_range", "first_difference", "iteration_differences", "parse_iterations",
           "replay_deadlocks", "replay_iteration", "replay_run", "resimulate", "stored_run", "stored_trace"]
