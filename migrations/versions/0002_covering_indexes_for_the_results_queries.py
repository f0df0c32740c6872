"""covering indexes for the results queries

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 19:00:55
"""

from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_index(
        "ix_choices_participant_level_chosen",
        "choices",
        ["participant_id", "level", "chosen_at"],
    )
    op.create_index(
        "ix_participants_experiment_preview_condition",
        "participants",
        ["experiment_id", "is_preview", "condition_id"],
    )


def downgrade() -> None:
    op.drop_index("ix_participants_experiment_preview_condition", table_name="participants")
    op.drop_index("ix_choices_participant_level_chosen", table_name="choices")
