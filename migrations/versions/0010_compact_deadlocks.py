"""Compact deadlock records (issue 13): ``deadlocks`` and ``deadlock_waits`` become views over ``deadlock_snapshots``.

At trace level ``iterations`` (no fired-rule rows) the deadlock records were nearly all of a database:
one row of readable text per HOSV and deadlock, and a sentence per deadlock. From this revision a
deadlock and all its HOSVs are one row of ``deadlock_snapshots`` (truss_des/db/compact_deadlocks.py):
one integer per HOSV, the reason as clause ids, the texts once per run in ``deadlock_texts``; a deadlock
no row can hold is kept as it was in ``deadlocks_wide`` and ``deadlock_waits_wide`` (today's columns).
The views ``deadlocks`` and ``deadlock_waits`` decode them with the tables' columns, names and values.

Upgrade converts every stored deadlock, run by run, with the writer's own encoder (so a converted
database is the same as one written at this revision), then drops the old tables. The view
``deadlock_kinds`` (revision 0002) reads ``deadlocks``, so it is dropped first and created again with
the same text (PostgreSQL does not let a table go while a view depends on it). Downgrade restores the
two tables with the rows the views show, constraint names included.

Revision ID: 0010
Revises: 0009
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import sqlalchemy as sa
from alembic import op

from truss_des.db import compact_deadlocks as cd
from truss_des.db.writer import bulk_insert

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None

SUFFIX = "_0009"  # the restored tables' names until the views are gone (downgrade)


def _deadlock_kinds_view() -> str:
    here = Path(__file__).parent / "0002_views_and_sweep_index.py"
    spec = importlib.util.spec_from_file_location("truss_des_migration_0002", here)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.VIEWS["deadlock_kinds"].strip()


def _head_columns() -> list[sa.Column]:
    """The columns of ``deadlocks`` of revisions 0004-0009 (and of deadlocks_wide)."""
    return [
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("time", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=8), nullable=False),
        sa.Column("detected_by", sa.SmallInteger(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("subkind", sa.String(length=16), nullable=True),
    ]


def _wait_columns() -> list[sa.Column]:
    """The columns of ``deadlock_waits`` of revision 0009 (and of deadlock_waits_wide)."""
    return [
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("hosv", sa.SmallInteger(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("location", sa.SmallInteger(), nullable=False),
        sa.Column("place", sa.String(length=64), nullable=False),
        sa.Column("holding", sa.Integer(), nullable=True),
        sa.Column("task", sa.String(length=64), nullable=True),
        sa.Column("waiting_for", sa.String(length=32), nullable=True),
        sa.Column("target", sa.Text(), nullable=True),
        sa.Column("since", sa.Integer(), nullable=True),
        sa.Column("blocked_by", sa.String(length=400), nullable=True),
        sa.Column("fault", sa.String(length=16), nullable=True),
    ]


def _create_heads(name: str, constraint: str, **options) -> None:
    op.create_table(
        name, *_head_columns(),
        sa.CheckConstraint("kind IN ('a', 'b', 'c', 'other')", name=f"ck_{constraint}_kind"),
        sa.ForeignKeyConstraint(["run_id", "iteration"], ["iterations.run_id", "iterations.number"],
                                name=f"fk_{constraint}_run_id_iteration_iterations", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "iteration", name=f"pk_{constraint}"),
        **options,
    )


def _create_waits(name: str, constraint: str, heads: str, heads_constraint: str, **options) -> None:
    op.create_table(
        name, *_wait_columns(),
        sa.ForeignKeyConstraint(["run_id", "iteration"], [f"{heads}.run_id", f"{heads}.iteration"],
                                name=f"fk_{constraint}_run_id_iteration_{heads_constraint}", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "iteration", "hosv", name=f"pk_{constraint}"),
        **options,
    )


def _create_compact_tables() -> None:
    op.create_table(
        cd.SNAPSHOTS_TABLE,
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("time", sa.Integer(), nullable=False),
        sa.Column("kind", sa.SmallInteger(), nullable=False),
        sa.Column("detected_by", sa.SmallInteger(), nullable=False),
        sa.Column("subkind", sa.SmallInteger(), nullable=False),
        *[sa.Column(w, sa.BigInteger(), nullable=True) for w in cd.WAIT_SLOTS],
        *[sa.Column(r, sa.Integer(), nullable=r != cd.CLAUSE_SLOTS[0]) for r in cd.CLAUSE_SLOTS],
        sa.ForeignKeyConstraint(["run_id", "iteration"], ["iterations.run_id", "iterations.number"],
                                name=f"fk_{cd.SNAPSHOTS_TABLE}_run_id_iteration_iterations", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "iteration", name=f"pk_{cd.SNAPSHOTS_TABLE}"),
        sqlite_with_rowid=False,
    )
    op.create_table(
        cd.TEXTS_TABLE,
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("id", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name=f"fk_{cd.TEXTS_TABLE}_run_id_runs", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "id", name=f"pk_{cd.TEXTS_TABLE}"),
        sqlite_with_rowid=False,
    )
    _create_heads(cd.WIDE_HEADS_TABLE, cd.WIDE_HEADS_TABLE, sqlite_with_rowid=False)
    _create_waits(cd.WIDE_WAITS_TABLE, cd.WIDE_WAITS_TABLE, cd.WIDE_HEADS_TABLE, cd.WIDE_HEADS_TABLE,
                  sqlite_with_rowid=False)


def _convert(connection: sa.Connection) -> int:
    """Every stored deadlock, run by run, into the compact tables; returns the deadlocks converted."""
    heads_sql = sa.text(f"SELECT {', '.join(cd.HEAD_COLUMNS)} FROM deadlocks WHERE run_id = :run ORDER BY iteration")
    waits_sql = sa.text(f"SELECT {', '.join(cd.WAIT_COLUMNS)} FROM deadlock_waits WHERE run_id = :run "
                        "ORDER BY iteration, hosv")
    runs = [row[0] for row in connection.exec_driver_sql("SELECT DISTINCT run_id FROM deadlocks ORDER BY run_id")]
    converted = 0
    for run_id in runs:
        heads = [tuple(r) for r in connection.execute(heads_sql, {"run": run_id})]
        waits = [tuple(r) for r in connection.execute(waits_sql, {"run": run_id})]
        texts = cd.RunTexts()
        encoded = cd.encode(heads, waits, lambda _run: texts)
        bulk_insert(connection, cd.TEXTS_TABLE, cd.TEXT_COLUMNS, encoded.texts)
        bulk_insert(connection, cd.SNAPSHOTS_TABLE, cd.SNAPSHOT_COLUMNS, encoded.snapshots)
        bulk_insert(connection, cd.WIDE_HEADS_TABLE, cd.HEAD_COLUMNS, encoded.wide_heads)
        bulk_insert(connection, cd.WIDE_WAITS_TABLE, cd.WAIT_COLUMNS, encoded.wide_waits)
        converted += len(heads)
    return converted


def upgrade() -> None:
    op.execute("DROP VIEW deadlock_kinds")
    _create_compact_tables()
    _convert(op.get_bind())
    op.drop_table("deadlock_waits")
    op.drop_table("deadlocks")
    op.execute(f"CREATE VIEW deadlocks AS {cd.deadlocks_view_sql()}")
    op.execute(f"CREATE VIEW deadlock_waits AS {cd.waits_view_sql()}")
    op.execute(f"CREATE VIEW deadlock_kinds AS {_deadlock_kinds_view()}")


def downgrade() -> None:
    op.execute("DROP VIEW deadlock_kinds")
    _create_heads("deadlocks" + SUFFIX, "deadlocks")
    _create_waits("deadlock_waits" + SUFFIX, "deadlock_waits", "deadlocks" + SUFFIX, "deadlocks")
    for table, columns, order in (("deadlocks", cd.HEAD_COLUMNS, "run_id, iteration"),
                                  ("deadlock_waits", cd.WAIT_COLUMNS, "run_id, iteration, hosv")):
        listed = ", ".join(columns)
        op.execute(f"INSERT INTO {table}{SUFFIX} ({listed}) SELECT {listed} FROM {table} ORDER BY {order}")
    op.execute("DROP VIEW deadlock_waits")
    op.execute("DROP VIEW deadlocks")
    for table in (cd.WIDE_WAITS_TABLE, cd.WIDE_HEADS_TABLE, cd.SNAPSHOTS_TABLE, cd.TEXTS_TABLE):
        op.drop_table(table)
    op.rename_table("deadlocks" + SUFFIX, "deadlocks")
    op.rename_table("deadlock_waits" + SUFFIX, "deadlock_waits")
    op.execute(f"CREATE VIEW deadlock_kinds AS {_deadlock_kinds_view()}")
