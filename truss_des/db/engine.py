"""Turning what the user typed after ``--db`` into a working engine, or into a clear error.

Users give either a file path (``results.db``) or any SQLAlchemy URL. Every way that can fail — a
missing directory, a directory, a file that is not a database, a corrupt or read-only file, a
PostgreSQL server that is down or rejects the password, a driver that is not installed — becomes a
:class:`~truss_des.errors.StoreError` whose message says what to do, never a traceback, and never
shows a password.

SQLite is configured for one writer and many readers: WAL journal, ``synchronous=NORMAL`` (safe in
WAL: a crash loses at most the last commits, never consistency), a busy timeout so parallel sweep
workers queue instead of failing, foreign keys on, and ``BEGIN IMMEDIATE`` for every transaction so
a writer takes the write lock up front instead of failing half-way on a lock upgrade.
"""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

from sqlalchemy import URL, Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError, SQLAlchemyError
from sqlalchemy.pool import NullPool, StaticPool

from truss_des.errors import StoreError

BUSY_TIMEOUT_MS = 30_000
POSTGRES_EXTRA = "pip install 'truss-des[postgres]'"


def resolve_url(target: str | Path | URL) -> URL:
    """A bare path becomes a SQLite URL; anything with ``://`` is parsed as an SQLAlchemy URL."""
    if isinstance(target, URL):
        url = target
    elif isinstance(target, Path) or "://" not in str(target):
        text = str(target)
        if not text.strip():
            raise StoreError("empty --db: give a SQLite file path (e.g. results.db) or an SQLAlchemy URL")
        return URL.create("sqlite", database=text)
    else:
        try:
            url = make_url(str(target))
        except ArgumentError:
            raise StoreError(f"not a database URL or file path: {redact(str(target))}") from None
    if url.drivername == "postgresql":  # psycopg 3 is the driver we ship and test
        url = url.set(drivername="postgresql+psycopg")
    return url


def redact(text: str) -> str:
    """Hide any password in a URL-looking string (``user:secret@host`` -> ``user:***@host``)."""
    return re.sub(r"(://[^:/@\s]*:)[^@\s]*@", r"\1***@", text)


def shown(url: URL) -> str:
    """The URL as it may appear in messages: password hidden."""
    return url.render_as_string(hide_password=True)


def is_sqlite(url: URL) -> bool:
    return url.get_backend_name() == "sqlite"


def sqlite_file(url: URL) -> Path | None:
    """The database file of a SQLite URL, or None for in-memory or URI forms we do not inspect."""
    database = url.database or ""
    if not database or database == ":memory:" or database.startswith("file:"):
        return None
    return Path(database)


def check_sqlite_path(url: URL, *, must_exist: bool = False) -> None:
    """Refuse paths SQLite would fail on with an obscure message, before connecting."""
    path = sqlite_file(url)
    if path is None:
        return
    if path.is_dir():
        raise StoreError(f"--db {path} is a directory; give a database file inside it, e.g. {path / 'results.db'}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise StoreError(f"cannot create database {path}: directory {parent} does not exist")
    if must_exist and not path.exists():
        raise StoreError(f"no database at {path}: run `truss-des run --db {path}` to create one")
    if path.exists() and path.stat().st_size and not _looks_like_sqlite(path):
        raise StoreError(f"{path} is not a SQLite database (wrong file header); give another --db file")


def _looks_like_sqlite(path: Path) -> bool:
    try:
        with path.open("rb") as handle:
            return handle.read(16) == b"SQLite format 3\x00"
    except OSError as exc:
        raise StoreError(f"cannot read {path}: {exc.strerror}") from None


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


def _sqlite_on_begin(connection) -> None:
    """Writers take the lock up front; a read-only transaction (``info['deferred']``) does not."""
    connection.exec_driver_sql("BEGIN" if connection.info.get("deferred") else "BEGIN IMMEDIATE")


def make_engine(url: URL) -> Engine:
    """An engine for ``url``: SQLite with our pragmas and BEGIN IMMEDIATE, others as configured."""
    try:
        if is_sqlite(url):
            engine = create_engine(url, poolclass=_sqlite_pool(url))
            event.listen(engine, "connect", _sqlite_on_connect)
            event.listen(engine, "begin", _sqlite_on_begin)
            return engine
        return create_engine(url, pool_pre_ping=True)
    except (ImportError, NoSuchModuleError) as exc:
        raise StoreError(missing_driver(url, exc)) from None
    except ArgumentError as exc:
        raise StoreError(f"cannot use database URL {shown(url)}: {exc}") from None


def _sqlite_pool(url: URL):
    """In-memory databases live in their one connection; files are opened and closed with the store."""
    return StaticPool if (url.database or ":memory:") == ":memory:" else NullPool


# DBAPI module -> the distribution that provides it, for the "not installed" message
DRIVER_PACKAGES = {"MySQLdb": "mysqlclient", "pymysql": "PyMySQL", "mysql": "mysql-connector-python",
                   "mariadb": "mariadb", "psycopg2": "psycopg2-binary", "pg8000": "pg8000", "asyncpg": "asyncpg",
                   "pyodbc": "pyodbc", "pymssql": "pymssql", "oracledb": "oracledb", "cx_Oracle": "cx_Oracle"}


def missing_driver(url: URL, exc: BaseException) -> str:
    if url.get_backend_name() == "postgresql" and url.get_driver_name() == "psycopg":
        return f"the PostgreSQL driver for {shown(url)} is not installed: {POSTGRES_EXTRA}"
    module = (getattr(exc, "name", None) or "").split(".")[0]
    if module:
        package = DRIVER_PACKAGES.get(module, module)
        return (f"the database driver for {shown(url)} is not installed (no Python module {module!r}): "
                f"pip install {package} (SQLite needs nothing; for PostgreSQL: {POSTGRES_EXTRA})")
    return f"the database driver for {shown(url)} is not installed ({exc})"


def translate(exc: BaseException, url: URL, doing: str) -> StoreError:
    """One readable StoreError for a database exception raised while ``doing`` something."""
    original = getattr(exc, "orig", None) or exc
    message = str(original).strip().splitlines()[0] if str(original).strip() else type(original).__name__
    if url.password:
        message = message.replace(str(url.password), "***")
    message = redact(message)
    lowered = message.lower()
    where = shown(url)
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
        return StoreError(missing_driver(url, original))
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

