"""studies: experiments opened from a study file, trials of several blocks, counterbalancing rows,
a set's catch clip

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17 23:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

import app.models.types

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Plain ADD COLUMNs (constant defaults), so SQLite needs no table rebuild: a rebuild would
    # drop tables that others reference.
    op.add_column("stimuli", sa.Column("is_catch", sa.Boolean(), nullable=False,
                                       server_default=sa.false()))
    op.add_column("experiments", sa.Column("study_text", sa.Text(), nullable=True))
    op.add_column("experiments", sa.Column("study", app.models.types.JSONType(), nullable=True))
    for column in (
        sa.Column("block", sa.String(length=63), nullable=False, server_default=""),
        sa.Column("kind", sa.String(length=20), nullable=False, server_default="main"),
        sa.Column("slot", sa.Integer(), nullable=True),
        sa.Column("set_name", sa.String(length=63), nullable=False, server_default=""),
        sa.Column("catch_kind", sa.String(length=20), nullable=True),
        sa.Column("catch_position", sa.Integer(), nullable=True),
    ):
        op.add_column("trials", column)
    op.add_column("participants", sa.Column(
        "deadline_at", app.models.types.UTCDateTime(timezone=True), nullable=True))
    op.add_column("participants", sa.Column(
        "breaks_done", app.models.types.JSONType(), nullable=False, server_default="[]"))
    op.create_table(
        "participant_orders",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("experiment_id", sa.Integer(), nullable=False),
        sa.Column("block", sa.String(length=63), nullable=False),
        sa.Column("row", sa.Integer(), nullable=False),
        sa.Column("sequence", app.models.types.JSONType(), nullable=False),
        sa.ForeignKeyConstraint(["participant_id"], ["participants.id"], ondelete="CASCADE",
                                name=op.f("fk_participant_orders_participant_id_participants")),
        sa.ForeignKeyConstraint(["experiment_id"], ["experiments.id"], ondelete="CASCADE",
                                name=op.f("fk_participant_orders_experiment_id_experiments")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_participant_orders")),
        sa.UniqueConstraint("participant_id", "block",
                            name=op.f("uq_participant_orders_participant_id_block")),
    )
    op.create_index("ix_participant_orders_participant_id", "participant_orders",
                    ["participant_id"])
    op.create_index("ix_participant_orders_experiment_id", "participant_orders",
                    ["experiment_id"])


def downgrade() -> None:
    op.drop_index("ix_participant_orders_experiment_id", table_name="participant_orders")
    op.drop_index("ix_participant_orders_participant_id", table_name="participant_orders")
    op.drop_table("participant_orders")
    with op.batch_alter_table("participants") as batch:
        batch.drop_column("breaks_done")
        batch.drop_column("deadline_at")
    with op.batch_alter_table("trials") as batch:
        for name in ("catch_position", "catch_kind", "set_name", "slot", "kind", "block"):
            batch.drop_column(name)
    with op.batch_alter_table("experiments") as batch:
        batch.drop_column("study")
        batch.drop_column("study_text")
    with op.batch_alter_table("stimuli") as batch:
        batch.drop_column("is_catch")
