"""``truss-des runs``: the stored runs, newest first, as a table, CSV or JSON (as ``mlflow runs list``).

The command parses options and calls :func:`truss_des.db.runs.list_runs`; the table is the query
command's plain aligned text (never cut at the terminal's width).
"""

from __future__ import annotations

import csv
import sys
from enum import Enum
from typing import Annotated, Any, Optional

import typer

from truss_des.cli.common import DEFAULT_DB, fail, parse_db, user_errors
from truss_des.cli.output import print_json
from truss_des.db.models import RUN_STATUSES as STATUSES  # not db.runs: the CLI starts faster
from truss_des.errors import EXIT_USAGE
from truss_des.vocabulary import METHODS


EPILOG = (
    "Examples:\n\n"
    "  truss-des runs                                   (every run in truss-des.db, newest first)\n\n"
    "  truss-des runs --db paper.db --method e --hosv 7 --limit 5\n\n"
    "  truss-des runs --db paper.db --status interrupted\n\n"
    "  truss-des runs --db paper.db --sweep 1 --format csv > runs.csv\n\n"
    "  truss-des runs --db paper.db --converged yes --where learning.G=0.25 --where rules.firing=decision_point\n\n"
    "Columns: id, status, method, learner, hosv, seed, converged, iterations, learned_steps (steps of the "
    "learned plan), best_steps (fewest steps of a completed iteration), wall_time (s), sweep_id, trace_level, "
    "config_fingerprint. For anything else: truss-des query (docs/schema.md)."
)


class Format(str, Enum):
    table = "table"
    csv = "csv"
    json = "json"


def runs(
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL of the database.")] = DEFAULT_DB,
    method: Annotated[Optional[str], typer.Option(help="Only runs of this deadlock method (a..e).")] = None,
    hosv: Annotated[Optional[int], typer.Option(help="Only runs with this many HOSVs.")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Only runs with this seed.")] = None,
    status: Annotated[Optional[str], typer.Option(help=f"Only runs with this status: {', '.join(STATUSES)}.")] = None,
    converged: Annotated[Optional[str], typer.Option(
        help="Only runs that converged (yes), did not (no) or have not finished (unknown).")] = None,
    sweep: Annotated[Optional[int], typer.Option("--sweep", help="Only the runs stored by this sweep (its id).")] = None,
    where: Annotated[Optional[list[str]], typer.Option(
        help="Only runs whose configuration field FIELD has VALUE, as FIELD=VALUE (repeatable; all must hold).")] = None,
    limit: Annotated[Optional[int], typer.Option(help="At most this many runs (the newest).")] = None,
    format_: Annotated[Format, typer.Option("--format", "-f", help="table, csv or json.")] = Format.table,
) -> None:
    """List the stored runs, newest first: id, status, method, learner, HOSVs, seed, converged, iterations,
    steps, wall time."""
    from truss_des.db.runs import COLUMNS, CONVERGED, FilterError, RunFilter, list_runs, where_item

    if method is not None and method not in METHODS:
        raise fail(f"--method: unknown method {method!r}; allowed: {', '.join(METHODS)}", EXIT_USAGE)
    if status is not None and status not in STATUSES:
        raise fail(f"--status: unknown status {status!r}; allowed: {', '.join(STATUSES)}", EXIT_USAGE)
    if converged is not None and converged not in CONVERGED:
        raise fail(f"--converged: must be one of {', '.join(CONVERGED)} (got {converged!r})", EXIT_USAGE)
    if limit is not None and limit < 1:
        raise fail(f"--limit: must be at least 1 (got {limit})", EXIT_USAGE)
    try:
        pairs = tuple(where_item(item) for item in where or ())
    except FilterError as exc:
        raise fail(f"--where: {exc}", EXIT_USAGE) from None
    chosen = RunFilter(method=(method,) if method else (), hosv=(hosv,) if hosv is not None else (), seed=seed,
                       status=status, converged=converged, sweep=sweep, where=pairs, limit=limit)
    with user_errors():
        rows = list_runs(parse_db(db), chosen)
    if format_ is Format.json:
        print_json(rows)
    elif format_ is Format.csv:
        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow(COLUMNS)
        writer.writerows([[_cell(row[c]) for c in COLUMNS] for row in rows])
    else:
        from truss_des.cli.query import plain_table

        sys.stdout.write(plain_table(list(COLUMNS), [tuple(_shown(row[c]) for c in COLUMNS) for row in rows]))
        sys.stdout.write(f"({len(rows)} run{'s' if len(rows) != 1 else ''})\n")


runs.__doc__ += "\n\n" + EPILOG


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def _shown(value: Any) -> Any:
    """A table cell: yes/no for booleans, wall times and steps rounded, blank for nothing."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return round(value, 2)
    return value
