"""deadlocks.subkind: the finer deadlock pattern (truss_des.sim.records.DeadlockSubkind), nullable.

Deadlocks stored before this revision keep NULL: a migration is plain DDL and does not import the
classifier, whose rules may still grow. ``truss-des audit`` derives the sub-kind of such a deadlock
from its stored waits and says so. No CHECK constraint on the codes: adding one to an existing SQLite
table means rebuilding it, and the codes are made in one place (the DeadlockSubkind enum).

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("deadlocks", sa.Column("subkind", sa.String(length=16), nullable=True))


def downgrade() -> None:
    # a plain ALTER TABLE ... DROP COLUMN (SQLite >= 3.35, as 0003): a batch operation would rebuild the
    # table under another name and SQLite refuses that while the deadlock_kinds view (0002) names it
    op.drop_column("deadlocks", "subkind")
