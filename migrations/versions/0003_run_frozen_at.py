"""runs.frozen_at: the iteration at which a run froze (issue 12, reading 6), and run_summary showing it.

A run frozen in an absorbing state (an iteration that drew no random number, changed no strength and
did not complete repeats forever) is stopped there; the column records where, NULL for every other
run (and for every run stored before this revision). The view ``run_summary`` of 0002 is recreated
with the column added; DROP and CREATE rather than CREATE OR REPLACE, which SQLite lacks and which
PostgreSQL allows only for columns appended at the end.

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

_RUN_SUMMARY = """
    SELECT r.id AS run_id, r.sweep_id, r.run_key, r.status, r.method, r.hosv, r.seed, r.r, r.g,
           r.firing, r.deadlock_period, r.converged, r.iterations, r.convergence_iteration,
           r.learned_steps, r.best_steps, r.completed_iterations, r.deadlocks, r.step_caps,
           r.wall_time, COALESCE(i.stored_iterations, 0) AS stored_iterations,
           COALESCE(i.fired_rules, 0) AS fired_rules{frozen}
    FROM runs r
    LEFT JOIN (SELECT run_id, COUNT(*) AS stored_iterations, SUM(fired_count) AS fired_rules
               FROM iterations GROUP BY run_id) i ON i.run_id = r.id
"""
RUN_SUMMARY = _RUN_SUMMARY.format(frozen=", r.frozen_at").strip()
RUN_SUMMARY_0002 = _RUN_SUMMARY.format(frozen="").strip()  # exactly the view of revision 0002


def upgrade() -> None:
    op.add_column("runs", sa.Column("frozen_at", sa.Integer(), nullable=True))
    op.execute("DROP VIEW run_summary")
    op.execute(f"CREATE VIEW run_summary AS {RUN_SUMMARY}")


def downgrade() -> None:
    op.execute("DROP VIEW run_summary")
    op.execute(f"CREATE VIEW run_summary AS {RUN_SUMMARY_0002}")
    op.drop_column("runs", "frozen_at")
