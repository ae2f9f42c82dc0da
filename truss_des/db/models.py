"""The experiment database schema: SQLAlchemy 2.x models, one class per table.

The schema is part of the product (users query it with plain SQL, see ``docs/schema.md``), so it is
written for people reading it: plural table names, lower-case column names that need no quoting on
SQLite or PostgreSQL, every constraint named by one naming convention (so migrations can refer to
them on both backends), and codes that follow the paper (actions 0-3, locations 0-3).

``fired_rules`` is the big relation (one row per rule firing, millions per sweep). Since revision
0007 it is a view over ``fired_compact``, which stores up to four firings a row (two before revision 0011)
as a few small integers (:mod:`truss_des.db.compact`, ~10.4 bytes a firing on SQLite instead of ~43), with the strengths exactly
in per-run dictionaries (``strength_values``, ``delta_values``). The compact table's primary key
``(run_id, iteration, code1)`` is also the index that fetches one iteration's trace; on SQLite the
tables are ``WITHOUT ROWID`` so rows are stored clustered by that key, with no second b-tree to
maintain on every insert.

``deadlocks`` and ``deadlock_waits`` are views too since revision 0010, over ``deadlock_snapshots`` (one
row of codes per deadlock, every HOSV's wait one integer, :mod:`truss_des.db.compact_deadlocks`) and the
per-run texts of ``deadlock_texts``; the rare deadlock a row cannot hold is kept whole in
``deadlocks_wide`` and ``deadlock_waits_wide``.

No simulation code lives here and nothing here imports the simulation: the mapping from the
simulation's records to rows is in :mod:`truss_des.db.writer`.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Double,
    ForeignKey,
    ForeignKeyConstraint,
    Index,
    Integer,
    MetaData,
    SmallInteger,
    String,
    Text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from truss_des import vocabulary

NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_N_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

RUN_STATUSES = ("running", "complete", "interrupted", "failed")
OUTCOMES = vocabulary.OUTCOMES  # the check constraints allow exactly the vocabulary's names
DEADLOCK_KINDS = vocabulary.DEADLOCK_KINDS


def _one_of(column: str, values: tuple[str, ...], nullable: bool = False) -> str:
    listed = ", ".join(f"'{value}'" for value in values)
    rule = f"{column} IN ({listed})"
    return f"{column} IS NULL OR {rule}" if nullable else rule


class Base(DeclarativeBase):
    """Declarative base whose metadata names every constraint (stable names for migrations)."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {dict[str, Any]: JSON, datetime: DateTime(timezone=False)}


class Sweep(Base):
    """A named experiment over many runs; identified by the fingerprint of its specification."""

    __tablename__ = "sweeps"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    spec: Mapped[dict[str, Any]]
    spec_fingerprint: Mapped[str] = mapped_column(String(32), unique=True)
    root_seed: Mapped[int] = mapped_column(BigInteger)
    created_at: Mapped[datetime]


class Run(Base):
    """One learning run: its whole configuration, provenance, status and summary."""

    __tablename__ = "runs"
    __table_args__ = (
        CheckConstraint(_one_of("status", RUN_STATUSES), name="status"),
        Index(None, "sweep_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    sweep_id: Mapped[int | None] = mapped_column(ForeignKey("sweeps.id", ondelete="CASCADE"))
    run_key: Mapped[str | None] = mapped_column(String(200), unique=True)
    status: Mapped[str] = mapped_column(String(16))
    # the parameters people filter by, as columns; everything is in `config`
    method: Mapped[str] = mapped_column(String(1))
    hosv: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(BigInteger)
    r: Mapped[float] = mapped_column(Double)
    g: Mapped[float] = mapped_column(Double)
    firing: Mapped[str] = mapped_column(String(32))
    rule_set: Mapped[str] = mapped_column(Text)
    deadlock_period: Mapped[int] = mapped_column(Integer)
    max_steps: Mapped[int] = mapped_column(Integer)
    max_iterations: Mapped[int] = mapped_column(Integer)
    triangles: Mapped[int] = mapped_column(Integer)
    bay_capacity: Mapped[int] = mapped_column(Integer)
    config: Mapped[dict[str, Any]]
    config_fingerprint: Mapped[str] = mapped_column(String(32))
    package_version: Mapped[str] = mapped_column(String(64))
    git_commit: Mapped[str | None] = mapped_column(String(64))
    # how much of the run is stored: full, iterations or outcomes (truss_des.trace); NULL = stored before
    # levels existed, i.e. full. Declared here, before the summary columns (tests/test_vocabulary.py); in a
    # database migrated by 0005 it is the table's last column, which no query depends on
    trace_level: Mapped[str | None] = mapped_column(String(16))
    started_at: Mapped[datetime]
    finished_at: Mapped[datetime | None]
    wall_time: Mapped[float | None] = mapped_column(Double)
    # the summary, written by finish_run
    converged: Mapped[bool | None] = mapped_column(Boolean)
    iterations: Mapped[int | None] = mapped_column(Integer)
    convergence_iteration: Mapped[int | None] = mapped_column(Integer)
    learned_steps: Mapped[float | None] = mapped_column(Double)
    best_steps: Mapped[int | None] = mapped_column(Integer)
    completed_iterations: Mapped[int | None] = mapped_column(Integer)
    deadlocks: Mapped[int | None] = mapped_column(Integer)
    deadlocks_a: Mapped[int | None] = mapped_column(Integer)
    deadlocks_b: Mapped[int | None] = mapped_column(Integer)
    deadlocks_c: Mapped[int | None] = mapped_column(Integer)
    deadlocks_other: Mapped[int | None] = mapped_column(Integer)
    step_caps: Mapped[int | None] = mapped_column(Integer)
    # the iteration at which the run froze (could only repeat itself) and was stopped; NULL if it never did
    frozen_at: Mapped[int | None] = mapped_column(Integer)
    # issue 15 (revision 0009): the faults in force for good made the truss impossible after this
    # iteration, and the run stopped there, for this reason; NULL otherwise
    impossible_at: Mapped[int | None] = mapped_column(Integer)
    impossible_reason: Mapped[str | None] = mapped_column(Text)


class Iteration(Base):
    """One learning iteration (one attempt from the JEM) of a run."""

    __tablename__ = "iterations"
    __table_args__ = (
        CheckConstraint(_one_of("outcome", OUTCOMES), name="outcome"),
        CheckConstraint(_one_of("deadlock_kind", DEADLOCK_KINDS, nullable=True), name="deadlock_kind"),
    )

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    number: Mapped[int] = mapped_column(Integer, primary_key=True)
    outcome: Mapped[str] = mapped_column(String(16))
    steps: Mapped[int] = mapped_column(Integer)
    fired_count: Mapped[int] = mapped_column(Integer)
    deadlock_kind: Mapped[str | None] = mapped_column(String(8))
    beams_placed: Mapped[int] = mapped_column(Integer)
    vertices_connected: Mapped[int] = mapped_column(Integer)
    simpy_events: Mapped[int] = mapped_column(Integer)
    # the deadlock's sub-kind (deadlocks.subkind), here too so that a run stored at trace level
    # "outcomes", which has no deadlocks rows, keeps it; NULL for iterations stored before revision 0005
    deadlock_subkind: Mapped[str | None] = mapped_column(String(16))


class ViewBase(DeclarativeBase):
    """Declarative base of the views that stand where tables once did: queried like tables, never created
    from the models (the migrations create them), so they are kept out of :class:`Base`'s metadata."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class FiredColumns:
    """The sixteen columns of a fired rule, as the view ``fired_rules`` shows them and ``fired_rules_wide``
    stores them: one declaration for both."""

    run_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    iteration: Mapped[int] = mapped_column(Integer, primary_key=True)
    hosv: Mapped[int] = mapped_column(SmallInteger, primary_key=True)
    order_i: Mapped[int] = mapped_column(Integer, primary_key=True)
    sim_time: Mapped[int] = mapped_column(Integer)
    previous_action: Mapped[int] = mapped_column(SmallInteger)
    location: Mapped[int] = mapped_column(SmallInteger)
    beams_remain: Mapped[int] = mapped_column(SmallInteger)
    connected: Mapped[int] = mapped_column(SmallInteger)
    rule_id: Mapped[int | None] = mapped_column(Integer)
    action: Mapped[int] = mapped_column(SmallInteger)
    performed: Mapped[bool] = mapped_column(Boolean)
    position: Mapped[int] = mapped_column(Integer)
    strength_before: Mapped[float] = mapped_column(Double)
    delta: Mapped[float] = mapped_column(Double)
    strength_after: Mapped[float] = mapped_column(Double)


class FiredRule(FiredColumns, ViewBase):
    """One rule firing of one HOSV, with the strength update it received at the iteration's end.

    A view since revision 0007 (:mod:`truss_des.db.compact`): the rows are stored as codes in
    ``fired_compact`` (up to four firings a row) and, the rare firing a code cannot hold, in
    ``fired_rules_wide``; the view decodes them into these sixteen columns, the table's of before."""

    __tablename__ = "fired_rules"



class FiredRuleWide(FiredColumns, Base):
    """A firing the compact codes cannot hold (a value outside a code's bit range), stored as it is.

    The table ``fired_rules`` was up to revision 0006, under another name; empty in default runs."""

    __tablename__ = "fired_rules_wide"
    __table_args__ = (
        ForeignKeyConstraint(
            ["run_id", "iteration"], ["iterations.run_id", "iterations.number"], ondelete="CASCADE"
        ),
        {"sqlite_with_rowid": False},
    )



class FiredCompact(Base):
    """Up to four consecutive firings of one HOSV (``order_i`` to ``order_i + 3``) as codes
    (:mod:`truss_des.db.compact`; two a row in revisions 0007-0010, ``code3`` to ``before4`` came in 0011).

    ``code1`` holds the first firing, its HOSV and order (unique in the iteration: the key); ``code2`` to
    ``code4`` the next ones, NULL past the last firing the row holds; ``before1`` to ``before4`` their
    ``strength_before`` as ids in the run's ``strength_values``. ``WITHOUT ROWID`` on SQLite: the rows are the
    key's b-tree."""

    __tablename__ = "fired_compact"
    __table_args__ = (
        ForeignKeyConstraint(
            ["run_id", "iteration"], ["iterations.run_id", "iterations.number"], ondelete="CASCADE"
        ),
        {"sqlite_with_rowid": False},
    )

    run_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    iteration: Mapped[int] = mapped_column(Integer, primary_key=True)
    code1: Mapped[int] = mapped_column(BigInteger, primary_key=True)
    before1: Mapped[int] = mapped_column(Integer)
    code2: Mapped[int | None] = mapped_column(BigInteger)
    before2: Mapped[int | None] = mapped_column(Integer)
    code3: Mapped[int | None] = mapped_column(BigInteger)
    before3: Mapped[int | None] = mapped_column(Integer)
    code4: Mapped[int | None] = mapped_column(BigInteger)
    before4: Mapped[int | None] = mapped_column(Integer)


class StrengthValue(Base):
    """One distinct ``strength_before`` of a run's trace, stored exactly; ids 0 and 1 (0.0, 1.0) are implied."""

    __tablename__ = "strength_values"
    __table_args__ = ({"sqlite_with_rowid": False},)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    value: Mapped[float] = mapped_column(Double)


class DeltaValue(Base):
    """One distinct ``delta`` of a run's trace, stored exactly; ids 0 and 1 (0.0, 1.0) are implied."""

    __tablename__ = "delta_values"
    __table_args__ = ({"sqlite_with_rowid": False},)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    value: Mapped[float] = mapped_column(Double)


class DeadlockColumns:
    """The seven columns of a deadlock, as the view ``deadlocks`` shows them and ``deadlocks_wide`` stores them."""

    run_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    iteration: Mapped[int] = mapped_column(Integer, primary_key=True)
    time: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(8))
    detected_by: Mapped[int] = mapped_column(SmallInteger)
    reason: Mapped[str] = mapped_column(Text)
    # the finer pattern (truss_des.sim.records.DeadlockSubkind); NULL for deadlocks stored before it existed
    subkind: Mapped[str | None] = mapped_column(String(16))


class Deadlock(DeadlockColumns, ViewBase):
    """The deadlock that ended an iteration: when, which kind of Fig. 7, who detected it, and why.

    A view since revision 0010 (:mod:`truss_des.db.compact_deadlocks`): stored as one row of
    ``deadlock_snapshots`` with its waits, or, the rare deadlock a row cannot hold, in ``deadlocks_wide``."""

    __tablename__ = "deadlocks"


class DeadlocksWide(DeadlockColumns, Base):
    """A deadlock the compact row cannot hold, stored as it is (the table ``deadlocks`` up to revision 0009)."""

    __tablename__ = "deadlocks_wide"
    __table_args__ = (
        ForeignKeyConstraint(
            ["run_id", "iteration"], ["iterations.run_id", "iterations.number"], ondelete="CASCADE"
        ),
        CheckConstraint(_one_of("kind", DEADLOCK_KINDS), name="kind"),
        {"sqlite_with_rowid": False},
    )


class DeadlockWaitColumns:
    """The thirteen columns of an HOSV at a deadlock, as the view ``deadlock_waits`` shows them and
    ``deadlock_waits_wide`` stores them."""

    run_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    iteration: Mapped[int] = mapped_column(Integer, primary_key=True)
    hosv: Mapped[int] = mapped_column(SmallInteger, primary_key=True)
    position: Mapped[int] = mapped_column(Integer)
    location: Mapped[int] = mapped_column(SmallInteger)
    place: Mapped[str] = mapped_column(String(64))
    holding: Mapped[int | None] = mapped_column(Integer)
    task: Mapped[str | None] = mapped_column(String(64))
    waiting_for: Mapped[str | None] = mapped_column(String(32))
    target: Mapped[str | None] = mapped_column(Text)
    since: Mapped[int | None] = mapped_column(Integer)
    blocked_by: Mapped[str | None] = mapped_column(String(400))
    # the HOSV's fault in force at that moment (stop, leave, slow, sensor; revision 0009); NULL: healthy
    fault: Mapped[str | None] = mapped_column(String(16))


class DeadlockWait(DeadlockWaitColumns, ViewBase):
    """One HOSV at the moment of a deadlock: where it was, what it held and waited for, and for whom.

    A view since revision 0010: a column of the deadlock's ``deadlock_snapshots`` row, or a row of
    ``deadlock_waits_wide``."""

    __tablename__ = "deadlock_waits"


class DeadlockWaitsWide(DeadlockWaitColumns, Base):
    """The HOSVs of a deadlock in ``deadlocks_wide``, stored as they are (``deadlock_waits`` up to revision 0009)."""

    __tablename__ = "deadlock_waits_wide"
    __table_args__ = (
        ForeignKeyConstraint(
            ["run_id", "iteration"], ["deadlocks_wide.run_id", "deadlocks_wide.iteration"], ondelete="CASCADE"
        ),
        {"sqlite_with_rowid": False},
    )


class DeadlockSnapshot(Base):
    """One deadlock with every HOSV's wait as codes (:mod:`truss_des.db.compact_deadlocks`).

    ``kind``, ``subkind`` are codes of the vocabulary; ``w0`` .. ``w9`` one code per HOSV (NULL past the
    team); ``r0`` .. ``r9`` the reason's clauses as ids in the run's ``deadlock_texts`` (NULL past the
    last). ``WITHOUT ROWID`` on SQLite: the rows are the key's b-tree."""

    __tablename__ = "deadlock_snapshots"
    __table_args__ = (
        ForeignKeyConstraint(
            ["run_id", "iteration"], ["iterations.run_id", "iterations.number"], ondelete="CASCADE"
        ),
        {"sqlite_with_rowid": False},
    )

    run_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    iteration: Mapped[int] = mapped_column(Integer, primary_key=True)
    time: Mapped[int] = mapped_column(Integer)
    kind: Mapped[int] = mapped_column(SmallInteger)
    detected_by: Mapped[int] = mapped_column(SmallInteger)
    subkind: Mapped[int] = mapped_column(SmallInteger)
    w0: Mapped[int | None] = mapped_column(BigInteger)
    w1: Mapped[int | None] = mapped_column(BigInteger)
    w2: Mapped[int | None] = mapped_column(BigInteger)
    w3: Mapped[int | None] = mapped_column(BigInteger)
    w4: Mapped[int | None] = mapped_column(BigInteger)
    w5: Mapped[int | None] = mapped_column(BigInteger)
    w6: Mapped[int | None] = mapped_column(BigInteger)
    w7: Mapped[int | None] = mapped_column(BigInteger)
    w8: Mapped[int | None] = mapped_column(BigInteger)
    w9: Mapped[int | None] = mapped_column(BigInteger)
    r0: Mapped[int] = mapped_column(Integer)
    r1: Mapped[int | None] = mapped_column(Integer)
    r2: Mapped[int | None] = mapped_column(Integer)
    r3: Mapped[int | None] = mapped_column(Integer)
    r4: Mapped[int | None] = mapped_column(Integer)
    r5: Mapped[int | None] = mapped_column(Integer)
    r6: Mapped[int | None] = mapped_column(Integer)
    r7: Mapped[int | None] = mapped_column(Integer)
    r8: Mapped[int | None] = mapped_column(Integer)
    r9: Mapped[int | None] = mapped_column(Integer)


class DeadlockText(Base):
    """One distinct text of a run's deadlocks (a place, task, target, blocked_by list or reason clause);
    ``id`` is ``local * 8 + tag`` (truss_des.db.compact_deadlocks)."""

    __tablename__ = "deadlock_texts"
    __table_args__ = ({"sqlite_with_rowid": False},)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    value: Mapped[str] = mapped_column(Text)


class RuleStrength(Base):
    """One rule of one HOSV's rule set with its strength at the start and at the end of the run."""

    __tablename__ = "rules"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    hosv: Mapped[int] = mapped_column(SmallInteger, primary_key=True)
    rule_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    condition: Mapped[str] = mapped_column(String(32))
    action: Mapped[int] = mapped_column(SmallInteger)
    initial_strength: Mapped[float] = mapped_column(Double)
    final_strength: Mapped[float] = mapped_column(Double)


class Fault(Base):
    """A fault of one HOSV in one iteration (issue 15): struck there, still in force, or over.

    ``event`` is ``strike`` (the HOSV failed at ``step`` of this iteration), ``ongoing`` (it failed
    earlier and is still failed, from step 0) or ``recover`` (it is back, healthy, from this iteration).
    ``holding``, ``place`` and ``position`` say what it held and where it was when it struck.
    """

    __tablename__ = "faults"
    __table_args__ = (
        ForeignKeyConstraint(
            ["run_id", "iteration"], ["iterations.run_id", "iterations.number"], ondelete="CASCADE"
        ),
        CheckConstraint(_one_of("mode", vocabulary.FAULT_MODES), name="mode"),
        CheckConstraint(_one_of("event", vocabulary.FAULT_EVENTS), name="event"),
    )

    run_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    iteration: Mapped[int] = mapped_column(Integer, primary_key=True)
    hosv: Mapped[int] = mapped_column(SmallInteger, primary_key=True)
    event: Mapped[str] = mapped_column(String(8), primary_key=True)
    step: Mapped[int] = mapped_column(Integer)
    mode: Mapped[str] = mapped_column(String(8))
    origin: Mapped[str] = mapped_column(String(8))
    factor: Mapped[float | None] = mapped_column(Double)
    field: Mapped[str | None] = mapped_column(String(16))
    value: Mapped[int | None] = mapped_column(SmallInteger)
    recover_after: Mapped[int | None] = mapped_column(Integer)
    holding: Mapped[int | None] = mapped_column(Integer)
    place: Mapped[str | None] = mapped_column(String(64))
    position: Mapped[int | None] = mapped_column(Integer)


VIEWS = [FiredRule.__table__, Deadlock.__table__, DeadlockWait.__table__]  # queried like tables; created by the migrations
BOUND_KINDS = ("exact", "lower", "upper")  # truss_des.optimum.optimum.BOUND_KINDS


class OptimumRow(Base):
    """The fewest steps N HOSVs need in one world with global information (``truss-des optimum``).

    One row per world (``config_fingerprint``: the fingerprint of the configuration with every
    non-world field at its default, truss_des/optimum/optimum.py ``world_config``). ``bound_kind``:
    ``exact`` (steps = lower_bound, proven), ``upper`` (steps is the best schedule found, lower_bound
    is proven), ``lower`` (no schedule found: steps NULL). ``schedule``: JSON text, a list per HOSV of
    its action (0-3) at each step.
    """

    __tablename__ = "optima"
    __table_args__ = (CheckConstraint(_one_of("bound_kind", BOUND_KINDS), name="bound_kind"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    hosv: Mapped[int] = mapped_column(Integer)
    geometry: Mapped[str] = mapped_column(String(16))
    config_fingerprint: Mapped[str] = mapped_column(String(32), unique=True)
    steps: Mapped[int | None] = mapped_column(Integer)
    bound_kind: Mapped[str] = mapped_column(String(8))
    lower_bound: Mapped[int] = mapped_column(Integer)
    schedule: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime]
    # after the columns other code relies on: how it was found
    triangles: Mapped[int] = mapped_column(Integer)
    config: Mapped[dict[str, Any]]
    time_limit: Mapped[float] = mapped_column(Double)
    solve_seconds: Mapped[float] = mapped_column(Double)
    expanded: Mapped[int] = mapped_column(BigInteger)
    model_revision: Mapped[int] = mapped_column(Integer)
    package_version: Mapped[str] = mapped_column(String(64))


# the relations users query (docs/schema.md), tables and views alike
TABLES = [Sweep.__table__, Run.__table__, Iteration.__table__, FiredRule.__table__, Deadlock.__table__,
          DeadlockWait.__table__, RuleStrength.__table__]
