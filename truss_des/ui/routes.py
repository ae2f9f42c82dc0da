"""One function per page: read what the page needs on one read-only connection, hand it to a template.

Each handler is a plain (synchronous) function; Starlette runs it in its thread pool, so a slow
query does not stall the server, and each request opens its own read-only connection
(:meth:`Dashboard.reading`). Something the database does not hold (a run, an iteration, a sweep) is
:class:`NotFound`, a 404 page; a bad filter is a 400 page that says what is allowed. The audit, the
report and the query guard are called exactly as the command line calls them.
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Connection, func, select
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import JSONResponse, RedirectResponse, Response
from starlette.templating import Jinja2Templates

from truss_des.db.database import Database, reading
from truss_des.db.runs import STATUSES, FilterError, config_fields
from truss_des.ui import charts, queries
from truss_des.vocabulary import DEADLOCK_KINDS, METHODS, OUTCOMES, Outcome

ITERATIONS_PER_PAGE = 100
MAX_COMPARED = 12
QUERY_TIMEOUT = 10.0  # seconds, as truss-des query --timeout
QUERY_MAX_ROWS = 1000


class NotFound(HTTPException):
    """What the URL names is not in the database (a 404 page with this message)."""

    def __init__(self, message: str) -> None:
        super().__init__(404, message)


class Cache:
    """A small thread-safe LRU of computed chart specifications (for finished runs only)."""

    def __init__(self, size: int = 32) -> None:
        self.size = size
        self.items: OrderedDict[Any, Any] = OrderedDict()
        self.lock = threading.Lock()

    def get(self, key: Any) -> Any:
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
            return None

    def put(self, key: Any, value: Any) -> None:
        with self.lock:
            self.items[key] = value
            self.items.move_to_end(key)
            while len(self.items) > self.size:
                self.items.popitem(last=False)


@dataclass(frozen=True)
class Dashboard:
    """What every page needs: the database (opened read-only per request), the templates, a chart cache."""

    database: Database
    templates: Jinja2Templates
    cache: Cache = field(default_factory=Cache)

    @contextlib.contextmanager
    def reading(self) -> Iterator[Connection]:
        """A read-only connection for one request (:func:`truss_des.db.database.reading`: an existing
        database, at this version's schema, opened read-only)."""
        with reading(self.database) as connection:
            yield connection

    def page(self, request: Request, name: str, status: int = 200, **context: Any) -> Response:
        context.setdefault("database", self.database.label)
        return self.templates.TemplateResponse(request, name, context, status_code=status)


def _params(request: Request) -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for key, value in request.query_params.multi_items():
        found.setdefault(key, []).append(value)
    return found


# -- runs ------------------------------------------------------------------------------------------

def home(request: Request) -> Response:
    return RedirectResponse(request.url_for("runs"), status_code=303)


def runs(request: Request) -> Response:
    board: Dashboard = request.app.state.board
    try:
        filters = queries.parse_filters(_params(request))
    except FilterError as exc:
        return board.page(request, "error.html", 400, title="bad filter", message=str(exc))
    with board.reading() as conn:
        page = queries.runs_page(conn, filters)
    return board.page(request, "runs.html", page=page, filters=filters, columns=queries.RUN_COLUMNS,
                      methods=METHODS, statuses=STATUSES, fields=config_fields(),
                      page_sizes=queries.PAGE_SIZES)


# -- one run ---------------------------------------------------------------------------------------

def run(request: Request) -> Response:
    board: Dashboard = request.app.state.board
    run_id = request.path_params["run_id"]
    outcome = request.query_params.get("outcome") or None
    if outcome is not None and outcome not in OUTCOMES:
        return board.page(request, "error.html", 400, title="bad filter",
                          message=f"outcome must be one of {', '.join(OUTCOMES)}, not {outcome!r}")
    try:
        ipage = max(1, int(request.query_params.get("ipage", "1")))
    except ValueError:
        return board.page(request, "error.html", 400, title="bad page", message="ipage must be a whole number")
    with board.reading() as conn:
        row = queries.run_row(conn, run_id)
        if row is None:
            raise NotFound(f"no run {run_id} in this database")
        iterations = queries.iteration_rows(conn, run_id)
        rules = queries.rule_rows(conn, run_id)
        has_trace = queries.fired_rule_count(conn, run_id) > 0
        sweep = queries.sweep_row(conn, row["sweep_id"]) if row["sweep_id"] is not None else None
    labels = {r["rule_id"]: charts.rule_label(r) for r in rules}
    chosen = queries.choice_rules(rules)
    shown = [it for it in iterations if outcome is None or it[1] == outcome]
    pages = max(1, -(-len(shown) // ITERATIONS_PER_PAGE))
    ipage = min(ipage, pages)
    figures = {"learning-curve": charts.learning_curve(row, iterations),
               "deadlock-kinds": charts.deadlock_kinds(iterations)}
    counts = {o: sum(1 for it in iterations if it[1] == o) for o in OUTCOMES}
    return board.page(request, "run.html", run=row, sweep=sweep, config=_flat_config(row["config"]),
                      figures=figures, counts=counts, outcomes=OUTCOMES, outcome=outcome,
                      has_trace=has_trace and bool(chosen) and bool(iterations),
                      trace_stored=has_trace,
                      iterations=shown[(ipage - 1) * ITERATIONS_PER_PAGE: ipage * ITERATIONS_PER_PAGE],
                      ipage=ipage, pages=pages, chosen=[labels[r] for r in chosen if r in labels],
                      summary=_summary(row))


def run_strengths(request: Request) -> Response:
    """The strengths chart of a run, as JSON: its own request, because it reads the run's whole fired-rule
    trace (a second or more for a 1000-iteration run) and the rest of the run page should not wait for it.
    A finished run's series is kept in memory (the database is only read; a finished run does not change)."""
    board: Dashboard = request.app.state.board
    run_id = request.path_params["run_id"]
    with board.reading() as conn:
        row = queries.run_row(conn, run_id)
        if row is None:
            raise NotFound(f"no run {run_id} in this database")
        key = (run_id, str(row["finished_at"])) if row["status"] != "running" else None
        spec = board.cache.get(key) if key is not None else None
        if spec is None:
            rules = queries.rule_rows(conn, run_id)
            chosen = queries.choice_rules(rules)
            count = conn.scalar(select(func.count()).select_from(queries.ITERATIONS)
                                .where(queries.ITERATIONS.c.run_id == run_id)) or 0
            series = queries.chosen_rule_strengths(conn, run_id, chosen, int(count), rules)
            spec = charts.strengths(series, {r["rule_id"]: charts.rule_label(r) for r in rules})
            if key is not None:
                board.cache.put(key, spec)
    return JSONResponse(spec)


SUMMARY_FIELDS = ("status", "converged", "iterations", "convergence_iteration", "learned_steps", "best_steps",
                  "completed_iterations", "deadlocks", *(f"deadlocks_{k}" for k in DEADLOCK_KINDS), "step_caps",
                  "frozen_at", "trace_level", "config_fingerprint", "package_version", "git_commit", "started_at",
                  "finished_at", "wall_time")


def _summary(row: dict[str, Any]) -> list[tuple[str, Any]]:
    return [(name, row.get(name)) for name in SUMMARY_FIELDS]


def _flat_config(config: Any) -> list[tuple[str, Any]]:
    from truss_des.report.summary import as_dict, flatten

    data = as_dict(config or {})
    return sorted((key, json.dumps(value) if not isinstance(value, str) else value)
                  for key, value in flatten(data).items())


# -- one iteration ---------------------------------------------------------------------------------

def _audit_or_page(request: Request) -> tuple[Any, Response | None]:
    """The audit of the iteration named by the URL, or the page to show instead (404, not a deadlock)."""
    from truss_des.audit import AuditError, audit_iteration
    from truss_des.replay import ReplayMismatch

    board: Dashboard = request.app.state.board
    run_id, number = request.path_params["run_id"], request.path_params["number"]
    with board.reading() as conn:
        row = queries.run_row(conn, run_id)
        if row is None:
            raise NotFound(f"no run {run_id} in this database")
        iteration = queries.iteration_row(conn, run_id, number)
        if iteration is None:
            raise NotFound(f"run {run_id} has no iteration {number}")
    if iteration["outcome"] != Outcome.DEADLOCK.value:
        message = (f"iteration {number} of run {run_id} did not deadlock (outcome {iteration['outcome']}, "
                   f"{iteration['steps']} steps): there is nothing to audit")
        return None, board.page(request, "iteration.html", run=row, iteration=iteration, audit=None,
                                message=message)
    try:
        return audit_iteration(board.database, run_id, number), None
    except (AuditError, ReplayMismatch) as exc:  # e.g. a run stored without its trace that does not replay here
        return None, board.page(request, "iteration.html", run=row, iteration=iteration, audit=None,
                                message=str(exc))


def iteration(request: Request) -> Response:
    board: Dashboard = request.app.state.board
    audit, other = _audit_or_page(request)
    if other is not None:
        return other
    data = audit.to_json()
    figures = {"gantt": charts.gantt(data), "wait-graph": charts.wait_graph(data)}
    return board.page(request, "iteration.html", run=data["run"], iteration=data["iteration"], audit=data,
                      figures=figures, firings=_by_hosv(data["fired_rules"]), message=None,
                      choices=[c for c in data["choices"] if len(c["candidates"]) > 1])


def iteration_json(request: Request) -> Response:
    """The audit's documented JSON (``truss-des audit --format json``, docs/audit.md)."""
    audit, other = _audit_or_page(request)
    if other is not None:
        return JSONResponse({"error": "not a deadlock"}, status_code=409)
    return JSONResponse(charts.clean(audit.to_json()))


def _by_hosv(firings: list[dict[str, Any]]) -> list[tuple[int, list[dict[str, Any]]]]:
    grouped: dict[int, list[dict[str, Any]]] = {}
    for firing in firings:
        grouped.setdefault(firing["hosv"], []).append(firing)
    return sorted(grouped.items())


# -- sweeps ----------------------------------------------------------------------------------------

def sweeps(request: Request) -> Response:
    board: Dashboard = request.app.state.board
    with board.reading() as conn:
        rows = queries.sweeps_overview(conn)
    return board.page(request, "sweeps.html", sweeps=rows)


def sweep(request: Request) -> Response:
    from truss_des.report import claims as claim_checks
    from truss_des.report.report import context_text, select
    from truss_des.report.summary import ReportError, summarize

    board: Dashboard = request.app.state.board
    sweep_id = request.path_params["sweep_id"]
    with board.reading() as conn:
        row = queries.sweep_row(conn, sweep_id)
        if row is None:
            raise NotFound(f"no sweep {sweep_id} in this database")
        members = queries.runs_page(conn, queries.RunFilters(sweep=sweep_id, per=500)).rows
    try:
        selection = select(board.database, sweep_id)
    except ReportError as exc:
        return board.page(request, "sweep.html", sweep=row, problem=str(exc), members=members, table=None,
                          claims=None, figures={}, context=None)
    table = summarize(selection)
    results = claim_checks.evaluate(table)
    return board.page(request, "sweep.html", sweep=row, problem=None, members=members,
                      table=charts.clean(table.to_dict(orient="records")), columns=list(table.columns),
                      claims=results, figures={"fig9": charts.fig9(table)}, context=context_text(selection))


def compare(request: Request) -> Response:
    board: Dashboard = request.app.state.board
    try:
        wanted = list(dict.fromkeys(int(v) for v in request.query_params.getlist("run")))
    except ValueError:
        return board.page(request, "error.html", 400, title="bad run id", message="run ids are whole numbers")
    if not 1 <= len(wanted) <= MAX_COMPARED:
        return board.page(request, "error.html", 400, title="choose runs",
                          message=f"select between 1 and {MAX_COMPARED} runs to compare (got {len(wanted)})")
    with board.reading() as conn:
        rows = queries.runs_by_ids(conn, wanted)
        missing = sorted(set(wanted) - {int(r["id"]) for r in rows})
        if missing:
            raise NotFound(f"no run {', '.join(map(str, missing))} in this database")
        iterations = queries.iterations_of(conn, wanted)
    configs = [dict(_flat_config(r["config"])) for r in rows]
    keys = sorted({k for c in configs for k in c})
    differing = [k for k in keys if len({c.get(k) for c in configs}) > 1]
    same = [k for k in keys if k not in differing]
    return board.page(request, "compare.html", runs=rows, configs=configs, differing=differing, same=same,
                      summary_fields=SUMMARY_FIELDS, figures={"compare": charts.compare_curves(rows, iterations)})


# -- query -----------------------------------------------------------------------------------------

def query(request: Request) -> Response:
    from truss_des.db.query import QueryError, run_query
    from truss_des.errors import StoreError

    board: Dashboard = request.app.state.board
    sql = request.query_params.get("sql", "")
    result, error = None, None
    if sql.strip():
        try:
            result = run_query(board.database, sql, timeout=QUERY_TIMEOUT, max_rows=QUERY_MAX_ROWS)
        except (QueryError, StoreError) as exc:
            error = str(exc)
    return board.page(request, "query.html", 400 if error else 200, sql=sql, result=result, error=error,
                      max_rows=QUERY_MAX_ROWS, timeout=QUERY_TIMEOUT)
