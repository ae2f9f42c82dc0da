"""The compact fired-rule trace (issue 13): ``fired_rules`` becomes a view over ``fired_compact``.

A default run's ~300 000 fired-rule rows took ~43 bytes each on SQLite, nearly all of a database. From
this revision they are stored as codes (truss_des/db/compact.py): two firings of one HOSV a row of
``fired_compact`` (run_id, iteration, code1, before1, code2, before2), the run's distinct strengths and
deltas exactly in ``strength_values`` and ``delta_values`` (ids 0 and 1 stand for 0.0 and 1.0), and a
firing no code can hold as it was in ``fired_rules_wide`` (the old table's columns). The view
``fired_rules`` decodes them with today's sixteen column names, types and values, so every query, the
audit, the report and the mechanism views read it unchanged.

Upgrade converts every stored row, run by run, with the writer's own encoder, then drops the old table.
The encoder and the view are asked for this revision's two firings a row (``per_row=2``; revision 0011
made it four). Since 0011 the encoder pairs a HOSV's firings from the start of each run of firings a code
holds, where this revision's writer paired them from odd ``order_i``: where a firing was stored wide the
pairs may fall differently, and the view's rows are the same either way. The views that read
``fired_rules`` (rule_usage of 0002, the mechanism views of 0006) are dropped first and created again
with the same text over the view: PostgreSQL does not let a table go while views depend on it.
Downgrade restores the table ``fired_rules`` with the rows the view shows, constraint names included.

Plain create/drop/rename, no batch mode (a batch operation rebuilds tables under another name, which
SQLite refuses while views name them).

Revision ID: 0007
Revises: 0006
"""

from __future__ import annotations

import importlib.util
from itertools import groupby
from pathlib import Path

import sqlalchemy as sa
from alembic import op

from truss_des.db import compact
from truss_des.db.writer import bulk_insert

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

OLD_TABLE = "fired_rules_0006"  # the restored table's name until the view is gone (downgrade)
PER_ROW = 2  # firings a row of fired_compact at this revision
COMPACT_COLUMNS = compact.compact_columns(PER_ROW)


def _views_over_fired_rules() -> dict[str, str]:
    """The views that read ``fired_rules``, in creation order, with the text their revisions created."""
    here = Path(__file__).parent
    views: dict[str, str] = {}
    for name, wanted in (("0002_views_and_sweep_index.py", ("rule_usage",)),
                         ("0006_mechanism_views.py", ("firing_candidates", "deadlock_penalty", "rule_saturation"))):
        spec = importlib.util.spec_from_file_location(f"truss_des_migration_{name[:4]}", here / name)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        views.update({view: module.VIEWS[view].strip() for view in wanted})
    return views


def _drop_views(views: dict[str, str]) -> None:
    for name in reversed(list(views)):
        op.execute(f"DROP VIEW {name}")


def _create_views(views: dict[str, str]) -> None:
    for name, body in views.items():
        op.execute(f"CREATE VIEW {name} AS {body}")


def _trace_columns() -> list[sa.Column]:
    """The sixteen columns of the fired-rule table of revisions 0001-0006 (and of fired_rules_wide)."""
    return [
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("hosv", sa.SmallInteger(), nullable=False),
        sa.Column("order_i", sa.Integer(), nullable=False),
        sa.Column("sim_time", sa.Integer(), nullable=False),
        sa.Column("previous_action", sa.SmallInteger(), nullable=False),
        sa.Column("location", sa.SmallInteger(), nullable=False),
        sa.Column("beams_remain", sa.SmallInteger(), nullable=False),
        sa.Column("connected", sa.SmallInteger(), nullable=False),
        sa.Column("rule_id", sa.Integer(), nullable=True),
        sa.Column("action", sa.SmallInteger(), nullable=False),
        sa.Column("performed", sa.Boolean(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("strength_before", sa.Double(), nullable=False),
        sa.Column("delta", sa.Double(), nullable=False),
        sa.Column("strength_after", sa.Double(), nullable=False),
    ]


def _create_trace_table(name: str, constraint_name: str) -> None:
    op.create_table(
        name, *_trace_columns(),
        sa.ForeignKeyConstraint(["run_id", "iteration"], ["iterations.run_id", "iterations.number"],
                                name=f"fk_{constraint_name}_run_id_iteration_iterations", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "iteration", "hosv", "order_i", name=f"pk_{constraint_name}"),
        sqlite_with_rowid=False,
    )


def _create_compact_tables() -> None:
    op.create_table(
        "fired_compact",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("code1", sa.BigInteger(), nullable=False),
        sa.Column("before1", sa.Integer(), nullable=False),
        sa.Column("code2", sa.BigInteger(), nullable=True),
        sa.Column("before2", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(["run_id", "iteration"], ["iterations.run_id", "iterations.number"],
                                name="fk_fired_compact_run_id_iteration_iterations", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "iteration", "code1", name="pk_fired_compact"),
        sqlite_with_rowid=False,
    )
    _create_trace_table("fired_rules_wide", "fired_rules_wide")
    for table in ("strength_values", "delta_values"):
        op.create_table(
            table,
            sa.Column("run_id", sa.Integer(), nullable=False),
            sa.Column("id", sa.Integer(), autoincrement=False, nullable=False),
            sa.Column("value", sa.Double(), nullable=False),
            sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name=f"fk_{table}_run_id_runs", ondelete="CASCADE"),
            sa.PrimaryKeyConstraint("run_id", "id", name=f"pk_{table}"),
            sqlite_with_rowid=False,
        )


def _convert(connection: sa.Connection) -> int:
    """Every row of the old table, run by run, into the compact tables; returns the rows converted."""
    columns = ", ".join(compact.WIDE_COLUMNS)
    runs = [row[0] for row in connection.exec_driver_sql("SELECT id FROM runs ORDER BY id")]
    converted = 0
    for run_id in runs:
        rows = connection.execute(sa.text(f"SELECT {columns} FROM fired_rules WHERE run_id = :run "
                                          "ORDER BY iteration, hosv, order_i"), {"run": run_id}).all()
        if not rows:
            continue
        blocks = [(number, tuple(zip(*[tuple(r)[2:] for r in group])))
                  for number, group in groupby(rows, key=lambda r: r[1])]
        encoded = compact.encode(run_id, blocks, compact.RunValues(), per_row=PER_ROW)
        bulk_insert(connection, "strength_values", compact.VALUE_COLUMNS, encoded.strengths)
        bulk_insert(connection, "delta_values", compact.VALUE_COLUMNS, encoded.deltas)
        bulk_insert(connection, "fired_compact", COMPACT_COLUMNS, encoded.compact)
        bulk_insert(connection, "fired_rules_wide", compact.WIDE_COLUMNS, encoded.wide)
        converted += len(rows)
    return converted


def upgrade() -> None:
    views = _views_over_fired_rules()
    _drop_views(views)
    _create_compact_tables()
    _convert(op.get_bind())
    op.drop_table("fired_rules")
    op.execute(f"CREATE VIEW fired_rules AS {compact.view_sql(PER_ROW)}")
    _create_views(views)


def downgrade() -> None:
    views = _views_over_fired_rules()
    _drop_views(views)
    _create_trace_table(OLD_TABLE, "fired_rules")
    columns = ", ".join(compact.WIDE_COLUMNS)
    op.execute(f"INSERT INTO {OLD_TABLE} ({columns}) SELECT {columns} FROM fired_rules "
               "ORDER BY run_id, iteration, hosv, order_i")
    op.execute("DROP VIEW fired_rules")
    for table in ("fired_compact", "fired_rules_wide", "strength_values", "delta_values"):
        op.drop_table(table)
    op.rename_table(OLD_TABLE, "fired_rules")
    _create_views(views)
