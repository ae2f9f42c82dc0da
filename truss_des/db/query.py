"""Read-only SQL over an experiment database, for ``truss-des query`` and notebooks.

Users paste queries from ``docs/schema.md`` or write their own, so the connection must make it
impossible to change the database, whatever the text says. Defence in depth:

1. a lexical check: one statement only, starting with SELECT, WITH, VALUES, EXPLAIN or PRAGMA;
2. the database itself refuses writes — SQLite opens the file with ``mode=ro`` and an authorizer
   that denies everything except reading (no ATTACH, no PRAGMA that sets a value, no writes to
   temp tables); PostgreSQL runs the statement in a ``READ ONLY`` transaction that is rolled back;
3. a time limit stops a runaway query (SQLite: a progress handler; PostgreSQL:
   ``statement_timeout``), so an endless recursive CTE ends with a clear error.
"""

from __future__ import annotations

import re
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from sqlalchemy import URL, text

from truss_des.db.engine import DATABASE_ERRORS, check_sqlite_path, is_sqlite, make_engine, resolve_url, shown, translate
from truss_des.errors import StoreError

ALLOWED_FIRST_WORDS = ("select", "with", "values", "explain", "pragma")
DEFAULT_TIMEOUT = 30.0
DEFAULT_MAX_ROWS = 100_000
# the longest string or blob a query may build: randomblob(10**9) would allocate a gigabyte in one
# uninterruptible call, out of reach of the time limit; stored values are far below this
MAX_VALUE_BYTES = 64 * 1024 * 1024
# PRAGMAs that only report, even when given an argument (a table or index name)
READ_PRAGMAS = {"table_info", "table_xinfo", "index_list", "index_info", "index_xinfo", "foreign_key_list",
                "table_list", "function_list", "pragma_list", "collation_list", "compile_options",
                "database_list", "foreign_key_check", "integrity_check", "quick_check"}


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
    if first not in ALLOWED_FIRST_WORDS:
        raise QueryError(f"refused: {first.upper()} statements are not allowed; the query connection is read-only "
                         "(allowed: SELECT, WITH, VALUES, EXPLAIN, PRAGMA reads)")
    return first


def run_query(target: str | Path | URL, sql: str, params: dict[str, Any] | None = None, *,
              timeout: float = DEFAULT_TIMEOUT, max_rows: int = DEFAULT_MAX_ROWS) -> QueryResult:
    """Run one read-only statement with named parameters (``:name``) under a time limit."""
    first = check_statement(sql)
    if timeout <= 0:
        raise QueryError("--timeout must be a positive number of seconds")
    url = resolve_url(target)
    params = dict(params or {})
    if is_sqlite(url):
        return _sqlite_query(url, sql, params, timeout, max_rows)
    return _server_query(url, sql, params, timeout, max_rows, stream=first != "explain")


# -- SQLite ----------------------------------------------------------------------------------------

def _authorizer(action: int, arg1: str | None, arg2: str | None, _db: str | None, _trigger: str | None) -> int:
    if action in (sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_FUNCTION, sqlite3.SQLITE_RECURSIVE):
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_PRAGMA and arg1 is not None:
        name = arg1.lower()
        if name in READ_PRAGMAS or arg2 is None:
            return sqlite3.SQLITE_OK
    return sqlite3.SQLITE_DENY


def readonly_sqlite(url: URL, timeout: float | None = None) -> tuple[sqlite3.Connection, list[float]]:
    """A ``mode=ro`` connection with the read-only authorizer; returns it and its deadline cell."""
    check_sqlite_path(url, must_exist=True)
    database = url.database or ""
    if database.startswith("file:"):
        raise QueryError("give the SQLite database as a plain path or sqlite:///path URL")
    uri = f"file:{quote(str(Path(database).resolve()))}?mode=ro"
    deadline = [float("inf")]
    try:
        connection = sqlite3.connect(uri, uri=True, isolation_level=None, check_same_thread=False)
        connection.execute("PRAGMA query_only = ON")
        connection.set_authorizer(_authorizer)
        if hasattr(connection, "setlimit"):  # Python >= 3.11
            connection.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, MAX_VALUE_BYTES)
    except sqlite3.Error as exc:
        raise translate(exc, url, "opening") from None

    def over_time() -> int:
        return 1 if time.monotonic() > deadline[0] else 0

    connection.set_progress_handler(over_time, 1000)
    if timeout is not None:
        deadline[0] = time.monotonic() + timeout
    return connection, deadline


def _sqlite_query(url: URL, sql: str, params: dict[str, Any], timeout: float, max_rows: int) -> QueryResult:
    connection, deadline = readonly_sqlite(url)
    try:
        deadline[0] = time.monotonic() + timeout
        cursor = connection.execute(sql, params)
        columns = [column[0] for column in cursor.description or ()]
        rows = cursor.fetchmany(max_rows + 1)
        return QueryResult(columns, rows[:max_rows], len(rows) > max_rows)
    except sqlite3.Error as exc:
        raise _sqlite_failure(exc, url, timeout) from None
    except (sqlite3.Warning, ValueError) as exc:  # e.g. "You can only execute one statement at a time."
        raise QueryError(f"refused: {exc}") from None
    finally:
        connection.close()


def _sqlite_failure(exc: sqlite3.Error, url: URL, timeout: float) -> StoreError:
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
    return translate(exc, url, "querying")


# -- PostgreSQL and other servers ------------------------------------------------------------------

def _server_query(url: URL, sql: str, params: dict[str, Any], timeout: float, max_rows: int, *,
                  stream: bool = True) -> QueryResult:
    engine = make_engine(url)
    try:
        with engine.connect() as connection:
            try:
                if connection.dialect.name == "postgresql":
                    connection.exec_driver_sql("SET TRANSACTION READ ONLY")
                    connection.exec_driver_sql(f"SET LOCAL statement_timeout = {max(1, int(timeout * 1000))}")
                else:  # pragma: no cover - only PostgreSQL is supported and tested as a server
                    raise QueryError(f"read-only queries are supported on SQLite and PostgreSQL, not {url.get_backend_name()}")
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
        raise _server_failure(exc, url, timeout) from None
    finally:
        engine.dispose()


def _server_failure(exc: BaseException, url: URL, timeout: float) -> StoreError:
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
    return translate(exc, url, "querying")


def parse_value(text_value: str) -> Any:
    """A ``-p name value`` value: an integer or a number when it reads as one, else the text itself."""
    for kind in (int, float):
        try:
            return kind(text_value)
        except ValueError:
            continue
    return text_value


__all__ = ["QueryError", "QueryResult", "check_statement", "parse_value", "run_query", "shown"]
