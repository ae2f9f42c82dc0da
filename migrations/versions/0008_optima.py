"""optima: the fewest steps N HOSVs need with global information (``truss-des optimum``, issue 14).

One row per world (hosv, truss, space, iteration fields), identified by ``config_fingerprint``; the
proven result (``bound_kind`` exact, or a lower bound with the best schedule found) and the schedule as
JSON text. A new table only, so plain ``op.create_table`` (no batch mode: the views of 0002 name the
other tables). The lead chains this revision after its siblings when merging.

Revision ID: 0008
Revises: 0006
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "optima",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("hosv", sa.Integer(), nullable=False),
        sa.Column("geometry", sa.String(16), nullable=False),
        sa.Column("config_fingerprint", sa.String(32), nullable=False),
        sa.Column("steps", sa.Integer(), nullable=True),
        sa.Column("bound_kind", sa.String(8), nullable=False),
        sa.Column("lower_bound", sa.Integer(), nullable=False),
        sa.Column("schedule", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=False), nullable=False),
        sa.Column("triangles", sa.Integer(), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("time_limit", sa.Double(), nullable=False),
        sa.Column("solve_seconds", sa.Double(), nullable=False),
        sa.Column("expanded", sa.BigInteger(), nullable=False),
        sa.Column("model_revision", sa.Integer(), nullable=False),
        sa.Column("package_version", sa.String(64), nullable=False),
        sa.CheckConstraint("bound_kind IN ('exact', 'lower', 'upper')", name=op.f("ck_optima_bound_kind")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_optima")),
        sa.UniqueConstraint("config_fingerprint", name=op.f("uq_optima_config_fingerprint")),
    )


def downgrade() -> None:
    op.drop_table("optima")
