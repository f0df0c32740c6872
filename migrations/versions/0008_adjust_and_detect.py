"""adjust and detect: a trial's start position; a detection run's threshold estimate

`trials.start_position` is the level an adjustment trial starts at (drawn at enrolment, stored so
the analysis can use it as a covariate). `detection_runs` holds per participant and run (block
and slot) the adaptive method's state after the answers so far and its threshold estimate with
its 95% interval.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-18 11:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

import app.models.types

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("trials", sa.Column("start_position", sa.Integer(), nullable=True))
    op.create_table(
        "detection_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("block", sa.String(length=63), nullable=False),
        sa.Column("slot", sa.Integer(), nullable=False),
        sa.Column("set_name", sa.String(length=63), nullable=False),
        sa.Column("method", sa.String(length=20), nullable=False),
        sa.Column("trials", sa.Integer(), nullable=False),
        sa.Column("next_level", sa.Integer(), nullable=False),
        sa.Column("threshold_rad", sa.Float(), nullable=True),
        sa.Column("ci_low_rad", sa.Float(), nullable=True),
        sa.Column("ci_high_rad", sa.Float(), nullable=True),
        sa.Column("state", app.models.types.JSONType(), nullable=False),
        sa.Column("updated_at", app.models.types.UTCDateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["participant_id"], ["participants.id"], ondelete="CASCADE",
                                name=op.f("fk_detection_runs_participant_id_participants")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_detection_runs")),
        sa.UniqueConstraint("participant_id", "block", "slot",
                            name=op.f("uq_detection_runs_participant_id_block_slot")),
    )


def downgrade() -> None:
    op.drop_table("detection_runs")
    with op.batch_alter_table("trials") as batch:
        batch.drop_column("start_position")
