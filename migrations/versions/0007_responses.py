"""responses: picks, ranks and ratings of comparison and rating tasks; a trial's answered time

`responses` holds one row per pick (`ab`, `abc`), ranking (`abc` with `rank`) or rating (`rate`,
one per rated video). `trials.answered_at` says when a trial's answer was stored whole, so the
current trial is the first with none; existing trials take their choice's time.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-18 08:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

import app.models.types

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # A plain ADD COLUMN, so SQLite needs no table rebuild (a rebuild would drop the tables
    # that reference trials).
    op.add_column("trials", sa.Column(
        "answered_at", app.models.types.UTCDateTime(timezone=True), nullable=True))
    op.execute(
        "UPDATE trials SET answered_at = "
        "(SELECT choices.chosen_at FROM choices WHERE choices.trial_id = trials.id)"
    )
    op.create_table(
        "responses",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=20), nullable=False),
        sa.Column("item", sa.Integer(), nullable=False),
        sa.Column("positions", app.models.types.JSONType(), nullable=False),
        sa.Column("levels", app.models.types.JSONType(), nullable=False),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("client_response_id", sa.String(length=80), nullable=False),
        sa.Column("client_ts_ms", sa.Float(), nullable=True),
        sa.Column("server_ts", app.models.types.UTCDateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="CASCADE",
                                name=op.f("fk_responses_trial_id_trials")),
        sa.ForeignKeyConstraint(["participant_id"], ["participants.id"], ondelete="CASCADE",
                                name=op.f("fk_responses_participant_id_participants")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_responses")),
        sa.UniqueConstraint("participant_id", "client_response_id",
                            name=op.f("uq_responses_participant_id_client_response_id")),
        sa.UniqueConstraint("trial_id", "kind", "item",
                            name=op.f("uq_responses_trial_id_kind_item")),
    )
    op.create_index("ix_responses_trial_id", "responses", ["trial_id"])
    op.create_index("ix_responses_participant_id", "responses", ["participant_id"])


def downgrade() -> None:
    op.drop_index("ix_responses_participant_id", table_name="responses")
    op.drop_index("ix_responses_trial_id", table_name="responses")
    op.drop_table("responses")
    with op.batch_alter_table("trials") as batch:
        batch.drop_column("answered_at")
