"""The schema: migrations equal the models, old databases upgrade with their data, newer ones are
refused untouched, and opening an old one names the upgrade command."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import create_engine, inspect
from db_support import pg_url  # noqa: F401 - fixture

from truss_des.db import migrate
from truss_des.db.admin import describe_revision, upgrade_database
from truss_des.db.models import Base
from truss_des.db.store import open_store
from truss_des.errors import StoreError

REV1 = Path(__file__).parent / "data" / "schema_0001.db"
TABLES = ("sweeps", "runs", "iterations", "fired_compact", "fired_rules_wide", "strength_values", "delta_values",
          "deadlock_snapshots", "deadlock_texts", "deadlocks_wide", "deadlock_waits_wide", "rules")
VIEWS = {"run_summary", "learning_curve", "deadlock_kinds", "rule_usage", "fired_rules", "deadlocks", "deadlock_waits"}
COUNTED = ("sweeps", "runs", "iterations", "fired_rules", "deadlocks", "deadlock_waits", "rules")  # rows users see


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def counts(path: Path) -> dict[str, int]:
    with sqlite3.connect(path) as connection:
        return {t: connection.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in COUNTED}


def _diff(url) -> list:
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            return compare_metadata(context, Base.metadata)
    finally:
        engine.dispose()


def test_migrations_equal_models_on_sqlite(tmp_path):
    """A database built only by the migrations has exactly the models' schema (autogenerate finds nothing)."""
    db = tmp_path / "fresh.db"
    open_store(db).close()
    assert _diff(f"sqlite:///{db}") == []


def test_migrations_equal_models_on_postgresql(pg_url):  # noqa: F811 - fixture
    """The same holds on PostgreSQL."""
    open_store(pg_url).close()
    assert _diff(pg_url) == []


def test_new_database_is_created_at_head_with_views(tmp_path):
    """First use creates every table and view at the newest revision."""
    db = tmp_path / "new.db"
    open_store(db).close()
    engine = create_engine(f"sqlite:///{db}")
    with engine.connect() as connection:
        assert migrate.current(connection) == migrate.head()
        names = inspect(connection)
        assert set(TABLES) <= set(names.get_table_names())
        assert VIEWS <= set(names.get_view_names())
    engine.dispose()


def test_old_database_is_refused_with_the_upgrade_command_and_left_unchanged(tmp_path):
    """Opening a first-revision database says exactly which command upgrades it, and changes nothing."""
    db = tmp_path / "old.db"
    shutil.copy(REV1, db)
    before = sha(db)
    with pytest.raises(StoreError, match=r"truss-des db upgrade --db sqlite:///.*old\.db"):
        open_store(db)
    assert sha(db) == before


def test_upgrade_from_first_revision_keeps_the_data(tmp_path):
    """`db upgrade` brings the stored revision-0001 file to head with every row intact and the views working."""
    db = tmp_path / "old.db"
    shutil.copy(REV1, db)
    before = counts(db)
    assert before["fired_rules"] > 0 and before["deadlock_waits"] > 0
    assert upgrade_database(db) == ("0001", migrate.head())
    assert counts(db) == before
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT fired_rules FROM run_summary").fetchone()[0] == before["fired_rules"]
    with open_store(db) as store:
        assert store.completed_run_keys(["rev1-fixture"]) == {"rev1-fixture"}
    assert "current" in describe_revision(db)


def test_newer_database_is_refused_and_never_modified(tmp_path):
    """A schema revision this version does not know (written by a newer truss-des) is refused, byte for byte untouched."""
    db = tmp_path / "future.db"
    open_store(db).close()
    with sqlite3.connect(db) as connection:
        connection.execute("UPDATE alembic_version SET version_num = 'ffff_future'")
    before = sha(db)
    with pytest.raises(StoreError, match="newer truss-des"):
        open_store(db)
    with pytest.raises(StoreError, match="newer truss-des"):
        upgrade_database(db)
    assert sha(db) == before


def test_foreign_database_is_refused(tmp_path):
    """A SQLite file holding someone else's tables is not taken over."""
    db = tmp_path / "other.db"
    with sqlite3.connect(db) as connection:
        connection.execute("CREATE TABLE customers (id INTEGER)")
    before = sha(db)
    with pytest.raises(StoreError, match="not a truss-des database"):
        open_store(db)
    assert sha(db) == before
