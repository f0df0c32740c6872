"""display size, device gate and languages: an experiment's fixed video display size (CSS px), its
gate for phones and small windows, its page language, whether the browser's language may choose
another one it has texts for, and its texts per language; the language each participant saw

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-18 13:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

import app.models.types

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Added in place (ALTER TABLE ... ADD COLUMN): a batch copy of `experiments` on SQLite would
    # drop the table its participants' rows cascade from.
    for column in (
        sa.Column("display_width_px", sa.Integer(), nullable=False, server_default="480"),
        sa.Column("display_height_px", sa.Integer(), nullable=False, server_default="360"),
        sa.Column("device_gate", sa.Boolean(), nullable=False, server_default=sa.false()),
        sa.Column("language", sa.String(length=16), nullable=False, server_default="en"),
        sa.Column("browser_language", sa.Boolean(), nullable=False, server_default=sa.false()),
        sa.Column("translations", app.models.types.JSONType(), nullable=False,
                  server_default="{}"),
    ):
        op.add_column("experiments", column)
    op.add_column("participants", sa.Column("language", sa.String(length=16), nullable=True))


def downgrade() -> None:
    # In place as well (SQLite 3.35+ drops a column without copying the table).
    op.drop_column("participants", "language")
    for name in ("translations", "browser_language", "language", "device_gate",
                 "display_height_px", "display_width_px"):
        op.drop_column("experiments", name)
