"""The ``optima`` table: one row per world, written and read as plain dictionaries.

The optimum's search lives in :mod:`truss_des.optimum`; here is only the SQL (a row in, a row out),
so the database stays free of simulation logic. A row is keyed by ``config_fingerprint`` (unique): a
second request for the same world finds it (:func:`find`), a better result replaces it (:func:`save`).
"""

from __future__ import annotations

from typing import Any

import pandas as pd
from sqlalchemy import Connection, delete, insert, select

from truss_des.db.database import Database, Target
from truss_des.db.models import OptimumRow

OPTIMA = OptimumRow.__table__


def find(target: Target, fingerprint: str) -> dict[str, Any] | None:
    """The stored row of the world with this fingerprint, or None (also when the database does not exist yet)."""
    database = Database.of(target)
    if database.sqlite_path is not None and not database.sqlite_path.exists():
        return None
    with database.connect(check_schema=True, doing="reading the optima of") as connection:
        row = connection.execute(select(OPTIMA).where(OPTIMA.c.config_fingerprint == fingerprint)).mappings().first()
        return None if row is None else dict(row)


def save(target: Target, row: dict[str, Any]) -> int:
    """Store ``row`` (every column but ``id``), replacing the row of the same world; returns its id."""
    database = Database.of(target)
    with database.connect(check_schema=True, doing="storing an optimum in") as connection:
        with connection.begin():
            connection.execute(delete(OPTIMA).where(OPTIMA.c.config_fingerprint == row["config_fingerprint"]))
            result = connection.execute(insert(OPTIMA).values(**row))
            return int(result.inserted_primary_key[0])


def load_optima(connection: Connection) -> pd.DataFrame:
    """Every stored optimum as a DataFrame (columns as in docs/schema.md), ordered by geometry, hosv, id."""
    query = select(OPTIMA).order_by(OPTIMA.c.geometry, OPTIMA.c.hosv, OPTIMA.c.id)
    return pd.read_sql(query, connection)
