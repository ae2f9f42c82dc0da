"""Faults (issue 15): the ``faults`` table, ``deadlock_waits.fault``, ``runs.impossible_at`` / ``impossible_reason``.

* ``faults`` — one row per HOSV and iteration with a fault: where it struck (``event = 'strike'``, at
  ``step``), that it is still in force (``'ongoing'``), or that the HOSV is back (``'recover'``); its
  mode and parameters; what the HOSV held and where it was when it struck.
* ``deadlock_waits.fault`` — the fault in force for that HOSV when the deadlock was detected (NULL:
  healthy), so a wait's ``blocked_by`` can be read as "waits for a failed HOSV".
* ``runs.impossible_at``, ``runs.impossible_reason`` — the run stopped because the faults in force for
  good made the truss impossible to build.

Every existing row gets NULL (no faults existed before). Plain add_column/create_table (a batch
operation would rebuild tables the views name).

Revision ID: 0009
Revises: 0006
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("runs", sa.Column("impossible_at", sa.Integer(), nullable=True))
    op.add_column("runs", sa.Column("impossible_reason", sa.Text(), nullable=True))
    op.add_column("deadlock_waits", sa.Column("fault", sa.String(length=16), nullable=True))
    op.create_table(
        "faults",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("hosv", sa.SmallInteger(), nullable=False),
        sa.Column("event", sa.String(length=8), nullable=False),
        sa.Column("step", sa.Integer(), nullable=False),
        sa.Column("mode", sa.String(length=8), nullable=False),
        sa.Column("origin", sa.String(length=8), nullable=False),
        sa.Column("factor", sa.Double(), nullable=True),
        sa.Column("field", sa.String(length=16), nullable=True),
        sa.Column("value", sa.SmallInteger(), nullable=True),
        sa.Column("recover_after", sa.Integer(), nullable=True),
        sa.Column("holding", sa.Integer(), nullable=True),
        sa.Column("place", sa.String(length=64), nullable=True),
        sa.Column("position", sa.Integer(), nullable=True),
        sa.CheckConstraint("mode IN ('stop', 'leave', 'slow', 'sensor')", name="ck_faults_mode"),
        sa.CheckConstraint("event IN ('strike', 'ongoing', 'recover')", name="ck_faults_event"),
        sa.ForeignKeyConstraint(["run_id", "iteration"], ["iterations.run_id", "iterations.number"],
                                name="fk_faults_run_id_iteration_iterations", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "iteration", "hosv", "event", name="pk_faults"),
    )


def downgrade() -> None:
    op.drop_table("faults")
    op.drop_column("deadlock_waits", "fault")
    op.drop_column("runs", "impossible_reason")
    op.drop_column("runs", "impossible_at")
