"""arrivals: the consent page's real visitors, the top of the results' funnel

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14 02:10:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

import app.models.types

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "arrivals",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("experiment_id", sa.Integer(), nullable=False),
        sa.Column("browser_key", sa.String(length=64), nullable=False),
        sa.Column("prolific_pid", sa.String(length=64), nullable=True),
        sa.Column("arrived_at", app.models.types.UTCDateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["experiment_id"], ["experiments.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("experiment_id", "browser_key"),
    )
    op.create_index("ix_arrivals_experiment_id", "arrivals", ["experiment_id"])
    # Participants enrolled before this revision arrived too: one arrival each (their browser,
    # their arrival time), so the funnel never shows fewer arrivals than consents.
    op.execute(
        "INSERT INTO arrivals (experiment_id, browser_key, prolific_pid, arrived_at)"
        " SELECT experiment_id, browser_key, prolific_pid, arrived_at FROM participants"
        " WHERE is_preview = false AND browser_key IS NOT NULL"
    )
    # 'arrived' and 'consented' were never written: a participant row starts at 'assigned'.
    op.execute(
        "UPDATE participants SET status = 'assigned' WHERE status IN ('arrived', 'consented')"
    )


def downgrade() -> None:
    op.drop_index("ix_arrivals_experiment_id", table_name="arrivals")
    op.drop_table("arrivals")
