"""Four firings a row of ``fired_compact`` (issue 13): the compact fired-rule trace in half the rows.

Revision 0007 stored one HOSV's firings two a row. Storing a run's trace cost about a quarter of the time
of simulating it, and most of that was SQLite's work per row: each insert into a ``WITHOUT ROWID`` table
seeks the key's b-tree twice (the uniqueness check, then the insert). Up to four consecutive firings of
one HOSV now share a row (``code3``/``before3``, ``code4``/``before4`` added), which halves the rows a
run writes, and the sweep process copies from each worker's file (truss_des/db/compact.py).

Upgrade adds the columns and regroups every run's rows with the writer's own chunker
(:func:`truss_des.db.compact.regroup`: the firings are read back from their codes, which do not change;
only the rows they are grouped in do), then gives the view ``fired_rules`` its four branches. Downgrade
regroups two a row, restores revision 0007's view and drops the columns.

The views that read ``fired_rules`` (rule_usage of 0002, the mechanism views of 0006) are not touched:
SQLite resolves a view's names only when it is read, and PostgreSQL's ``CREATE OR REPLACE VIEW`` keeps
the views that depend on one whose columns stay the same, as they do here.

Revision ID: 0011
Revises: 0010
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

from truss_des.db import compact
from truss_des.db.writer import bulk_insert

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None

BEFORE, AFTER = 2, 4  # firings a row before and after this revision
ADDED = [("code3", sa.BigInteger()), ("before3", sa.Integer()), ("code4", sa.BigInteger()), ("before4", sa.Integer())]


def _regroup(connection: sa.Connection, from_per_row: int, to_per_row: int) -> int:
    """Every run's rows of ``fired_compact`` regrouped ``to_per_row`` a row; returns the rows written."""
    columns = ", ".join(compact.compact_columns(from_per_row))
    runs = [row[0] for row in connection.exec_driver_sql("SELECT DISTINCT run_id FROM fired_compact ORDER BY run_id")]
    written = 0
    for run_id in runs:
        rows = connection.execute(sa.text(f"SELECT {columns} FROM fired_compact WHERE run_id = :run"),
                                  {"run": run_id}).all()
        regrouped = compact.regroup(rows, from_per_row, to_per_row)
        connection.execute(sa.text("DELETE FROM fired_compact WHERE run_id = :run"), {"run": run_id})
        bulk_insert(connection, "fired_compact", compact.compact_columns(to_per_row), regrouped)
        written += len(regrouped)
    return written


def _replace_view(per_row: int) -> None:
    """``fired_rules`` over ``per_row`` firings a row, its dependent views left as they are."""
    body = compact.view_sql(per_row)
    if op.get_bind().dialect.name == "postgresql":
        op.execute(f"CREATE OR REPLACE VIEW fired_rules AS {body}")
    else:
        op.execute("DROP VIEW fired_rules")
        op.execute(f"CREATE VIEW fired_rules AS {body}")


def upgrade() -> None:
    for name, kind in ADDED:
        op.add_column("fired_compact", sa.Column(name, kind, nullable=True))
    _regroup(op.get_bind(), BEFORE, AFTER)
    _replace_view(AFTER)


def downgrade() -> None:
    _regroup(op.get_bind(), AFTER, BEFORE)
    _replace_view(BEFORE)
    for name, _ in reversed(ADDED):
        op.execute(f"ALTER TABLE fired_compact DROP COLUMN {name}")
