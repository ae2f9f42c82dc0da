"""The database handle (``truss_des.db.database.Database``): ``--db`` resolved once, opened in one place.

What the value holds (an absolute SQLite path, display forms without password), that it crosses process
boundaries (pickle), that ``truss-des sweep`` resolves ``--db`` exactly once however far it is handed
down, and that no module outside ``truss_des/db`` makes an engine or a connection.
"""

from __future__ import annotations

import pickle
import re
import sqlite3
from pathlib import Path

import pytest
from sqlalchemy.engine import make_url
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.db import database as databases
from truss_des.db.database import Database
from truss_des.db.store import open_store
from truss_des.errors import StoreError

ROOT = Path(__file__).resolve().parent.parent


def test_a_bare_path_is_a_sqlite_file_made_absolute_and_shown_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for text in ("runs/a.db", "sqlite:///runs/a.db"):
        db = Database.of(text)
        assert db.is_sqlite and not db.in_memory
        assert db.sqlite_path == tmp_path / "runs" / "a.db"
        assert db.shown == "sqlite:///runs/a.db" and db.shown_path == Path("runs/a.db")
        assert str(db) == text
    assert Database.of(Path("a.db")).sqlite_path == tmp_path / "a.db"


def test_in_memory_and_uri_forms_have_no_file():
    for text in ("sqlite://", ":memory:", "sqlite:///:memory:"):
        db = Database.of(text)
        assert db.is_sqlite and db.in_memory and db.sqlite_path is None


def test_a_server_url_keeps_its_password_for_connecting_and_never_shows_it():
    db = Database.of("postgresql://user:s3cret-pw@127.0.0.1:5432/runs")
    assert db.url.drivername == "postgresql+psycopg" and db.url.password == "s3cret-pw"
    assert not db.is_sqlite and db.sqlite_path is None and not db.in_memory
    for text in (db.shown, db.label, str(db), repr(db)):
        assert "s3cret-pw" not in text, text
    assert db.shown == "postgresql+psycopg://user:***@127.0.0.1:5432/runs"
    assert db.label == "postgresql://user:***@127.0.0.1:5432/runs"
    assert Database.of(make_url("postgresql://user:pw@host/db")).url.drivername == "postgresql+psycopg"


def test_a_database_pickles_and_is_returned_as_it_is():
    db = Database.of("postgresql://user:pw@host:5432/db?options=-csearch_path%3Dt_1")
    again = pickle.loads(pickle.dumps(db))
    assert again == db and again.url.password == "pw"
    assert Database.of(db) is db


@pytest.mark.parametrize("text, message", [
    ("", "empty --db"),
    ("   ", "empty --db"),
    ("://nothing", "not a database URL or file path"),
])
def test_what_cannot_name_a_database_is_refused_before_anything_is_opened(text, message):
    with pytest.raises(StoreError, match=message):
        Database.of(text)


def test_a_read_only_connection_cannot_write_and_a_missing_file_is_an_error(tmp_path):
    path = tmp_path / "ro.db"
    with pytest.raises(StoreError, match="no database at"):
        with Database.of(path).connect(read_only=True, must_exist=True):
            pass
    assert not path.exists()
    open_store(path).close()
    with Database.of(path).connect(read_only=True, must_exist=True, check_schema=True) as connection:
        raw = connection.connection.driver_connection
        with pytest.raises(sqlite3.DatabaseError):
            raw.execute("DELETE FROM runs")
        with pytest.raises(sqlite3.DatabaseError):
            raw.execute(f"ATTACH DATABASE '{tmp_path / 'other.db'}' AS other")
    assert not (tmp_path / "other.db").exists()


def test_errors_inside_the_block_are_translated_once(tmp_path):
    open_store(tmp_path / "t.db").close()
    with pytest.raises(StoreError, match=r"database error while checking sqlite:///.*t\.db: no such table"):
        with Database.of(tmp_path / "t.db").connect(doing="checking") as connection:
            connection.exec_driver_sql("SELECT * FROM no_such_table")


def test_truss_des_sweep_resolves_db_once_however_far_it_is_handed_down(tmp_path, monkeypatch):
    """--db is parsed at the command line; the store, the sweep, its delivery and the results it prints
    all get that value. Every other Database.of call receives a Database and returns it unchanged."""
    monkeypatch.chdir(tmp_path)
    resolved: list[object] = []
    of = Database.of.__func__

    def counting(cls, target):
        if not isinstance(target, Database):
            resolved.append(target)
        return of(cls, target)

    monkeypatch.setattr(databases.Database, "of", classmethod(counting))
    result = CliRunner().invoke(app, ["sweep", "--methods", "e", "--hosv", "3", "--set",
                                      "convergence.max_iterations=3", "--executor", "local", "--db", "s.db",
                                      "--quiet"])
    assert result.exit_code == 0, result.output
    assert resolved == ["s.db"]


OPENERS = re.compile(r"create_engine|\.connect\(")


def test_no_module_outside_the_database_package_creates_an_engine_or_a_connection():
    found = []
    for folder in ("truss_des", "cli"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.is_relative_to(ROOT / "truss_des" / "db"):
                continue
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if OPENERS.search(line):
                    found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not found, "\n".join(found)
