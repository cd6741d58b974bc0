"""episode writer identity: which process opened an episode, so that a server starting up
closes only the episodes whose writer is gone, not a live game of another process or host.

Revision ID: eb987feabb2c
Revises: 7e50b9868fb1
Create Date: 2026-12-13 09:00:20.863458
"""

from __future__ import annotations

import sqlalchemy as sa

from alembic import op

revision = "eb987feabb2c"
down_revision = "7e50b9868fb1"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("episodes", schema=None) as batch_op:
        batch_op.add_column(sa.Column("writer", sa.String(length=200), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("episodes", schema=None) as batch_op:
        batch_op.drop_column("writer")
