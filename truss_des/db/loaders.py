"""pandas loaders for notebooks: one function per table, a URL or path in, a DataFrame out.

Records become DataFrames in one place (Mesa's lesson), so notebooks do not each re-learn the
schema's joins and types. Filters are keyword arguments named after columns: a single value
selects equality, a list, tuple or set selects any of them, ``None`` is no filter. Loading never
creates or changes a database: SQLite files are opened read-only, and a missing file is an error.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import pandas as pd
from sqlalchemy import Table, bindparam, select, text

from truss_des.db.database import Target, reading
from truss_des.db.models import Deadlock, DeadlockWait, FiredRule, Iteration, Run, RuleStrength, Sweep

_ORDER = {
    "sweeps": ("id",), "runs": ("id",), "iterations": ("run_id", "number"),
    "fired_rules": ("run_id", "iteration", "hosv", "order_i"), "deadlocks": ("run_id", "iteration"),
    "deadlock_waits": ("run_id", "iteration", "hosv"), "rules": ("run_id", "hosv", "rule_id"),
}


def _load(target: Target, table: Table, filters: dict[str, Any]) -> pd.DataFrame:
    query = select(table)
    for name, value in filters.items():
        if value is None:
            continue
        if name not in table.c:
            raise ValueError(f"{table.name} has no column {name!r}; columns: {', '.join(table.c.keys())}")
        column = table.c[name]
        if isinstance(value, (list, tuple, set, frozenset)) or (
                isinstance(value, Iterable) and not isinstance(value, (str, bytes))):
            query = query.where(column.in_(list(value)))
        else:
            query = query.where(column == value)
    query = query.order_by(*(table.c[name] for name in _ORDER[table.name]))
    with reading(target) as connection:
        return pd.read_sql(query, connection)


def load_sweeps(url: Target, **filters: Any) -> pd.DataFrame:
    """Sweeps (name, spec, root seed), filtered by any column."""
    return _load(url, Sweep.__table__, filters)


def load_runs(url: Target, *, sweep_id: Any = None, method: Any = None, hosv: Any = None,
              status: Any = None, **filters: Any) -> pd.DataFrame:
    """Runs with every parameter column and their summary, e.g. ``load_runs(db, method=["d", "e"])``."""
    return _load(url, Run.__table__, dict(sweep_id=sweep_id, method=method, hosv=hosv, status=status, **filters))


def load_iterations(url: Target, run_id: Any = None, *, outcome: Any = None,
                    **filters: Any) -> pd.DataFrame:
    """Iterations (outcome, steps, fired-rule count, deadlock kind): the learning curve of each run."""
    return _load(url, Iteration.__table__, dict(run_id=run_id, outcome=outcome, **filters))


def load_fired_rules(url: Target, run_id: Any = None, iteration: Any = None, *, hosv: Any = None,
                     **filters: Any) -> pd.DataFrame:
    """The fired-rule trace with every strength update; give ``run_id`` (and ``iteration``) on big databases."""
    return _load(url, FiredRule.__table__, dict(run_id=run_id, iteration=iteration, hosv=hosv, **filters))


def load_deadlocks(url: Target, run_id: Any = None, *, kind: Any = None, **filters: Any) -> pd.DataFrame:
    """Deadlocks: when, which kind of Fig. 7, which HOSV detected it, and the evidence."""
    return _load(url, Deadlock.__table__, dict(run_id=run_id, kind=kind, **filters))


def load_waits(url: Target, run_id: Any = None, iteration: Any = None, **filters: Any) -> pd.DataFrame:
    """Every HOSV's wait at each deadlock: where, holding what, waiting for what, since when, blocked by whom."""
    return _load(url, DeadlockWait.__table__, dict(run_id=run_id, iteration=iteration, **filters))


def load_rules(url: Target, run_id: Any = None, *, hosv: Any = None, **filters: Any) -> pd.DataFrame:
    """Each HOSV's rule set with initial and final strengths."""
    return _load(url, RuleStrength.__table__, dict(run_id=run_id, hosv=hosv, **filters))


# the views of migrations 0002-0006 (docs/schema.md, *Views*) and the order their rows come in
VIEW_ORDER = {
    "run_summary": ("run_id",), "learning_curve": ("run_id", "iteration"), "deadlock_kinds": ("method", "hosv", "kind"),
    "rule_usage": ("run_id", "hosv", "rule_id"), "firing_candidates": ("run_id", "iteration", "hosv", "order_i"),
    "deadlock_penalty": ("run_id", "iteration"), "rule_saturation": ("run_id", "hosv", "iteration"),
    "frozen_runs": ("run_id",),
}


def load_view(url: Target, name: str, run_id: Any = None) -> pd.DataFrame:
    """A documented view, e.g. ``load_view(db, "deadlock_penalty", run_id=[3, 4])``; ``run_id`` narrows
    it (the mechanism views read the fired-rule trace: give run ids on big databases)."""
    if name not in VIEW_ORDER:
        raise ValueError(f"no view {name!r}; views: {', '.join(VIEW_ORDER)}")
    sql = f"SELECT * FROM {name}"  # name is one of VIEW_ORDER's: nothing from the caller reaches the SQL
    params: dict[str, Any] = {}
    if run_id is not None:
        sql += " WHERE run_id IN :ids"
        params["ids"] = list(run_id) if isinstance(run_id, (list, tuple, set, frozenset)) else [run_id]
    query = text(sql + " ORDER BY " + ", ".join(VIEW_ORDER[name]))
    if params:
        query = query.bindparams(bindparam("ids", expanding=True))
    with reading(url) as connection:
        return pd.read_sql(query, connection, params=params or None)


__all__ = ["load_sweeps", "load_runs", "load_iterations", "load_fired_rules", "load_deadlocks", "load_waits",
           "load_rules", "load_view"]


def load_optima(url: Target) -> pd.DataFrame:
    """The optima (``truss-des optimum``): hosv, geometry, config_fingerprint, steps, bound_kind, lower_bound,
    schedule (JSON text), created_at and how each was found, ordered by geometry and hosv."""
    from truss_des.db.optima import load_optima as load

    with reading(url) as connection:
        return load(connection)
