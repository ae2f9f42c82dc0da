"""Read-only queries the audit needs, on one connection, with SQLAlchemy Core.

An audit must never change the database it explains, so it reads through
:func:`truss_des.db.database.reading`: a read-only connection, the one ``truss-des query`` gives users
(a missing file is an error, not a new empty database). Every query is keyed by the primary keys of the schema, so an audit reads only
the one iteration it explains — except one: the strengths an HOSV's *unfired* alternatives had
when the iteration ran. Those were last written by some earlier iteration, so the audit reads the
run's earlier trace backwards, a growing span of iterations at a time (each a key range of the
compact trace), until it has seen every rule it needs (:func:`strengths_before`; the figures are in
``benchmarks/bench_audit.py``). ``fired_rules`` is a view since schema revision 0007, so no index can
be added to it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, and_, func, select

from truss_des.audit.model import AuditError, RunInfo
from truss_des.config import LearningConfig
from truss_des.db.database import reading  # noqa: F401 - the audit reads through load.reading
from truss_des.db.models import Deadlock, DeadlockWait, Fault, FiredRule, Iteration, Run, RuleStrength

FIRED = FiredRule.__table__
WAITS = DeadlockWait.__table__
RULES = RuleStrength.__table__
ITERATIONS = Iteration.__table__
DEADLOCKS = Deadlock.__table__
RUNS = Run.__table__
FAULTS = Fault.__table__


def run_info(conn: Connection, run_id: int) -> RunInfo:
    row = conn.execute(select(RUNS.c.id, RUNS.c.status, RUNS.c.method, RUNS.c.hosv, RUNS.c.seed, RUNS.c.firing,
                              RUNS.c.deadlock_period, RUNS.c.config).where(RUNS.c.id == run_id)).first()
    if row is None:
        low, high, count = conn.execute(select(func.min(RUNS.c.id), func.max(RUNS.c.id), func.count())).one()
        there = "no runs" if not count else f"{count} run{'s' if count != 1 else ''} (ids {low}–{high})"
        raise AuditError(f"no run {run_id} in this database; it holds {there}")
    stored = conn.scalar(select(func.count()).select_from(ITERATIONS).where(ITERATIONS.c.run_id == run_id))
    config = row.config or {}
    learning = (config.get("learning") or {}) if isinstance(config, dict) else {}
    zero = learning.get("zero_strength", "uniform")
    learner = learning.get("learner", "profit-sharing")
    schedule = None
    if learner == "q-learning":
        defaults = LearningConfig.model_fields
        schedule = tuple(float(learning.get(name, defaults[name].default))
                         for name in ("q_epsilon", "q_epsilon_decay", "q_epsilon_min"))
    return RunInfo(id=row.id, status=row.status, method=row.method, hosv=row.hosv, seed=row.seed, firing=row.firing,
                   deadlock_period=row.deadlock_period, iterations=stored, zero_strength=zero, learner=learner,
                   q_schedule=schedule)


def stored_run(conn: Connection, run_id: int) -> tuple[str | None, dict]:
    """The run's ``trace_level`` (NULL: stored before levels existed, in full) and its configuration."""
    row = conn.execute(select(RUNS.c.trace_level, RUNS.c.config).where(RUNS.c.id == run_id)).first()
    return (None, {}) if row is None else (row.trace_level, row.config or {})


def iteration_row(conn: Connection, run: RunInfo, number: int) -> Any:
    row = conn.execute(select(ITERATIONS).where(ITERATIONS.c.run_id == run.id,
                                                ITERATIONS.c.number == number)).first()
    if row is None:
        there = f"iterations 1–{run.iterations}" if run.iterations else "no iterations"
        raise AuditError(f"run {run.id} has no iteration {number}; it has {there} (status {run.status})")
    return row


def deadlocked_iterations(conn: Connection, run_id: int, kind: str | None = None) -> list[int]:
    """The run's deadlocked iterations (of ``kind``), from the iteration rows: every trace level has them."""
    query = select(ITERATIONS.c.number).where(ITERATIONS.c.run_id == run_id, ITERATIONS.c.deadlock_kind.is_not(None))
    if kind is not None:
        query = query.where(ITERATIONS.c.deadlock_kind == kind)
    return list(conn.scalars(query.order_by(ITERATIONS.c.number)))


def deadlock_row(conn: Connection, run_id: int, number: int) -> Any:
    return conn.execute(select(DEADLOCKS).where(DEADLOCKS.c.run_id == run_id,
                                                DEADLOCKS.c.iteration == number)).first()


def wait_rows(conn: Connection, run_id: int, number: int) -> list[Any]:
    return list(conn.execute(select(WAITS).where(WAITS.c.run_id == run_id, WAITS.c.iteration == number)
                             .order_by(WAITS.c.hosv)))


def fault_rows(conn: Connection, run_id: int, number: int) -> list[Any]:
    """The faults in force in iteration ``number`` (issue 15), each as the row of its strike: when and where
    the HOSV failed (in this iteration or an earlier one), what it held, its mode and parameters."""
    in_force = list(conn.scalars(select(FAULTS.c.hosv).where(
        FAULTS.c.run_id == run_id, FAULTS.c.iteration == number, FAULTS.c.event.in_(("strike", "ongoing")))
        .order_by(FAULTS.c.hosv)))
    rows = []
    for hosv in in_force:
        row = conn.execute(select(FAULTS).where(
            FAULTS.c.run_id == run_id, FAULTS.c.hosv == hosv, FAULTS.c.event == "strike", FAULTS.c.iteration <= number)
            .order_by(FAULTS.c.iteration.desc()).limit(1)).first()
        if row is not None:
            rows.append(row)
    return rows


def fired_rows(conn: Connection, run_id: int, number: int) -> list[Any]:
    return list(conn.execute(select(FIRED).where(FIRED.c.run_id == run_id, FIRED.c.iteration == number)
                             .order_by(FIRED.c.hosv, FIRED.c.order_i)))


def fired_count(conn: Connection, run_id: int, number: int) -> int:
    """How many fired-rule rows iteration ``number`` has stored."""
    return conn.scalar(select(func.count()).select_from(FIRED).where(FIRED.c.run_id == run_id,
                                                                     FIRED.c.iteration == number)) or 0


def rule_rows(conn: Connection, run_id: int) -> list[Any]:
    return list(conn.execute(select(RULES).where(RULES.c.run_id == run_id).order_by(RULES.c.hosv, RULES.c.rule_id)))


@dataclass(frozen=True)
class Outcomes:
    by_outcome: dict[str, int]
    by_kind: dict[str, int]


def outcome_counts(conn: Connection, run_id: int) -> Outcomes:
    rows = conn.execute(select(ITERATIONS.c.outcome, ITERATIONS.c.deadlock_kind, func.count())
                        .where(ITERATIONS.c.run_id == run_id)
                        .group_by(ITERATIONS.c.outcome, ITERATIONS.c.deadlock_kind))
    by_outcome: dict[str, int] = {}
    by_kind: dict[str, int] = {}
    for outcome, kind, count in rows:
        by_outcome[outcome] = by_outcome.get(outcome, 0) + count
        if kind is not None:
            by_kind[kind] = by_kind.get(kind, 0) + count
    return Outcomes(by_outcome, dict(sorted(by_kind.items())))


def deadlock_list_rows(conn: Connection, run_id: int, kind: str | None) -> tuple[list[Any], list[Any]]:
    """The run's deadlocks (filtered by kind) and the waiting HOSVs of each."""
    heads = select(DEADLOCKS).where(DEADLOCKS.c.run_id == run_id)
    waits = (select(WAITS.c.iteration, WAITS.c.hosv)
             .where(WAITS.c.run_id == run_id, WAITS.c.waiting_for.is_not(None)))
    if kind is not None:
        heads = heads.where(DEADLOCKS.c.kind == kind)
        waits = waits.join(DEADLOCKS, and_(DEADLOCKS.c.run_id == WAITS.c.run_id,
                                           DEADLOCKS.c.iteration == WAITS.c.iteration)).where(DEADLOCKS.c.kind == kind)
    return (list(conn.execute(heads.order_by(DEADLOCKS.c.iteration))),
            list(conn.execute(waits.order_by(WAITS.c.iteration, WAITS.c.hosv))))


# -- strengths of rules that did not fire in the audited iteration ----------------------------------

MAX_SPAN = 128  # iterations read at once at most (~40 000 fired rules in a default run)


def strengths_before(conn: Connection, run_id: int, number: int,
                     pairs: Iterable[tuple[int, int]]) -> dict[tuple[int, int], float]:
    """Strength of each (hosv, rule_id) at the start of iteration ``number``.

    That is the ``strength_after`` of the rule's latest firing in an earlier iteration; pairs that
    never fired before are missing from the result (their strength is the initial one).

    The run's earlier trace is read backwards a span of iterations at a time (1, 2, 4, ... up to
    :data:`MAX_SPAN` iterations, each a key range of ``fired_rules``), stopping as soon as every wanted rule has been seen: most
    rules fired in the last few iterations, and only a rule that never fired reads the whole run.
    """
    wanted = sorted(set(pairs))
    if not wanted or number <= 1:
        return {}
    missing = set(wanted)
    hosvs = sorted({h for h, _ in wanted})
    rules = sorted({r for _, r in wanted})
    found: dict[tuple[int, int], float] = {}
    high, span = number - 1, 1
    while missing and high >= 1:
        low = max(1, high - span + 1)
        query = (select(FIRED.c.iteration, FIRED.c.hosv, FIRED.c.order_i, FIRED.c.rule_id, FIRED.c.strength_after)
                 .where(FIRED.c.run_id == run_id, FIRED.c.iteration >= low, FIRED.c.iteration <= high,
                        FIRED.c.hosv.in_(hosvs), FIRED.c.rule_id.in_(rules)))
        rows = sorted(conn.execute(query), key=lambda r: (r.iteration, r.order_i), reverse=True)
        for row in rows:  # newest first: a rule's first row here is its latest firing in the span
            key = (row.hosv, row.rule_id)
            if key in missing:
                found[key] = row.strength_after
                missing.discard(key)
        high, span = low - 1, min(span * 2, MAX_SPAN)
    return found

