"""episode keys and truncation: the server's writer names each episode (so a start retried
after a lost acknowledgement finds its row), and an episode whose steps stop at a gap that can
no longer be filled ends as ``truncated``.

Revision ID: 5c1d7a2e9f40
Revises: c4f1a9d2e7b3
Create Date: 2026-12-15 01:30:00.000000
"""

from __future__ import annotations

import sqlalchemy as sa

from alembic import op

revision = "5c1d7a2e9f40"
down_revision = "c4f1a9d2e7b3"
branch_labels = None
depends_on = None

OLD_OUTCOMES = "outcome IS NULL OR outcome IN ('arrived', 'collided', 'timeout', 'aborted')"
NEW_OUTCOMES = (
    "outcome IS NULL OR outcome IN ('arrived', 'collided', 'timeout', 'aborted', 'truncated')"
)


def upgrade() -> None:
    with op.batch_alter_table("episodes", schema=None) as batch_op:
        batch_op.add_column(sa.Column("key", sa.String(length=32), nullable=True))
        batch_op.create_unique_constraint(batch_op.f("uq_episodes_key"), ["key"])
        batch_op.drop_constraint(batch_op.f("ck_episodes_outcome"), type_="check")
        batch_op.create_check_constraint(batch_op.f("ck_episodes_outcome"), NEW_OUTCOMES)


def downgrade() -> None:
    with op.batch_alter_table("episodes", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_episodes_outcome"), type_="check")
        batch_op.create_check_constraint(batch_op.f("ck_episodes_outcome"), OLD_OUTCOMES)
        batch_op.drop_constraint(batch_op.f("uq_episodes_key"), type_="unique")
        batch_op.drop_column("key")
