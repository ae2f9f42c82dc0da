"""Schema versions: create a new database at head, refuse old or newer ones, upgrade on request.

Alembic is configured here in code (Optuna's pattern): ``script_location`` comes from the installed
package ``truss_des.migrations``, so migrations run the same from a checkout, an editable install or
a wheel, whatever the working directory. ``%`` in URLs is escaped because alembic's config is an
INI parser that would read it as interpolation.

Opening a database never changes an existing schema behind the user's back: an older schema is an
error naming ``truss-des db upgrade --db URL``, and a schema newer than this package (an unknown
revision) is refused and left untouched.
"""

from __future__ import annotations

from functools import lru_cache
from importlib.resources import files

from alembic import command
from alembic.config import Config as AlembicConfig
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, inspect

from truss_des.errors import StoreError

VERSION_TABLE = "alembic_version"


def alembic_config(connection: Connection | None = None, url: str | None = None) -> AlembicConfig:
    """An alembic configuration built in code, pointing at the packaged migrations."""
    config = AlembicConfig()
    config.set_main_option("script_location", str(files("truss_des.migrations")))
    if url is not None:
        config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def script() -> ScriptDirectory:
    return ScriptDirectory.from_config(alembic_config())


@lru_cache(maxsize=1)
def head() -> str:
    """The newest revision this package knows.

    Kept for the life of the process: alembic finds it by loading and compiling every migration file, ~20 ms
    that every store opened would pay again (a sweep worker opens one for each run), and the package's
    migrations do not change under a running process."""
    return script().get_current_head()


def current(connection: Connection) -> str | None:
    """The database's revision, or None when it has no version table."""
    return MigrationContext.configure(connection).get_current_revision()


def state(connection: Connection) -> str:
    """'empty', 'head', 'old', 'new' or 'foreign' (tables but no version: not our database)."""
    inspector = inspect(connection)
    tables = set(inspector.get_table_names())
    if VERSION_TABLE not in tables:
        return "empty" if not tables else "foreign"
    revision = current(connection)
    if revision is None:
        return "empty" if tables == {VERSION_TABLE} else "foreign"
    if revision == head():
        return "head"
    known = {rev.revision for rev in script().walk_revisions()}
    return "old" if revision in known else "new"


def upgrade(connection: Connection, revision: str = "head") -> None:
    """Migrate the database on ``connection`` to ``revision`` and commit."""
    command.upgrade(alembic_config(connection), revision)
    if connection.in_transaction():
        connection.commit()


SCHEMA_LOCK = 0x7472757373  # PostgreSQL advisory lock key ("truss") serialising schema creation


def lock_schema(connection: Connection) -> None:
    """On PostgreSQL, wait for any other process creating or upgrading the schema (the lock lasts until
    this transaction ends): concurrent CREATE TABLEs in one schema otherwise fail on pg_type's unique
    index. SQLite needs nothing: its migration transaction already holds the write lock."""
    if connection.dialect.name == "postgresql":
        connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({SCHEMA_LOCK})")


def ensure_current(connection: Connection, shown_url: str) -> None:
    """Create a new database at head; accept head; refuse anything else with the fix in the message."""
    lock_schema(connection)
    found = state(connection)
    if found == "head":
        return
    if found == "empty":
        upgrade(connection)
        return
    if found == "old":
        raise StoreError(
            f"the database {shown_url} has an older schema (revision {current(connection)}, this truss-des "
            f"needs {head()}); upgrade it first with: truss-des db upgrade --db {shown_url}"
        )
    if found == "new":
        raise StoreError(
            f"the database {shown_url} was written by a newer truss-des (schema revision {current(connection)} "
            "is unknown to this version); it was not modified — upgrade truss-des to use it"
        )
    raise StoreError(f"{shown_url} already holds tables but is not a truss-des database; give another --db")


def upgrade_database(connection: Connection, shown_url: str) -> tuple[str | None, str]:
    """``truss-des db upgrade``: migrate an older or new database to head; refuse newer or foreign ones."""
    lock_schema(connection)
    found = state(connection)
    before = current(connection)
    if found in ("new", "foreign"):
        ensure_current(connection, shown_url)  # raises the matching refusal, touching nothing
    if found != "head":
        upgrade(connection)
    return before, head()
