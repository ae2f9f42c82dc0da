"""deadlocks.subkind: the finer deadlock pattern (truss_des.sim.records.DeadlockSubkind), nullable.

Deadlocks stored before this revision keep NULL: a migration is plain DDL and does not import the
classifier, whose rules may still grow. ``truss-des audit`` derives the sub-kind of such a deadlock
from its stored waits and says so. No CHECK constraint on the codes: adding one to an existing SQLite
table means rebuilding it, and the codes are made in one place (the DeadlockSubkind enum).

Revision ID: 0004
Revises: 0002

Chaining: down_revision is "0002" for now because this branch was cut from main at 0002. A
colleague's 0003 (runs.frozen_at) is being written in parallel; when both are merged, 0003 goes
first and this file's down_revision becomes "0003" (one line).
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0002"  # becomes "0003" once the runs.frozen_at migration is merged before this one
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("deadlocks", schema=None) as batch_op:
        batch_op.add_column(sa.Column("subkind", sa.String(length=16), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("deadlocks", schema=None) as batch_op:
        batch_op.drop_column("subkind")
