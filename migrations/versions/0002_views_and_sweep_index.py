"""Summary views (run_summary, learning_curve, deadlock_kinds, rule_usage) and an index on runs.sweep_id.

The views answer the questions users ask most (docs/schema.md) without each of them re-deriving the
joins; they are plain SQL that SQLite and PostgreSQL both accept. The index makes "all runs of a
sweep" (resuming a sweep, its summaries) a lookup instead of a scan.

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

VIEWS = {
    "run_summary": """
        SELECT r.id AS run_id, r.sweep_id, r.run_key, r.status, r.method, r.hosv, r.seed, r.r, r.g,
               r.firing, r.deadlock_period, r.converged, r.iterations, r.convergence_iteration,
               r.learned_steps, r.best_steps, r.completed_iterations, r.deadlocks, r.step_caps,
               r.wall_time, COALESCE(i.stored_iterations, 0) AS stored_iterations,
               COALESCE(i.fired_rules, 0) AS fired_rules
        FROM runs r
        LEFT JOIN (SELECT run_id, COUNT(*) AS stored_iterations, SUM(fired_count) AS fired_rules
                   FROM iterations GROUP BY run_id) i ON i.run_id = r.id
    """,
    "learning_curve": """
        SELECT i.run_id, r.method, r.hosv, r.seed, i.number AS iteration, i.outcome, i.steps,
               i.fired_count, i.deadlock_kind,
               MIN(CASE WHEN i.outcome = 'complete' THEN i.steps END) OVER (
                   PARTITION BY i.run_id ORDER BY i.number
                   ROWS BETWEEN UNBOUNDED PRECEDING AND CURRENT ROW) AS best_steps_so_far,
               SUM(CASE WHEN i.outcome = 'complete' THEN 1 ELSE 0 END) OVER (
                   PARTITION BY i.run_id ORDER BY i.number
                   ROWS BETWEEN UNBOUNDED PRECEDING AND CURRENT ROW) AS completed_so_far
        FROM iterations i JOIN runs r ON r.id = i.run_id
    """,
    "deadlock_kinds": """
        SELECT r.method, r.hosv, d.kind, COUNT(*) AS deadlocks, COUNT(DISTINCT d.run_id) AS runs
        FROM deadlocks d JOIN runs r ON r.id = d.run_id
        GROUP BY r.method, r.hosv, d.kind
    """,
    "rule_usage": """
        SELECT f.run_id, f.hosv, f.rule_id, COUNT(*) AS firings,
               SUM(CASE WHEN i.outcome = 'deadlock' THEN 1 ELSE 0 END) AS firings_in_deadlocks,
               SUM(f.delta) AS total_delta
        FROM fired_rules f
        JOIN iterations i ON i.run_id = f.run_id AND i.number = f.iteration
        WHERE f.rule_id IS NOT NULL
        GROUP BY f.run_id, f.hosv, f.rule_id
    """,
}


def upgrade() -> None:
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_runs_sweep_id"), ["sweep_id"], unique=False)
    for name, body in VIEWS.items():
        op.execute(f"CREATE VIEW {name} AS {body.strip()}")


def downgrade() -> None:
    for name in reversed(list(VIEWS)):
        op.execute(f"DROP VIEW {name}")
    with op.batch_alter_table("runs", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_runs_sweep_id"))
