"""Engines and error messages: the machinery behind :meth:`truss_des.db.database.Database.connect`.

Nothing outside :mod:`truss_des.db.database` makes an engine: this module only says *how* one is
configured, and how a database exception reads to a user. Every way opening or using a database can
fail — a file that is not a database, a corrupt or read-only file, a PostgreSQL server that is down
or rejects the password, a driver that is not installed, a full disk — becomes a
:class:`~truss_des.errors.StoreError` whose message says what to do, never a traceback, and never
shows a password.

SQLite is configured for one writer and many readers: WAL journal, ``synchronous=NORMAL`` (safe in
WAL: a crash loses at most the last commits, never consistency), a busy timeout so parallel sweep
workers queue instead of failing, foreign keys on, and ``BEGIN IMMEDIATE`` for every transaction so
a writer takes the write lock up front instead of failing half-way on a lock upgrade.

A SQLite file opened for reading only (audit, report, loaders, ``truss-des query``) is a ``mode=ro``
connection with ``query_only`` and an authorizer that denies everything but reading (no ATTACH, no
PRAGMA that sets a value, no writes to temp tables), whatever SQL is run on it.
"""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote

from sqlalchemy import URL, Engine, create_engine, event
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError, SQLAlchemyError
from sqlalchemy.pool import NullPool, StaticPool

from truss_des.errors import StoreError

if TYPE_CHECKING:  # pragma: no cover - typing only (database.py imports this module)
    from truss_des.db.database import Database

BUSY_TIMEOUT_MS = 30_000
POSTGRES_EXTRA = "pip install 'truss-des[postgres]'"
# the longest string or blob a read-only query may build: randomblob(10**9) would allocate a gigabyte
# in one uninterruptible call, out of reach of any time limit; stored values are far below this
MAX_VALUE_BYTES = 64 * 1024 * 1024
# PRAGMAs that only report, even when given an argument (a table or index name)
READ_PRAGMAS = {"table_info", "table_xinfo", "index_list", "index_info", "index_xinfo", "foreign_key_list",
                "table_list", "function_list", "pragma_list", "collation_list", "compile_options",
                "database_list", "foreign_key_check", "integrity_check", "quick_check"}


def redact(text: str) -> str:
    """Hide any password in a URL-looking string (``user:secret@host`` -> ``user:***@host``)."""
    return re.sub(r"(://[^:/@\s]*:)[^@\s]*@", r"\1***@", text)


def shown(url: URL) -> str:
    """The URL as it may appear in messages: password hidden."""
    return url.render_as_string(hide_password=True)


def _sqlite_on_connect(dbapi_connection, _record) -> None:
    dbapi_connection.isolation_level = None  # we issue BEGIN ourselves (see _sqlite_on_begin)
    cursor = dbapi_connection.cursor()
    cursor.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    cursor.execute("PRAGMA foreign_keys = ON")
    cursor.execute("PRAGMA synchronous = NORMAL")
    cursor.close()


def enable_wal(connection) -> None:
    """Switch a SQLite database to WAL (persistent, so done once, after the schema check accepted it:
    a database we refuse is never modified, not even its journal mode)."""
    if connection.dialect.name != "sqlite":
        return
    if connection.in_transaction():
        connection.commit()
    raw = connection.connection.driver_connection  # autocommit: the pragma cannot run in a transaction
    if str(raw.execute("PRAGMA journal_mode").fetchone()[0]).lower() != "wal":
        raw.execute("PRAGMA journal_mode = WAL")


def make_scratch(connection) -> None:
    """Store into a SQLite file that only this connection uses and that nobody needs after a crash of the
    machine — a sweep worker's run file, which the sweep process copies into the main database and deletes:
    no fsync (``synchronous = OFF``). The file keeps its WAL, so a worker killed in the middle of a
    transaction (``kill -9``, the out-of-memory killer, a sweep's abort) leaves the file at its last commit,
    whole iterations only, as the sweep's salvage of interrupted runs expects; only a crash of the
    operating system could corrupt it, and then the sweep's scratch folder is gone too. Measured on a
    default run's file: about 0.03 s less wall time of the ~0.34 s it takes to store it (the fsyncs of
    checkpointing the WAL), no less CPU.

    No per-row foreign-key checks either (``foreign_keys = OFF``): each is a b-tree seek in the parent
    table (measured: 123 M of a run's 1.68 G instructions of storing, ~1 % of its simulation). The sweep
    process checks the file's references once, by distinct keys, before it copies the run
    (:func:`truss_des.db.merge.broken_references`). A connection SQLAlchemy opens again (after an
    interruption invalidated this one) has the normal settings: slower, never less safe."""
    if connection.dialect.name != "sqlite":
        return
    if connection.in_transaction():
        connection.commit()
    raw = connection.connection.driver_connection
    raw.execute("PRAGMA synchronous = OFF")
    raw.execute("PRAGMA foreign_keys = OFF")


def _sqlite_on_begin(connection) -> None:
    """Writers take the lock up front; a read-only transaction (``info['deferred']``) does not."""
    connection.exec_driver_sql("BEGIN" if connection.info.get("deferred") else "BEGIN IMMEDIATE")


def make_engine(url: URL, where: str | None = None) -> Engine:
    """An engine for ``url``: SQLite with our pragmas and BEGIN IMMEDIATE, others as configured.

    ``where`` names the database in messages (default: ``url`` without its password)."""
    where = where or shown(url)
    try:
        if url.get_backend_name() == "sqlite":
            engine = create_engine(url, poolclass=_sqlite_pool(url))
            event.listen(engine, "connect", _sqlite_on_connect)
            event.listen(engine, "begin", _sqlite_on_begin)
            return engine
        return create_engine(url, pool_pre_ping=True)
    except (ImportError, NoSuchModuleError) as exc:
        raise StoreError(missing_driver(url, exc, where)) from None
    except ArgumentError as exc:
        raise StoreError(f"cannot use database URL {where}: {exc}") from None


def _sqlite_pool(url: URL):
    """In-memory databases live in their one connection; files are opened and closed with the store."""
    return StaticPool if (url.database or ":memory:") == ":memory:" else NullPool


def _authorizer(action: int, arg1: str | None, arg2: str | None, _db: str | None, _trigger: str | None) -> int:
    if action in (sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_FUNCTION, sqlite3.SQLITE_RECURSIVE):
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_PRAGMA and arg1 is not None:
        name = arg1.lower()
        if name in READ_PRAGMAS or arg2 is None:
            return sqlite3.SQLITE_OK
    return sqlite3.SQLITE_DENY


def readonly_sqlite(path: Path) -> sqlite3.Connection:
    """A ``mode=ro`` connection to the SQLite file ``path`` that refuses everything but reading."""
    uri = f"file:{quote(str(path.resolve()))}?mode=ro"
    connection = sqlite3.connect(uri, uri=True, isolation_level=None, check_same_thread=False)
    connection.execute("PRAGMA query_only = ON")
    connection.set_authorizer(_authorizer)
    if hasattr(connection, "setlimit"):  # Python >= 3.11
        connection.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, MAX_VALUE_BYTES)
    return connection


def make_readonly_sqlite_engine(path: Path) -> Engine:
    """An engine whose every connection is :func:`readonly_sqlite` on ``path``."""
    return create_engine("sqlite://", creator=lambda: readonly_sqlite(path), poolclass=NullPool)


# DBAPI module -> the distribution that provides it, for the "not installed" message
DRIVER_PACKAGES = {"MySQLdb": "mysqlclient", "pymysql": "PyMySQL", "mysql": "mysql-connector-python",
                   "mariadb": "mariadb", "psycopg2": "psycopg2-binary", "pg8000": "pg8000", "asyncpg": "asyncpg",
                   "pyodbc": "pyodbc", "pymssql": "pymssql", "oracledb": "oracledb", "cx_Oracle": "cx_Oracle"}


def missing_driver(url: URL, exc: BaseException, where: str) -> str:
    if url.get_backend_name() == "postgresql" and url.get_driver_name() == "psycopg":
        return f"the PostgreSQL driver for {where} is not installed: {POSTGRES_EXTRA}"
    module = (getattr(exc, "name", None) or "").split(".")[0]
    if module:
        package = DRIVER_PACKAGES.get(module, module)
        return (f"the database driver for {where} is not installed (no Python module {module!r}): "
                f"pip install {package} (SQLite needs nothing; for PostgreSQL: {POSTGRES_EXTRA})")
    return f"the database driver for {where} is not installed ({exc})"


def translate(exc: BaseException, database: Database, doing: str) -> StoreError:
    """One readable StoreError for a database exception raised while ``doing`` something to ``database``."""
    original = getattr(exc, "orig", None) or exc
    message = str(original).strip().splitlines()[0] if str(original).strip() else type(original).__name__
    password = database.url.password
    if password:
        message = message.replace(str(password), "***")
    message = redact(message)
    lowered = message.lower()
    where = database.shown
    if "file is not a database" in lowered:
        return StoreError(f"{where} is not a SQLite database ({message}); give another --db file")
    if "disk is full" in lowered or "no space left" in lowered:
        return StoreError(f"the disk holding {where} is full ({message}) while {doing} it; the transaction was "
                          "rolled back and the database is intact: free some space and run the command again")
    if "malformed" in lowered or "corrupt" in lowered:
        return StoreError(f"database {where} is corrupt ({message}); restore it from a copy or use another --db")
    if "readonly" in lowered or "read-only" in lowered or "read only" in lowered:
        return StoreError(f"database {where} is read-only ({message}); use a writable file or directory")
    if "unable to open database" in lowered:
        return StoreError(f"cannot open database {where} ({message}); check the path and its permissions")
    if "password authentication failed" in lowered:
        return StoreError(f"the server rejected the user or password for {where} ({message})")
    if isinstance(original, ImportError):
        return StoreError(missing_driver(database.url, original, where))
    if (isinstance(exc, DBAPIError) and exc.connection_invalidated) or ("connection" in lowered and "fail" in lowered):
        return StoreError(f"cannot connect to {where}: {message}")
    return StoreError(f"database error while {doing} {where}: {message}")


def _driver_errors() -> tuple[type[BaseException], ...]:
    """Raw DBAPI errors (the bulk writer talks to the driver's cursor directly)."""
    errors: list[type[BaseException]] = [sqlite3.Error]
    try:
        import psycopg
    except ImportError:
        pass
    else:
        errors.append(psycopg.Error)
    return tuple(errors)


DATABASE_ERRORS = (SQLAlchemyError, OSError, ImportError, *_driver_errors())
