"""Read-only SQL over an experiment database, for ``truss-des query`` and notebooks.

Users paste queries from ``docs/schema.md`` or write their own, so the connection must make it
impossible to change the database, whatever the text says. Defence in depth:

1. a lexical check: one statement only, starting with SELECT, WITH, VALUES, EXPLAIN or PRAGMA;
2. the database itself refuses writes — the connection is :meth:`Database.connect(read_only=True)
   <truss_des.db.database.Database.connect>`: SQLite opens the file with ``mode=ro`` and an authorizer
   that denies everything except reading (no ATTACH, no PRAGMA that sets a value, no writes to
   temp tables); PostgreSQL runs the statement in a ``READ ONLY`` transaction that is rolled back;
3. a time limit stops a runaway query (SQLite: a progress handler; PostgreSQL:
   ``statement_timeout``), so an endless recursive CTE ends with a clear error.
"""

from __future__ import annotations

import difflib
import re
import sqlite3
import time
from dataclasses import dataclass
from typing import Any

from sqlalchemy import text

from truss_des.db.database import Database, Target
from truss_des.db.engine import DATABASE_ERRORS, MAX_VALUE_BYTES, translate
from truss_des.errors import StoreError

ALLOWED_FIRST_WORDS = ("select", "with", "values", "explain", "pragma")
# the first words of the statements SQLite and PostgreSQL know: one of these that is not allowed is a
# refusal (the connection is read-only); any other first word is a syntax error, said as one
SQL_STATEMENT_WORDS = frozenset("""
    alter analyze attach begin call checkpoint close cluster comment commit copy create deallocate declare delete
    detach discard do drop end execute fetch grant import insert listen load lock merge move notify prepare
    reassign refresh reindex release replace reset revoke rollback savepoint security set show start table
    truncate unlisten update vacuum
""".split())
DEFAULT_TIMEOUT = 30.0
DEFAULT_MAX_ROWS = 100_000


class QueryError(StoreError):
    """A query that was refused, failed, or ran past its time limit (exit code 3)."""


@dataclass(frozen=True)
class QueryResult:
    """Column names and rows of a query; ``truncated`` when more than ``max_rows`` rows matched."""

    columns: list[str]
    rows: list[tuple]
    truncated: bool = False


_TOKEN = re.compile(r"""
    (?P<space>\s+)
  | (?P<line>--[^\n]*)
  | (?P<block>/\*.*?(\*/|\Z))
  | (?P<string>'(?:[^']|'')*'?)
  | (?P<ident>"(?:[^"]|"")*"?|`[^`]*`?|\[[^\]]*\]?)
  | (?P<dollar>\$(?P<tag>[A-Za-z_]*)\$.*?(\$(?P=tag)\$|\Z))
  | (?P<semi>;)
  | (?P<word>[A-Za-z_][A-Za-z_0-9]*)
  | (?P<other>.)
""", re.S | re.X)


def check_statement(sql: str) -> str:
    """Refuse anything but one reading statement; return its first keyword (lower case)."""
    first: str | None = None
    ended = False
    for match in _TOKEN.finditer(sql):
        kind = match.lastgroup
        if kind in ("space", "line", "block"):
            continue
        if kind == "semi":
            ended = True
            continue
        if ended:
            raise QueryError("only one SQL statement is allowed per query (found more after ';')")
        if first is None:
            if kind != "word":
                raise QueryError("a query must start with SELECT, WITH, VALUES, EXPLAIN or PRAGMA")
            first = match.group().lower()
    if first is None:
        raise QueryError("empty query: give one SELECT statement")
    if first not in ALLOWED_FIRST_WORDS and first not in SQL_STATEMENT_WORDS:
        near = difflib.get_close_matches(first, ALLOWED_FIRST_WORDS, n=1)
        hint = f"; did you mean {near[0].upper()}?" if near else ""
        raise QueryError(f"syntax error: {first.upper()!s} is not an SQL statement{hint} (a query starts with "
                         "SELECT, WITH, VALUES, EXPLAIN or PRAGMA)")
    if first not in ALLOWED_FIRST_WORDS:
        raise QueryError(f"refused: {first.upper()} statements are not allowed; the query connection is read-only "
                         "(allowed: SELECT, WITH, VALUES, EXPLAIN, PRAGMA reads)")
    return first


def run_query(target: Target, sql: str, params: dict[str, Any] | None = None, *,
              timeout: float = DEFAULT_TIMEOUT, max_rows: int = DEFAULT_MAX_ROWS) -> QueryResult:
    """Run one read-only statement with named parameters (``:name``) under a time limit."""
    first = check_statement(sql)
    if timeout <= 0:
        raise QueryError("--timeout must be a positive number of seconds")
    database = Database.of(target)
    params = dict(params or {})
    if database.is_sqlite:
        return _sqlite_query(database, sql, params, timeout, max_rows)
    return _server_query(database, sql, params, timeout, max_rows, stream=first != "explain")


# -- SQLite ----------------------------------------------------------------------------------------

def _sqlite_query(database: Database, sql: str, params: dict[str, Any], timeout: float,
                  max_rows: int) -> QueryResult:
    with database.connect(read_only=True, must_exist=True, doing="opening") as connection:
        raw = connection.connection.driver_connection  # the sqlite3 connection: its own errors, a progress handler
        deadline = time.monotonic() + timeout
        raw.set_progress_handler(lambda: 1 if time.monotonic() > deadline else 0, 1000)
        try:
            cursor = raw.execute(sql, params)
            columns = [column[0] for column in cursor.description or ()]
            rows = cursor.fetchmany(max_rows + 1)
            return QueryResult(columns, rows[:max_rows], len(rows) > max_rows)
        except sqlite3.Error as exc:
            raise _sqlite_failure(exc, database, timeout) from None
        except (sqlite3.Warning, ValueError) as exc:  # e.g. "You can only execute one statement at a time."
            raise QueryError(f"refused: {exc}") from None


def _sqlite_failure(exc: sqlite3.Error, database: Database, timeout: float) -> StoreError:
    message = str(exc)
    if "interrupted" in message.lower():
        return QueryError(f"query stopped after its time limit of {timeout:g} s (raise it with --timeout)")
    if "too big" in message.lower():
        return QueryError(f"query failed: {message} (a query's values are limited to {MAX_VALUE_BYTES // 2**20} MiB)")
    if "not authorized" in message.lower() or "readonly" in message.lower():
        return QueryError(f"refused: the query connection is read-only ({message})")
    if "no such" in message.lower() or "syntax error" in message.lower() or "binding" in message.lower() \
            or "incomplete input" in message.lower():
        return QueryError(f"query failed: {message}")
    return translate(exc, database, "querying")


# -- PostgreSQL and other servers ------------------------------------------------------------------

def _server_query(database: Database, sql: str, params: dict[str, Any], timeout: float, max_rows: int, *,
                  stream: bool = True) -> QueryResult:
    with database.connect(read_only=True, doing="querying") as connection:
        try:
            try:
                if connection.dialect.name == "postgresql":
                    connection.exec_driver_sql("SET TRANSACTION READ ONLY")
                    connection.exec_driver_sql(f"SET LOCAL statement_timeout = {max(1, int(timeout * 1000))}")
                else:  # pragma: no cover - only PostgreSQL is supported and tested as a server
                    raise QueryError("read-only queries are supported on SQLite and PostgreSQL, "
                                     f"not {database.url.get_backend_name()}")
                # a server-side cursor: only the rows printed are fetched, not the whole result
                # (PostgreSQL cannot DECLARE a cursor for EXPLAIN, whose output is small anyway)
                result = connection.execution_options(stream_results=stream).execute(text(sql), params)
                columns = list(result.keys()) if result.returns_rows else []
                rows = [tuple(row) for row in result.fetchmany(max_rows + 1)] if result.returns_rows else []
                return QueryResult(columns, rows[:max_rows], len(rows) > max_rows)
            finally:
                connection.rollback()
        except QueryError:
            raise
        except DATABASE_ERRORS as exc:
            raise _server_failure(exc, database, timeout) from None


def _server_failure(exc: BaseException, database: Database, timeout: float) -> StoreError:
    message = str(getattr(exc, "orig", exc)).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    lowered = message.lower()
    if "statement timeout" in lowered or "canceling statement" in lowered:
        return QueryError(f"query stopped after its time limit of {timeout:g} s (raise it with --timeout)")
    if "read-only transaction" in lowered or "read only" in lowered or "data-modifying" in lowered:
        return QueryError(f"refused: the query connection is read-only ({message})")
    if "multiple commands" in lowered:
        return QueryError("only one SQL statement is allowed per query")
    if "syntax error" in lowered or "does not exist" in lowered or "a value is required" in lowered:
        return QueryError(f"query failed: {message}")
    return translate(exc, database, "querying")


def parse_value(text_value: str) -> Any:
    """A ``-p name value`` value: an integer or a number when it reads as one, else the text itself."""
    for kind in (int, float):
        try:
            return kind(text_value)
        except ValueError:
            continue
    return text_value


__all__ = ["QueryError", "QueryResult", "check_statement", "parse_value", "run_query"]
