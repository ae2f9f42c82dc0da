"""Schema administration behind ``truss-des db``: the only code that migrates an existing database.

Separate from :mod:`truss_des.db.store`, which refuses to migrate implicitly: upgrading is a
deliberate act of the user, on a database they name.
"""

from __future__ import annotations

from truss_des.db import migrate
from truss_des.db.database import Database, Target


def upgrade_database(target: Target) -> tuple[str | None, str]:
    """Migrate ``target`` to head; return (revision before, revision after). Newer schemas are refused."""
    database = Database.of(target)
    with database.connect(doing="upgrading") as connection:
        return migrate.upgrade_database(connection, database.shown)


def describe_revision(target: Target) -> str:
    """One line: the database's revision and how it relates to this version's head (read only)."""
    database = Database.of(target)
    with database.connect(read_only=True, must_exist=True) as connection:
        found = migrate.state(connection)
        revision = migrate.current(connection)
        head = migrate.head()
    verdict = {
        "head": "current",
        "old": f"older than this version's {head}: run truss-des db upgrade --db {database.shown}",
        "new": f"newer than this version's {head}: upgrade truss-des",
        "empty": "empty (no truss-des schema yet)",
        "foreign": "not a truss-des database",
    }[found]
    return f"{database.shown}: revision {revision or '(none)'} — {verdict}"
