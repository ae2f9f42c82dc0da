"""runs.trace_level and iterations.deadlock_subkind: trace levels (issue 13), and run_summary showing the level.

``runs.trace_level`` says how much of a run is stored (``full``, ``iterations`` or ``outcomes``, see
truss_des/trace.py); runs stored before this revision keep NULL, which means full. A run stored at
``outcomes`` has no ``deadlocks`` rows, so the deadlock's sub-kind is also kept on its iteration row,
``iterations.deadlock_subkind`` (NULL for iterations stored before this revision: their sub-kind, if any,
is in ``deadlocks.subkind``). No CHECK constraints: adding one to an existing SQLite table means
rebuilding it, and the values are made in one place (truss_des.vocabulary).

Plain ``ALTER TABLE ... ADD/DROP COLUMN`` as 0003 and 0004: a batch operation would rebuild the tables under
another name, which SQLite refuses while the views of 0002 name them. The view ``run_summary`` is dropped
and recreated with ``trace_level`` appended, as 0003 did for ``frozen_at``.

Revision ID: 0005
Revises: 0004
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

_RUN_SUMMARY = """
    SELECT r.id AS run_id, r.sweep_id, r.run_key, r.status, r.method, r.hosv, r.seed, r.r, r.g,
           r.firing, r.deadlock_period, r.converged, r.iterations, r.convergence_iteration,
           r.learned_steps, r.best_steps, r.completed_iterations, r.deadlocks, r.step_caps,
           r.wall_time, COALESCE(i.stored_iterations, 0) AS stored_iterations,
           COALESCE(i.fired_rules, 0) AS fired_rules, r.frozen_at{trace}
    FROM runs r
    LEFT JOIN (SELECT run_id, COUNT(*) AS stored_iterations, SUM(fired_count) AS fired_rules
               FROM iterations GROUP BY run_id) i ON i.run_id = r.id
"""
RUN_SUMMARY = _RUN_SUMMARY.format(trace=", COALESCE(r.trace_level, 'full') AS trace_level").strip()
RUN_SUMMARY_0003 = _RUN_SUMMARY.format(trace="").strip()  # exactly the view of revisions 0003 and 0004


def upgrade() -> None:
    op.add_column("runs", sa.Column("trace_level", sa.String(length=16), nullable=True))
    op.add_column("iterations", sa.Column("deadlock_subkind", sa.String(length=16), nullable=True))
    op.execute("DROP VIEW run_summary")
    op.execute(f"CREATE VIEW run_summary AS {RUN_SUMMARY}")


def downgrade() -> None:
    op.execute("DROP VIEW run_summary")
    op.execute(f"CREATE VIEW run_summary AS {RUN_SUMMARY_0003}")
    op.drop_column("iterations", "deadlock_subkind")
    op.drop_column("runs", "trace_level")
