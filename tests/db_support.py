"""Helpers for the database tests: small runs, a private PostgreSQL schema per test, table dumps.

Imported by ``tests/test_db_*.py`` (pytest puts ``tests/`` on the path). PostgreSQL tests use a
schema of their own (dropped afterwards) so parallel or repeated runs never see each other's
tables; when the server is unreachable they skip locally but FAIL under CI (``CI`` set), so a CI
job can never pass without having tested PostgreSQL.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from typing import Any

import pytest
from sqlalchemy import URL, create_engine, select, text

from truss_des.config import Config, build_config
from truss_des.db.models import TABLES, VIEWS

PG_BASE = URL.create("postgresql+psycopg", username="postgres", host="127.0.0.1", port=5432, database="test")
SMALL = {"hosv": 5, "convergence": {"max_iterations": 20}}


def small_config(**changes: Any) -> Config:
    """A run of at most 20 iterations: a few thousand fired rules, well under a second."""
    data = {**SMALL, **changes}
    return build_config(data)


def pg_schema_url() -> Iterator[URL]:
    """A URL whose search_path is a fresh schema; the schema is dropped afterwards."""
    schema = f"t_{uuid.uuid4().hex[:12]}"
    admin = create_engine(PG_BASE, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as connection:
            connection.execute(text(f"CREATE SCHEMA {schema}"))
    except Exception as exc:  # noqa: BLE001 - any failure to reach the server decides skip vs fail
        admin.dispose()
        message = f"PostgreSQL at {PG_BASE.render_as_string()} is unreachable: {exc}"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    try:
        yield PG_BASE.update_query_dict({"options": f"-csearch_path={schema}"})
    finally:
        with admin.connect() as connection:
            connection.execute(text(f"DROP SCHEMA IF EXISTS {schema} CASCADE"))
        admin.dispose()


def migrate_to(url: URL | str, revision: str, down: bool = False) -> None:
    """Upgrade (or, ``down``, downgrade) the database at ``url`` to schema ``revision`` with alembic: the
    migration tests' way to stand a database at an old revision or to go back and forth."""
    from alembic import command

    from truss_des.db import migrate

    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            config = migrate.alembic_config(connection)
            (command.downgrade if down else command.upgrade)(config, revision)
            if connection.in_transaction():
                connection.commit()
    finally:
        engine.dispose()


def backend_url(backend: str, tmp_path, request) -> str | URL:
    """A fresh database of ``backend`` ("sqlite": a file under ``tmp_path``; "postgresql": a private schema,
    dropped when the test ends): for tests parametrised over both, such as the migration round trips."""
    if backend == "sqlite":
        return f"sqlite:///{tmp_path / 'm.db'}"
    schemas = pg_schema_url()
    url = next(schemas)
    request.addfinalizer(lambda: next(schemas, None))
    return url


@pytest.fixture
def pg_url() -> Iterator[URL]:
    yield from pg_schema_url()


VOLATILE = {"runs": {"id", "started_at", "finished_at", "wall_time", "git_commit", "package_version"},
            "sweeps": {"id", "created_at"}}


def dump(url: URL | str) -> dict[str, list[tuple]]:
    """Every table's rows in primary-key order, and the view ``fired_rules``'s in its key order, without
    columns that differ between two stores of the same run (ids, clock times)."""
    engine = create_engine(url)
    out: dict[str, list[tuple]] = {}
    try:
        with engine.connect() as connection:
            for table in (*TABLES, *VIEWS):
                columns = [c for c in table.c if c.name not in VOLATILE.get(table.name, set())]
                order = list(table.primary_key.columns)
                rows = connection.execute(select(*columns).order_by(*order)).all()
                out[table.name] = [tuple(row) for row in rows]
    finally:
        engine.dispose()
    return out
