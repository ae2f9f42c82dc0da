"""``truss-des db``: schema management of an experiment database (upgrade, current revision)."""

from __future__ import annotations

from typing import Annotated

import typer

from truss_des.cli.common import DEFAULT_DB, console, parse_db, user_errors
from truss_des.cli.usage import Group

app = typer.Typer(help="Manage an experiment database's schema.", no_args_is_help=True, cls=Group)

DbOption = Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL of the database.")]


@app.command("upgrade")
def upgrade(db: DbOption = DEFAULT_DB) -> None:
    """Migrate the database to this version's schema (creating it if new); a newer one is refused."""
    from truss_des.db.admin import upgrade_database

    with user_errors():
        before, after = upgrade_database(parse_db(db))
    if before == after:
        console.print(f"database already at the current schema (revision {after})", highlight=False)
    else:
        console.print(f"upgraded database from revision {before or '(new)'} to {after}", highlight=False)


@app.command("current")
def current(db: DbOption = DEFAULT_DB) -> None:
    """Print the database's schema revision and whether it is the one this version needs."""
    from truss_des.db.admin import describe_revision

    with user_errors():
        line = describe_revision(parse_db(db))
    console.print(line, highlight=False)
