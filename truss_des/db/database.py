"""The experiment database as one value: what ``--db`` names, resolved once and opened in one place.

Users give ``--db`` a SQLite file path (``results.db``) or any SQLAlchemy URL. The command line turns
that text into a :class:`Database` as soon as it has read it, and passes the value — never the text —
to the run store, sweeps (and through them to worker processes and Dask workers: it is a small frozen
value and pickles), audit, report, query and ``truss-des db``. Library functions that notebooks and
tests call with a path or URL accept either and turn it into a ``Database`` once, where they first
use it (:meth:`Database.of` gives a ``Database`` back unchanged).

:meth:`Database.connect` is the only place an engine is made and a connection opened, and every
driver or OS error it meets — while connecting or inside the ``with`` block — leaves it as the
project's :class:`~truss_des.errors.StoreError`, translated once (:func:`~truss_des.db.engine.translate`).
This is how Optuna's ``RDBStorage`` keeps a storage URL and builds its engine from it in one place, and
why the value and not an engine crosses process boundaries: an engine cannot be pickled, a URL can.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union
from urllib.parse import quote

from sqlalchemy import URL, Connection, delete
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError

from truss_des.db.engine import (
    DATABASE_ERRORS,
    enable_wal,
    make_engine,
    make_readonly_sqlite_engine,
    redact,
    translate,
)
from truss_des.errors import StoreError


@dataclass(frozen=True)
class Database:
    """A database named by ``--db``, resolved: use :meth:`of` to make one, :meth:`connect` to open it.

    ``url`` is what is connected to (a SQLite file's path made absolute, so the value means the same
    file in a worker whose working directory differs); it may hold a password and is never shown.
    Messages name the database as the user gave it: ``shown`` (the URL, password hidden), ``label``
    (the text typed after ``--db``, password hidden) and ``shown_path`` (a SQLite file's path as given).
    """

    url: URL = field(repr=False)
    shown: str
    label: str
    shown_path: Path | None = None

    @classmethod
    def of(cls, target: Target) -> Database:
        """``target`` as a Database: a bare path is a SQLite file, anything with ``://`` an SQLAlchemy URL
        (``postgresql://`` uses psycopg 3, the driver we ship and test; ``postgres://`` is read as
        ``postgresql://``). A Database is returned as it is."""
        if isinstance(target, Database):
            return target
        if isinstance(target, URL):
            url, label = target, target.render_as_string(hide_password=True)
        elif isinstance(target, os.PathLike) or "://" not in str(target):
            text = os.fspath(target) if isinstance(target, os.PathLike) else str(target)
            if not text.strip():
                raise StoreError("empty --db: give a SQLite file path (e.g. results.db) or an SQLAlchemy URL")
            url, label = URL.create("sqlite", database=text), text
        else:
            text = str(target)
            try:
                url = make_url(text)
            except ArgumentError:
                raise StoreError(f"not a database URL or file path: {redact(text)}") from None
            label = redact(text)
        backend, plus, driver = url.drivername.partition("+")
        if backend == "postgres":  # Heroku's and libpq's spelling, which SQLAlchemy 1.4+ no longer accepts
            url = url.set(drivername=f"postgresql{plus}{driver}")
        if url.drivername == "postgresql":
            url = url.set(drivername="postgresql+psycopg")
        shown = url.render_as_string(hide_password=True)
        path = _sqlite_file(url)
        if path is not None:
            url = url.set(database=str(path.absolute()))
        return cls(url, shown, label, path)

    def __str__(self) -> str:
        return self.label

    @property
    def is_sqlite(self) -> bool:
        return self.url.get_backend_name() == "sqlite"

    @property
    def sqlite_path(self) -> Path | None:
        """The absolute path of a SQLite file; None for a server, an in-memory database or a ``file:`` URI."""
        return Path(self.url.database) if self.shown_path is not None else None

    @property
    def in_memory(self) -> bool:
        """A SQLite database no other process can open (in memory, or a URI form we do not inspect)."""
        return self.is_sqlite and self.shown_path is None

    @contextlib.contextmanager
    def connect(self, *, read_only: bool = False, must_exist: bool = False, check_schema: bool = False,
                doing: str | None = None) -> Iterator[Connection]:
        """One connection for the ``with`` block; closed, and its engine disposed, when the block ends.

        ``read_only``: nothing can be written through it (a SQLite file is opened ``mode=ro`` with a
        read-only authorizer, a PostgreSQL session is ``READ ONLY``). ``must_exist``: a SQLite file
        that does not exist is an error, not a new empty database. ``check_schema``: for reading, the
        database must hold this version's schema (an empty one holds no runs yet); for writing, a new
        database is created at the current schema, an older or newer one refused, and the database is
        shown to be writable (a write that changes nothing) and switched to WAL — in that order, so a
        refused database is left exactly as it was.

        Every database or OS error, while connecting or inside the block, becomes a StoreError whose
        message names ``doing`` where no better explanation is found (default: "reading" or
        "connecting to"). Other exceptions pass unchanged.
        """
        doing = doing or ("reading" if read_only else "connecting to")
        self._check_file(must_exist=must_exist)
        if read_only and self.is_sqlite:
            if self.sqlite_path is None:
                raise StoreError("give the SQLite database as a plain path or sqlite:///path URL")
            engine = make_readonly_sqlite_engine(self.sqlite_path)
        else:
            engine = make_engine(self.url, self.shown)
        try:
            with engine.connect() as connection:
                if read_only and connection.dialect.name == "postgresql":
                    connection.execution_options(postgresql_readonly=True)
                if check_schema:
                    self._check_schema(connection, writing=not read_only)
                yield connection
        except StoreError:
            raise
        except DATABASE_ERRORS as exc:
            raise translate(exc, self, doing) from None
        finally:
            engine.dispose()

    # -- before and after connecting -------------------------------------------------------------

    def _check_file(self, *, must_exist: bool) -> None:
        """Refuse SQLite paths the driver would fail on with an obscure message, before connecting."""
        path, absolute = self.shown_path, self.sqlite_path
        if path is None or absolute is None:
            return
        if absolute.is_dir():
            raise StoreError(f"--db {path} is a directory; give a database file inside it, e.g. {path / 'results.db'}")
        parent = path.parent if str(path.parent) else Path(".")
        if not absolute.parent.exists():
            raise StoreError(f"cannot create database {path}: directory {parent} does not exist")
        if must_exist and not absolute.exists():
            raise StoreError(f"no database at {path}: run `truss-des run --db {path}` to create one")
        if absolute.exists() and absolute.stat().st_size and not _looks_like_sqlite(absolute, path):
            raise StoreError(f"{path} is not a SQLite database (wrong file header); give another --db file")

    def _check_schema(self, connection: Connection, *, writing: bool) -> None:
        from truss_des.db import migrate  # alembic is imported only when a schema is checked

        if not writing:
            found = migrate.state(connection)
            if found == "empty":
                raise StoreError(f"{self.shown} holds no truss-des runs yet")
            if found != "head":
                migrate.ensure_current(connection, self.shown)  # raises with the fix for old/new/foreign
            return
        connection.info["deferred"] = False
        migrate.ensure_current(connection, self.shown)
        if connection.in_transaction():
            connection.commit()
        from truss_des.db.models import Sweep

        with connection.begin():  # a write that changes nothing: a read-only database fails here, not mid-run
            connection.execute(delete(Sweep).where(Sweep.id == -1))
        enable_wal(connection)


Target = Union[Database, str, os.PathLike, URL]
"""What library functions accept for a database: a Database, or what :meth:`Database.of` resolves."""


def reading(target: Target) -> AbstractContextManager[Connection]:
    """A read-only connection to an existing database at this version's schema, for code that only
    reads (audit, report through the loaders, a sweep's results): ``Database.connect`` as they all use it."""
    return Database.of(target).connect(read_only=True, must_exist=True, check_schema=True, doing="reading")


def _sqlite_file(url: URL) -> Path | None:
    """The database file of a SQLite URL (as given), or None for servers, in-memory or URI forms."""
    if url.get_backend_name() != "sqlite":
        return None
    database = url.database or ""
    if not database or database == ":memory:" or database.startswith("file:"):
        return None
    return Path(database)


def _looks_like_sqlite(path: Path, shown_path: Path) -> bool:
    """Whether SQLite reads ``path`` as a database, asked through SQLite itself (a ``mode=ro`` connection).

    Never by opening the file ourselves: closing *any* descriptor of a file releases every POSIX lock this
    process holds on it, the locks of SQLite's own connections included, and SQLite can only guard against
    that for descriptors it opened. A header read with ``open()`` while this process had another connection
    to the file (a sweep's store during a merge, a run's store during a lookup) let another process's
    closing connection believe it was the last one, checkpoint and delete the WAL under ours: the sweep died
    with ``disk I/O error`` (a short read) and concurrent runs lost committed iterations."""
    if not os.access(path, os.R_OK):  # asks the kernel, opens nothing
        raise StoreError(f"cannot read {shown_path}: Permission denied")
    try:
        connection = sqlite3.connect(f"file:{quote(str(path.resolve()))}?mode=ro", uri=True)
    except sqlite3.Error:
        return True  # not ours to judge: the connection that follows reports what is wrong
    try:
        connection.execute("PRAGMA schema_version").fetchone()
        return True
    except sqlite3.DatabaseError as exc:
        if getattr(exc, "sqlite_errorname", "") == "SQLITE_NOTADB" or "not a database" in str(exc):
            return False
        return True
    finally:
        connection.close()


__all__ = ["Database", "Target", "reading"]
