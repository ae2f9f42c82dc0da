"""Schema administration behind ``truss-des db``: the only code that migrates an existing database.

Separate from :mod:`truss_des.db.store`, which refuses to migrate implicitly: upgrading is a
deliberate act of the user, on a database they name.
"""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import URL

from truss_des.db import migrate
from truss_des.db.engine import DATABASE_ERRORS, shown, translate
from truss_des.db.store import connect
from truss_des.errors import StoreError


def upgrade_database(target: str | Path | URL) -> tuple[str | None, str]:
    """Migrate ``target`` to head; return (revision before, revision after). Newer schemas are refused."""
    engine, connection, url = connect(target)
    try:
        return migrate.upgrade_database(connection, shown(url))
    except StoreError:
        raise
    except DATABASE_ERRORS as exc:
        raise translate(exc, url, "upgrading") from None
    finally:
        connection.close()
        engine.dispose()


def describe_revision(target: str | Path | URL) -> str:
    """One line: the database's revision and how it relates to this version's head."""
    engine, connection, url = connect(target, must_exist=True)
    try:
        found = migrate.state(connection)
        revision = migrate.current(connection)
        head = migrate.head()
    except DATABASE_ERRORS as exc:
        raise translate(exc, url, "reading") from None
    finally:
        connection.close()
        engine.dispose()
    verdict = {
        "head": "current",
        "old": f"older than this version's {head}: run truss-des db upgrade --db {shown(url)}",
        "new": f"newer than this version's {head}: upgrade truss-des",
        "empty": "empty (no truss-des schema yet)",
        "foreign": "not a truss-des database",
    }[found]
    return f"{shown(url)}: revision {revision or '(none)'} — {verdict}"
