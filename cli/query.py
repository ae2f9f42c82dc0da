"""``truss-des query``: one read-only SQL statement over an experiment database, printed as a table,
CSV or JSON. The library function (:func:`truss_des.db.query.run_query`) does the refusing and the
time limit; this module only parses options and prints."""

from __future__ import annotations

import ast
import csv
import json
import sys
from enum import Enum
from typing import Annotated, Any, Optional

import click
import typer
from typer.core import TyperCommand

from truss_des.cli.common import DEFAULT_DB, err_console, parse_db, user_errors


class Format(str, Enum):
    table = "table"
    csv = "csv"
    json = "json"


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def _json_value(value: Any) -> Any:
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value).hex()
    return str(value)


_SEPARATOR = "\x1f"  # ASCII unit separator: cannot be typed in a shell argument by accident


class QueryCommand(TyperCommand):
    """Typer cannot declare a repeatable two-value option (``-p NAME VALUE``); click can, so the
    built command's ``--param`` is given ``nargs=2`` here."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for parameter in self.params:
            if parameter.name == "param":
                parameter.nargs = 2
                parameter.type = click.Tuple([str, str])

    def invoke(self, ctx: click.Context) -> Any:
        # typer's list[str] conversion turns each (name, value) tuple into its repr; undo that here
        items = ctx.params.get("param") or ()
        pairs = [ast.literal_eval(item) if isinstance(item, str) else item for item in items]
        ctx.params["param"] = [f"{name}{_SEPARATOR}{value}" for name, value in pairs] or None
        return super().invoke(ctx)


def query(
    sql: Annotated[str, typer.Argument(help="One SELECT (or WITH/VALUES/EXPLAIN/PRAGMA read) statement; "
                                            "named parameters as :name.")],
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL of the database.")] = DEFAULT_DB,
    param: Annotated[Optional[list[str]], typer.Option(
        "--param", "-p", metavar="NAME VALUE",
        help="A named parameter: -p NAME VALUE (repeatable); numbers are passed as numbers.")] = None,
    format_: Annotated[Format, typer.Option("--format", "-f", help="Output format.")] = Format.table,
    timeout: Annotated[float, typer.Option(help="Stop the query after this many seconds.")] = 30.0,
    max_rows: Annotated[int, typer.Option(help="Print at most this many rows.")] = 100_000,
) -> None:
    """Run one read-only SQL query (docs/schema.md has examples); writes, ATTACH and settings are refused."""
    from truss_des.db.query import run_query

    with user_errors():
        params = dict(_pair(item) for item in param or [])
        result = run_query(parse_db(db), sql, params, timeout=timeout, max_rows=max_rows)
    _print(result, format_)
    if result.truncated:
        err_console.print(f"note: output cut at {max_rows} rows (--max-rows)", style="yellow", highlight=False)


def _pair(item: str) -> tuple[str, Any]:
    from truss_des.db.query import parse_value

    name, _, text = item.partition(_SEPARATOR)
    return name.lstrip(":"), parse_value(text)


def _print(result: Any, format_: Format) -> None:
    if format_ is Format.csv:
        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow(result.columns)
        writer.writerows([[_cell(v) for v in row] for row in result.rows])
    elif format_ is Format.json:
        rows = [{c: _json_value(v) for c, v in zip(result.columns, row)} for row in result.rows]
        sys.stdout.write(json.dumps(rows, indent=1) + "\n")
    else:
        sys.stdout.write(plain_table(result.columns, result.rows))
        count = len(result.rows)
        sys.stdout.write(f"({count} row{'s' if count != 1 else ''})\n")


def plain_table(columns: list[str], rows: list[tuple]) -> str:
    """Aligned text columns, never truncated (a terminal-width table would cut wide results)."""
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [max([len(name)] + [len(row[i]) for row in cells]) for i, name in enumerate(columns)]
    numeric = [all(isinstance(row[i], (int, float)) or row[i] is None for row in rows) and rows
               for i in range(len(columns))]

    def line(values: list[str]) -> str:
        return "  ".join(v.rjust(w) if num else v.ljust(w) for v, w, num in zip(values, widths, numeric)).rstrip()

    out = [line(list(columns)), "  ".join("-" * w for w in widths)] + [line(row) for row in cells]
    return "\n".join(out) + "\n"

