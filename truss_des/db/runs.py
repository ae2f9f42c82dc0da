"""The stored runs, as a selection to list (``truss-des runs``, the dashboard's runs page: one
:class:`RunFilter`, one :func:`run_conditions`) and as a lookup by configuration (``run`` reusing a stored
run, as a sweep does).

A run is a function of its configuration and seed, and ``runs.config_fingerprint`` hashes both (with the
model revision), so two runs with one fingerprint are the same computation. :func:`find_complete` is how
``truss-des run`` finds that it has already done what it is asked to do.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from sqlalchemy import func, select

from truss_des.db.database import Target, reading
from truss_des.db.models import RUN_STATUSES, Iteration, Run
from truss_des.errors import StoreError
from truss_des.sim.records import RunSummary
from truss_des.trace import stored_level
from truss_des.vocabulary import DEADLOCK_KIND_COLUMNS, DEADLOCK_KINDS, TRACE_LEVELS

# the columns `truss-des runs` lists, in order (learner comes from the stored configuration)
COLUMNS = ("id", "status", "method", "learner", "hosv", "seed", "converged", "iterations", "learned_steps",
           "best_steps", "wall_time", "sweep_id", "trace_level", "config_fingerprint")
DEFAULT_LEARNER = "profit-sharing"  # runs stored before learning.learner existed learned this way
STATUSES = RUN_STATUSES
CONVERGED = ("yes", "no", "unknown")  # unknown: the run has not finished
RUNS = Run.__table__


class FilterError(ValueError):
    """A filter that cannot be used; the message says what is allowed."""


@dataclass(frozen=True)
class RunFilter:
    """Which runs to select, for ``truss-des runs`` and the dashboard's runs page alike: every field that is
    given must match (an empty tuple or None: any); ``where`` pairs a dotted configuration field with a value
    as the user typed it (:func:`where_item`); ``limit`` caps a listing (the newest first)."""

    method: tuple[str, ...] = ()
    hosv: tuple[int, ...] = ()
    seed: int | None = None
    status: str | None = None
    converged: str | None = None
    sweep: int | None = None
    where: tuple[tuple[str, str], ...] = ()
    limit: int | None = None


@lru_cache(maxsize=1)
def config_fields() -> tuple[str, ...]:
    """Every dotted configuration field a run stores (``learning.G``, ``rules.firing``, ...)."""
    from truss_des.config import build_config
    from truss_des.report.summary import flatten

    return tuple(sorted(flatten(build_config({}).to_dict())))


def where_item(item: str) -> tuple[str, str]:
    """``FIELD=VALUE`` as a (field, value) pair, the field checked against :func:`config_fields`."""
    name, sep, value = item.partition("=")
    name, value = name.strip(), value.strip()
    if not sep or not name:
        raise FilterError(f"a configuration filter is FIELD=VALUE, e.g. learning.G=0.25, not {item!r}")
    if name not in config_fields():
        raise FilterError(f"{name!r} is not a configuration field; fields: {', '.join(config_fields())}")
    if value.lower() in ("nan", "inf", "+inf", "-inf", "infinity", "-infinity"):
        raise FilterError(f"{name}: {value!r} is not a usable number")
    return name, value


def config_condition(name: str, value: str) -> Any:
    """``config`` (JSON) at the dotted path ``name`` equals ``value``, typed as the user wrote it."""
    element = RUNS.c.config[tuple(name.split("."))]
    lowered = value.lower()
    if lowered in ("null", "none"):
        return element.as_string().is_(None)
    if lowered in ("true", "false"):
        return element.as_boolean() == (lowered == "true")
    try:
        number = float(value)
    except ValueError:
        return element.as_string() == value
    return element.as_float() == number


def run_conditions(where: RunFilter) -> list[Any]:
    """The SQL conditions on table ``runs`` that select what ``where`` asks for (bound parameters only)."""
    found: list[Any] = []
    if where.method:
        found.append(RUNS.c.method.in_(where.method))
    if where.hosv:
        found.append(RUNS.c.hosv.in_(where.hosv))
    if where.seed is not None:
        found.append(RUNS.c.seed == where.seed)
    if where.status is not None:
        found.append(RUNS.c.status == where.status)
    if where.converged == "yes":
        found.append(RUNS.c.converged.is_(True))
    elif where.converged == "no":
        found.append(RUNS.c.converged.is_(False))
    elif where.converged == "unknown":
        found.append(RUNS.c.converged.is_(None))
    if where.sweep is not None:
        found.append(RUNS.c.sweep_id == where.sweep)
    found.extend(config_condition(name, value) for name, value in where.where)
    return found


def list_runs(target: Target, where: RunFilter = RunFilter()) -> list[dict[str, Any]]:
    """The stored runs matching ``where``, newest first, as dicts of :data:`COLUMNS`."""
    query = select(Run.id, Run.status, Run.method, Run.config, Run.hosv, Run.seed, Run.converged, Run.iterations,
                   Run.learned_steps, Run.best_steps, Run.wall_time, Run.sweep_id, Run.trace_level,
                   Run.config_fingerprint).where(*run_conditions(where)).order_by(Run.id.desc())
    if where.limit is not None:
        query = query.limit(where.limit)
    with reading(target) as connection:
        rows = [dict(row._mapping) for row in connection.execute(query)]
    for row in rows:
        config = row.pop("config") or {}
        row["learner"] = (config.get("learning") or {}).get("learner", DEFAULT_LEARNER)
        row["converged"] = None if row["converged"] is None else bool(row["converged"])
        row["trace_level"] = stored_level(row["trace_level"])
    return [{name: row[name] for name in COLUMNS} for row in rows]


def _covers(stored: str | None, wanted: str) -> bool:
    """Whether a run stored at level ``stored`` holds everything level ``wanted`` stores."""
    return TRACE_LEVELS.index(stored_level(stored)) <= TRACE_LEVELS.index(wanted)


def find_complete(target: Target, fingerprint: str, trace: str) -> dict[str, Any] | None:
    """The newest run stored ``complete`` with this configuration fingerprint and at least the rows of
    ``trace``, as a dict of its columns; None when there is none (or no database yet)."""
    from truss_des.db.database import Database

    database = Database.of(target)
    path = database.sqlite_path
    if path is not None and not path.exists():
        return None
    query = select(Run).where(Run.config_fingerprint == fingerprint, Run.status == "complete").order_by(Run.id.desc())
    try:
        with reading(database) as connection:
            for row in connection.execute(query).mappings():
                if _covers(row["trace_level"], trace):
                    found = dict(row)
                    found["fired_rules"] = connection.scalar(
                        select(func.coalesce(func.sum(Iteration.fired_count), 0)).where(Iteration.run_id == row["id"]))
                    return found
    except StoreError:  # not readable as a truss-des database yet (another process is creating it): nothing
        return None     # to reuse; the store opened next makes every check of --db and reports what is wrong
    return None


def stored_summary(row: dict[str, Any]) -> RunSummary:
    """The :class:`RunSummary` a stored run's columns hold (its rule strengths are in the ``rules`` table)."""
    kinds = {kind: int(row[column]) for kind, column in zip(DEADLOCK_KINDS, DEADLOCK_KIND_COLUMNS) if row[column]}
    return RunSummary(bool(row["converged"]), int(row["iterations"]), row["convergence_iteration"],
                      row["learned_steps"], row["best_steps"], int(row["completed_iterations"]), kinds,
                      int(row["step_caps"] or 0), frozen_at=row["frozen_at"])
