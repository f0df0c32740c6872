"""api tokens: an optional expiry and a read-only scope; revocable admin sessions

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-18 00:10:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

import app.models.types

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Existing tokens keep what they had: no expiry, full scope.
    op.add_column("api_tokens", sa.Column(
        "expires_at", app.models.types.UTCDateTime(timezone=True), nullable=True))
    op.add_column("api_tokens", sa.Column("scope", sa.String(length=10), nullable=False,
                                          server_default="full"))
    op.add_column("admin_users", sa.Column("session_generation", sa.Integer(), nullable=False,
                                           server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("admin_users") as batch:
        batch.drop_column("session_generation")
    with op.batch_alter_table("api_tokens") as batch:
        batch.drop_column("scope")
        batch.drop_column("expires_at")
