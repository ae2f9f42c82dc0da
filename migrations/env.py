"""Alembic environment: run migrations on the connection :mod:`truss_des.db.migrate` hands over.

Configured in code, never from an ``alembic.ini`` in the working directory, so a migration always
runs against the database the user named. Batch mode is on for SQLite, whose ALTER TABLE cannot
change constraints; alembic then rebuilds the table instead.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine

from truss_des.db.models import Base


def _run(connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=Base.metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    connection = context.config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = create_engine(context.config.get_main_option("sqlalchemy.url"))
    with engine.connect() as connection:
        _run(connection)
    engine.dispose()


if context.is_offline_mode():
    context.configure(url=context.config.get_main_option("sqlalchemy.url"), target_metadata=Base.metadata,
                      literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()
else:
    run_online()
