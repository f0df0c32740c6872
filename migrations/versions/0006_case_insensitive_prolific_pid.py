"""participants: one Prolific ID per experiment whatever its letter case

A participant's PROLIFIC_PID was unique per experiment as typed, so `ABC` and `abc` were two
people; Prolific's IDs are case-insensitive, so they are one: a unique index on
(experiment_id, lower(prolific_pid)). The exact-case unique constraint stays beside it (the new
index implies it, and dropping it would rebuild the table on SQLite, where dropping the old
table cascades to every participant's trials and choices).

Existing rows that differ only by case: the earliest row (lowest id) of each group keeps its ID;
each later one keeps all its data (trials, views, choices) but its prolific_pid moves into
client_info as `prolific_pid_case_duplicate` = {"prolific_pid": <as stored>, "of_participant":
<the earliest row's id>} and the column is emptied, so the index can hold and a researcher can
still find, judge and export the row. The downgrade drops the index and restores those IDs.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-18 02:00:00
"""

from __future__ import annotations

import json

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

INDEX = "uq_participants_experiment_id_lower_prolific_pid"
DUPLICATE_KEY = "prolific_pid_case_duplicate"

_participants = sa.table(
    "participants",
    sa.column("id", sa.Integer),
    sa.column("experiment_id", sa.Integer),
    sa.column("prolific_pid", sa.String),
    sa.column("client_info", sa.JSON),
)


def _client_info(value: object) -> dict:
    if isinstance(value, dict):
        return dict(value)
    if isinstance(value, str) and value:
        loaded = json.loads(value)
        return dict(loaded) if isinstance(loaded, dict) else {}
    return {}


def upgrade() -> None:
    conn = op.get_bind()
    rows = conn.execute(
        sa.select(_participants.c.id, _participants.c.experiment_id,
                  _participants.c.prolific_pid, _participants.c.client_info)
        .where(_participants.c.prolific_pid.is_not(None))
        .order_by(_participants.c.id)
    ).all()  # fmt: skip
    first: dict[tuple[int, str], int] = {}
    for row in rows:
        key = (row.experiment_id, row.prolific_pid.lower())
        if key not in first:
            first[key] = row.id
            continue
        info = _client_info(row.client_info)
        info[DUPLICATE_KEY] = {"prolific_pid": row.prolific_pid, "of_participant": first[key]}
        conn.execute(
            sa.update(_participants)
            .where(_participants.c.id == row.id)
            .values(prolific_pid=None, client_info=info)
        )
    op.create_index(INDEX, "participants", ["experiment_id", sa.text("lower(prolific_pid)")],
                    unique=True)  # fmt: skip


def downgrade() -> None:
    op.drop_index(INDEX, table_name="participants")
    conn = op.get_bind()
    rows = conn.execute(
        sa.select(_participants.c.id, _participants.c.client_info)
        .where(_participants.c.prolific_pid.is_(None))
    ).all()
    for row in rows:
        info = _client_info(row.client_info)
        moved = info.pop(DUPLICATE_KEY, None)
        if isinstance(moved, dict) and moved.get("prolific_pid"):
            conn.execute(
                sa.update(_participants)
                .where(_participants.c.id == row.id)
                .values(prolific_pid=moved["prolific_pid"], client_info=info)
            )
