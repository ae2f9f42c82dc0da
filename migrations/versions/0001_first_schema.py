"""First schema: sweeps, runs, iterations, fired rules, deadlocks, waits, rules.

The tables every run is stored in. Kept exactly as released: databases created by it exist in the
wild (tests/data/schema_0001.db is one), and later revisions build on it.

Revision ID: 0001
Revises: 
Create Date: 2026-12-12 08:05:08.416519
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('sweeps',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('spec', sa.JSON(), nullable=False),
    sa.Column('spec_fingerprint', sa.String(length=32), nullable=False),
    sa.Column('root_seed', sa.BigInteger(), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_sweeps')),
    sa.UniqueConstraint('spec_fingerprint', name=op.f('uq_sweeps_spec_fingerprint'))
    )
    op.create_table('runs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('sweep_id', sa.Integer(), nullable=True),
    sa.Column('run_key', sa.String(length=200), nullable=True),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('method', sa.String(length=1), nullable=False),
    sa.Column('hosv', sa.Integer(), nullable=False),
    sa.Column('seed', sa.BigInteger(), nullable=False),
    sa.Column('r', sa.Double(), nullable=False),
    sa.Column('g', sa.Double(), nullable=False),
    sa.Column('firing', sa.String(length=32), nullable=False),
    sa.Column('rule_set', sa.Text(), nullable=False),
    sa.Column('deadlock_period', sa.Integer(), nullable=False),
    sa.Column('max_steps', sa.Integer(), nullable=False),
    sa.Column('max_iterations', sa.Integer(), nullable=False),
    sa.Column('triangles', sa.Integer(), nullable=False),
    sa.Column('bay_capacity', sa.Integer(), nullable=False),
    sa.Column('config', sa.JSON(), nullable=False),
    sa.Column('config_fingerprint', sa.String(length=32), nullable=False),
    sa.Column('package_version', sa.String(length=64), nullable=False),
    sa.Column('git_commit', sa.String(length=64), nullable=True),
    sa.Column('started_at', sa.DateTime(), nullable=False),
    sa.Column('finished_at', sa.DateTime(), nullable=True),
    sa.Column('wall_time', sa.Double(), nullable=True),
    sa.Column('converged', sa.Boolean(), nullable=True),
    sa.Column('iterations', sa.Integer(), nullable=True),
    sa.Column('convergence_iteration', sa.Integer(), nullable=True),
    sa.Column('learned_steps', sa.Double(), nullable=True),
    sa.Column('best_steps', sa.Integer(), nullable=True),
    sa.Column('completed_iterations', sa.Integer(), nullable=True),
    sa.Column('deadlocks', sa.Integer(), nullable=True),
    sa.Column('deadlocks_a', sa.Integer(), nullable=True),
    sa.Column('deadlocks_b', sa.Integer(), nullable=True),
    sa.Column('deadlocks_c', sa.Integer(), nullable=True),
    sa.Column('deadlocks_other', sa.Integer(), nullable=True),
    sa.Column('step_caps', sa.Integer(), nullable=True),
    sa.CheckConstraint("status IN ('running', 'complete', 'interrupted', 'failed')", name=op.f('ck_runs_status')),
    sa.ForeignKeyConstraint(['sweep_id'], ['sweeps.id'], name=op.f('fk_runs_sweep_id_sweeps'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_runs')),
    sa.UniqueConstraint('run_key', name=op.f('uq_runs_run_key'))
    )
    op.create_table('iterations',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('number', sa.Integer(), nullable=False),
    sa.Column('outcome', sa.String(length=16), nullable=False),
    sa.Column('steps', sa.Integer(), nullable=False),
    sa.Column('fired_count', sa.Integer(), nullable=False),
    sa.Column('deadlock_kind', sa.String(length=8), nullable=True),
    sa.Column('beams_placed', sa.Integer(), nullable=False),
    sa.Column('vertices_connected', sa.Integer(), nullable=False),
    sa.Column('simpy_events', sa.Integer(), nullable=False),
    sa.CheckConstraint("deadlock_kind IS NULL OR deadlock_kind IN ('a', 'b', 'c', 'other')", name=op.f('ck_iterations_deadlock_kind')),
    sa.CheckConstraint("outcome IN ('complete', 'deadlock', 'step_cap')", name=op.f('ck_iterations_outcome')),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], name=op.f('fk_iterations_run_id_runs'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', 'number', name=op.f('pk_iterations'))
    )
    op.create_table('rules',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('hosv', sa.SmallInteger(), nullable=False),
    sa.Column('rule_id', sa.Integer(), nullable=False),
    sa.Column('condition', sa.String(length=32), nullable=False),
    sa.Column('action', sa.SmallInteger(), nullable=False),
    sa.Column('initial_strength', sa.Double(), nullable=False),
    sa.Column('final_strength', sa.Double(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], name=op.f('fk_rules_run_id_runs'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', 'hosv', 'rule_id', name=op.f('pk_rules'))
    )
    op.create_table('deadlocks',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('iteration', sa.Integer(), nullable=False),
    sa.Column('time', sa.Integer(), nullable=False),
    sa.Column('kind', sa.String(length=8), nullable=False),
    sa.Column('detected_by', sa.SmallInteger(), nullable=False),
    sa.Column('reason', sa.Text(), nullable=False),
    sa.CheckConstraint("kind IN ('a', 'b', 'c', 'other')", name=op.f('ck_deadlocks_kind')),
    sa.ForeignKeyConstraint(['run_id', 'iteration'], ['iterations.run_id', 'iterations.number'], name=op.f('fk_deadlocks_run_id_iteration_iterations'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', 'iteration', name=op.f('pk_deadlocks'))
    )
    op.create_table('fired_rules',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('iteration', sa.Integer(), nullable=False),
    sa.Column('hosv', sa.SmallInteger(), nullable=False),
    sa.Column('order_i', sa.Integer(), nullable=False),
    sa.Column('sim_time', sa.Integer(), nullable=False),
    sa.Column('previous_action', sa.SmallInteger(), nullable=False),
    sa.Column('location', sa.SmallInteger(), nullable=False),
    sa.Column('beams_remain', sa.SmallInteger(), nullable=False),
    sa.Column('connected', sa.SmallInteger(), nullable=False),
    sa.Column('rule_id', sa.Integer(), nullable=True),
    sa.Column('action', sa.SmallInteger(), nullable=False),
    sa.Column('performed', sa.Boolean(), nullable=False),
    sa.Column('position', sa.Integer(), nullable=False),
    sa.Column('strength_before', sa.Double(), nullable=False),
    sa.Column('delta', sa.Double(), nullable=False),
    sa.Column('strength_after', sa.Double(), nullable=False),
    sa.ForeignKeyConstraint(['run_id', 'iteration'], ['iterations.run_id', 'iterations.number'], name=op.f('fk_fired_rules_run_id_iteration_iterations'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', 'iteration', 'hosv', 'order_i', name=op.f('pk_fired_rules')),
    sqlite_with_rowid=False
    )
    op.create_table('deadlock_waits',
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('iteration', sa.Integer(), nullable=False),
    sa.Column('hosv', sa.SmallInteger(), nullable=False),
    sa.Column('position', sa.Integer(), nullable=False),
    sa.Column('location', sa.SmallInteger(), nullable=False),
    sa.Column('place', sa.String(length=64), nullable=False),
    sa.Column('holding', sa.Integer(), nullable=True),
    sa.Column('task', sa.String(length=64), nullable=True),
    sa.Column('waiting_for', sa.String(length=32), nullable=True),
    sa.Column('target', sa.Text(), nullable=True),
    sa.Column('since', sa.Integer(), nullable=True),
    sa.Column('blocked_by', sa.String(length=400), nullable=True),
    sa.ForeignKeyConstraint(['run_id', 'iteration'], ['deadlocks.run_id', 'deadlocks.iteration'], name=op.f('fk_deadlock_waits_run_id_iteration_deadlocks'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('run_id', 'iteration', 'hosv', name=op.f('pk_deadlock_waits'))
    )


def downgrade() -> None:
    op.drop_table('deadlock_waits')
    op.drop_table('fired_rules')
    op.drop_table('deadlocks')
    op.drop_table('rules')
    op.drop_table('iterations')
    op.drop_table('runs')
    op.drop_table('sweeps')
