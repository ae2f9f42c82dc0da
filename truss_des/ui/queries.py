"""The SQL the dashboard's pages need: small finders that take a read-only connection.

The runs page must stay fast on a database of 10,000 runs, so filtering, sorting, counting and
paging all happen in SQL (``LIMIT``/``OFFSET`` over an order that ends with ``id``, so pages never
overlap). Nothing a request sends is put into SQL text: columns to sort by and to show come from
:data:`RUN_COLUMNS`, configuration fields from the configuration's own field list, and every value is
a bound parameter. Filters are parsed and validated here (:func:`parse_filters`), with a message for
each bad value (:class:`FilterError`, shown as a 400 page).

The fired-rule trace is read only through the name ``fired_rules`` (a table today, possibly a view
over a compact table tomorrow), with one aggregate per run (:func:`chosen_rule_strengths`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from sqlalchemy import Connection, bindparam, func, select, text

from truss_des.db.models import Iteration, Run, RuleStrength, Sweep
from truss_des.db.runs import CONVERGED, STATUSES, FilterError, RunFilter, config_fields, run_conditions, where_item
from truss_des.vocabulary import METHODS

RUNS = Run.__table__
SWEEPS = Sweep.__table__
ITERATIONS = Iteration.__table__
RULES = RuleStrength.__table__

# the runs table's columns, in display order: (column, heading); sorting is allowed on each
RUN_COLUMNS: tuple[tuple[str, str], ...] = (
    ("id", "run"), ("sweep_id", "sweep"), ("method", "method"), ("hosv", "HOSVs"), ("seed", "seed"),
    ("status", "status"), ("converged", "converged"), ("iterations", "iterations"),
    ("convergence_iteration", "converged at"), ("learned_steps", "learned steps"), ("best_steps", "best steps"),
    ("completed_iterations", "completed"), ("deadlocks", "deadlocks"), ("step_caps", "step caps"),
    ("firing", "firing"), ("rule_set", "rule set"), ("trace_level", "trace"), ("wall_time", "wall s"),
    ("started_at", "started"),
)
SORTABLE = tuple(name for name, _ in RUN_COLUMNS)
PAGE_SIZES = (25, 50, 100, 200, 500)
DEFAULT_PAGE_SIZE = 50


# -- the runs page ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class RunFilters(RunFilter):
    """What the runs page was asked for, validated: the selection (:class:`~truss_des.db.runs.RunFilter`,
    the one ``truss-des runs`` uses) and how to show it; ``query`` gives it back as URL parameters."""

    sort: str = "id"
    order: str = "asc"
    page: int = 1
    per: int = DEFAULT_PAGE_SIZE

    def query(self, **changes: Any) -> list[tuple[str, str]]:
        """URL parameters for these filters, with ``changes`` (e.g. another page or sort)."""
        values = {"method": self.method, "hosv": self.hosv, "seed": self.seed, "status": self.status,
                  "converged": self.converged, "sweep": self.sweep, "sort": self.sort, "order": self.order,
                  "page": self.page, "per": self.per} | changes
        pairs: list[tuple[str, str]] = []
        for key, value in values.items():
            if value is None or value == ():
                continue
            if key == "hosv":
                pairs.append((key, ",".join(str(v) for v in value)))
            elif isinstance(value, tuple):
                pairs.extend((key, str(v)) for v in value)
            else:
                pairs.append((key, str(value)))
        pairs.extend(("where", f"{name}={value}") for name, value in changes.get("where", self.where))
        return pairs


def _one(params: Mapping[str, Sequence[str]], name: str) -> str | None:
    values = [v for v in params.get(name, ()) if v.strip() != ""]
    if len(values) > 1:
        raise FilterError(f"{name} given {len(values)} times; give it once")
    return values[0].strip() if values else None


def _integer(name: str, text_value: str | None, low: int | None = None) -> int | None:
    if text_value is None:
        return None
    try:
        value = int(text_value)
    except ValueError:
        raise FilterError(f"{name} must be a whole number, not {text_value!r}") from None
    if low is not None and value < low:
        raise FilterError(f"{name} must be at least {low}, not {value}")
    return value


def parse_filters(params: Mapping[str, Sequence[str]]) -> RunFilters:
    """The runs page's URL parameters (each name -> every value given) as :class:`RunFilters`."""
    methods = tuple(dict.fromkeys(v for v in params.get("method", ()) if v))
    for method in methods:
        if method not in METHODS:
            raise FilterError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    hosv_text = _one(params, "hosv")
    hosv: tuple[int, ...] = ()
    if hosv_text is not None:
        hosv = tuple(_integer("hosv", part.strip(), 1) for part in hosv_text.split(",") if part.strip())  # type: ignore[misc]
    status = _one(params, "status")
    if status is not None and status not in STATUSES:
        raise FilterError(f"status must be one of {', '.join(STATUSES)}, not {status!r}")
    converged = _one(params, "converged")
    if converged is not None and converged not in CONVERGED:
        raise FilterError(f"converged must be yes, no or unknown, not {converged!r}")
    where = tuple(where_item(item) for item in params.get("where", ()) if item.strip())
    sort = _one(params, "sort") or "id"
    if sort not in SORTABLE:
        raise FilterError(f"sort must be one of {', '.join(SORTABLE)}, not {sort!r}")
    order = _one(params, "order") or "asc"
    if order not in ("asc", "desc"):
        raise FilterError(f"order must be asc or desc, not {order!r}")
    per = _integer("per", _one(params, "per"), 1) or DEFAULT_PAGE_SIZE
    if per not in PAGE_SIZES:
        raise FilterError(f"per must be one of {', '.join(map(str, PAGE_SIZES))}, not {per}")
    return RunFilters(method=methods, hosv=hosv, seed=_integer("seed", _one(params, "seed")), status=status,
                      converged=converged, sweep=_integer("sweep", _one(params, "sweep")), where=where, sort=sort,
                      order=order, page=_integer("page", _one(params, "page"), 1) or 1, per=per)


@dataclass(frozen=True)
class RunPage:
    rows: list[dict[str, Any]]
    total: int
    page: int
    pages: int
    filters: RunFilters
    sweep_names: dict[int, str] = field(default_factory=dict)


def runs_page(conn: Connection, filters: RunFilters) -> RunPage:
    """One page of the runs table, with the number of runs that match and the sweeps' names."""
    conditions = run_conditions(filters)
    total = conn.scalar(select(func.count()).select_from(RUNS).where(*conditions)) or 0
    pages = max(1, math.ceil(total / filters.per))
    page = min(filters.page, pages)
    key = RUNS.c[filters.sort]
    ordering = [key.desc() if filters.order == "desc" else key.asc()]
    if filters.sort != "id":
        ordering.append(RUNS.c.id.desc() if filters.order == "desc" else RUNS.c.id.asc())
    if conn.dialect.name == "postgresql":  # NULLs sort as in SQLite: first ascending, last descending
        ordering[0] = ordering[0].nulls_last() if filters.order == "desc" else ordering[0].nulls_first()
    # two steps: the page's ids (a sort of narrow rows: a run's row is wide, its configuration is JSON),
    # then those rows by primary key
    ids = list(conn.scalars(select(RUNS.c.id).where(*conditions).order_by(*ordering)
                            .limit(filters.per).offset((page - 1) * filters.per)))
    shown = [RUNS.c[name] for name, _ in RUN_COLUMNS]
    found = {row.id: dict(row._mapping) for row in conn.execute(select(*shown).where(RUNS.c.id.in_(ids)))}
    rows = [found[i] for i in ids]
    return RunPage(rows=rows, total=int(total), page=page, pages=pages, filters=filters,
                   sweep_names=sweep_names(conn))


def sweep_names(conn: Connection) -> dict[int, str]:
    return {int(i): str(n) for i, n in conn.execute(select(SWEEPS.c.id, SWEEPS.c.name).order_by(SWEEPS.c.id))}


# -- one run ---------------------------------------------------------------------------------------

def run_row(conn: Connection, run_id: int) -> dict[str, Any] | None:
    row = conn.execute(select(RUNS).where(RUNS.c.id == run_id)).first()
    return None if row is None else dict(row._mapping)


def iteration_rows(conn: Connection, run_id: int) -> list[tuple[int, str, int, str | None, str | None]]:
    """(number, outcome, steps, deadlock kind, sub-kind) of every stored iteration, in order."""
    query = (select(ITERATIONS.c.number, ITERATIONS.c.outcome, ITERATIONS.c.steps, ITERATIONS.c.deadlock_kind,
                    ITERATIONS.c.deadlock_subkind)
             .where(ITERATIONS.c.run_id == run_id).order_by(ITERATIONS.c.number))
    return [tuple(row) for row in conn.execute(query)]  # type: ignore[misc]


def iteration_row(conn: Connection, run_id: int, number: int) -> dict[str, Any] | None:
    row = conn.execute(select(ITERATIONS).where(ITERATIONS.c.run_id == run_id,
                                                ITERATIONS.c.number == number)).first()
    return None if row is None else dict(row._mapping)


def rule_rows(conn: Connection, run_id: int) -> list[dict[str, Any]]:
    query = select(RULES).where(RULES.c.run_id == run_id).order_by(RULES.c.hosv, RULES.c.rule_id)
    return [dict(row._mapping) for row in conn.execute(query)]


def _overlap(first: str, second: str) -> bool:
    """Whether some local state matches both conditions (``#`` matches anything)."""
    return all(a == b or "#" in (a, b) for a, b in zip(first.split(), second.split()))


def choice_rules(rules: Sequence[Mapping[str, Any]]) -> list[int]:
    """The rule ids that can compete in a roulette: their condition overlaps another rule's of the same
    HOSV that has another action. These are the rules learning can move; the rest are routines."""
    by_hosv: dict[int, list[tuple[int, str, int]]] = {}
    for rule in rules:
        by_hosv.setdefault(int(rule["hosv"]), []).append(
            (int(rule["rule_id"]), str(rule["condition"]), int(rule["action"])))
    chosen: set[int] = set()
    for own in {tuple(sorted(v)) for v in by_hosv.values()}:  # HOSVs usually share one rule set
        chosen.update(_competing(own))
    return sorted(chosen)


@lru_cache(maxsize=64)
def _competing(rules: tuple[tuple[int, str, int], ...]) -> frozenset[int]:
    return frozenset(rule_id for rule_id, condition, action in rules
                     if any(other != rule_id and other_action != action and _overlap(other_condition, condition)
                            for other, other_condition, other_action in rules))


def chosen_rule_strengths(conn: Connection, run_id: int, rule_ids: Sequence[int], iterations: int,
                          rules: Sequence[Mapping[str, Any]]) -> dict[int, list[float | None]]:
    """For each rule id, its strength at the start of iterations 1..``iterations``, averaged over the HOSVs.

    Exact from one aggregate: a rule's strength changes only at the end of an iteration in which it
    fired, and every firing in one iteration has the same ``strength_before``; so an HOSV's rule has,
    at the start of iteration k, the ``strength_before`` of its first firing at or after k, or — past
    its last firing — its final strength (``rules.final_strength``).
    """
    if not rule_ids or iterations <= 0:
        return {}
    query = text("SELECT iteration, hosv, rule_id, MIN(strength_before) FROM fired_rules "
                 "WHERE run_id = :run AND rule_id IN :rules GROUP BY iteration, hosv, rule_id "
                 "ORDER BY hosv, rule_id, iteration").bindparams(bindparam("rules", expanding=True))
    fired: dict[tuple[int, int], list[tuple[int, float]]] = {}
    for number, hosv, rule_id, strength in conn.execute(query, {"run": run_id, "rules": list(rule_ids)}):
        fired.setdefault((int(hosv), int(rule_id)), []).append((int(number), float(strength)))
    final = {(int(r["hosv"]), int(r["rule_id"])): float(r["final_strength"]) for r in rules}
    initial = {(int(r["hosv"]), int(r["rule_id"])): float(r["initial_strength"]) for r in rules}
    wanted = set(rule_ids)
    sums: dict[int, list[float]] = {r: [0.0] * iterations for r in rule_ids}
    counts: dict[int, int] = {r: 0 for r in rule_ids}
    for key in sorted(set(final) | set(fired)):
        hosv, rule_id = key
        if rule_id not in wanted:
            continue
        series = _strength_series(fired.get(key, []), final.get(key), initial.get(key), iterations)
        if series is None:
            continue
        counts[rule_id] += 1
        total = sums[rule_id]
        for k, value in enumerate(series):
            total[k] += value
    return {r: [s / counts[r] for s in sums[r]] for r in rule_ids if counts[r]}


def _strength_series(firings: list[tuple[int, float]], final: float | None, initial: float | None,
                     iterations: int) -> list[float] | None:
    """Strength at the start of each iteration 1..n from the (iteration, strength_before) of its firings."""
    if final is None and not firings:
        return None
    series: list[float] = []
    at = 0
    tail = final if final is not None else (firings[-1][1] if firings else initial)
    for k in range(1, iterations + 1):
        while at < len(firings) and firings[at][0] < k:
            at += 1
        series.append(firings[at][1] if at < len(firings) else float(tail))  # type: ignore[arg-type]
    return series


def fired_rule_count(conn: Connection, run_id: int) -> int:
    """How many fired-rule rows the run has (0: stored without its trace)."""
    query = text("SELECT COUNT(*) FROM (SELECT 1 FROM fired_rules WHERE run_id = :run LIMIT 1) AS probe")
    return int(conn.scalar(query, {"run": run_id}) or 0)


def runs_by_ids(conn: Connection, run_ids: Sequence[int]) -> list[dict[str, Any]]:
    query = select(RUNS).where(RUNS.c.id.in_(list(run_ids))).order_by(RUNS.c.id)
    return [dict(row._mapping) for row in conn.execute(query)]


def iterations_of(conn: Connection, run_ids: Sequence[int]) -> list[tuple[int, int, str, int]]:
    """(run_id, number, outcome, steps) of the runs' iterations."""
    query = (select(ITERATIONS.c.run_id, ITERATIONS.c.number, ITERATIONS.c.outcome, ITERATIONS.c.steps)
             .where(ITERATIONS.c.run_id.in_(list(run_ids)))
             .order_by(ITERATIONS.c.run_id, ITERATIONS.c.number))
    return [tuple(row) for row in conn.execute(query)]  # type: ignore[misc]


def sweep_row(conn: Connection, sweep_id: int) -> dict[str, Any] | None:
    row = conn.execute(select(SWEEPS).where(SWEEPS.c.id == sweep_id)).first()
    return None if row is None else dict(row._mapping)


def sweeps_overview(conn: Connection) -> list[dict[str, Any]]:
    """Every sweep with how many runs it has and how many finished."""
    counts = {int(s): (int(n), int(c or 0)) for s, n, c in conn.execute(
        select(RUNS.c.sweep_id, func.count(),
               func.count().filter(RUNS.c.status == "complete")).where(RUNS.c.sweep_id.is_not(None))
        .group_by(RUNS.c.sweep_id))}
    rows = []
    for row in conn.execute(select(SWEEPS).order_by(SWEEPS.c.id)):
        data = dict(row._mapping)
        data["runs"], data["complete"] = counts.get(int(row.id), (0, 0))
        rows.append(data)
    return rows


__all__ = ["FilterError", "RUN_COLUMNS", "RunFilters", "RunPage", "choice_rules", "chosen_rule_strengths",
           "config_fields", "parse_filters", "runs_page"]
