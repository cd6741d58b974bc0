"""transition pose and reward terms: where the robot was after each step and what each
reward term gave, so that replays show stored poses and the mission-end card adds up the
stored terms (both nullable: older steps and self-play keep none).

Revision ID: 3c9d41a7e2b6
Revises: 5c1d7a2e9f40
Create Date: 2026-12-15 00:30:00.000000
"""

from __future__ import annotations

import sqlalchemy as sa

from alembic import op

revision = "3c9d41a7e2b6"
down_revision = "5c1d7a2e9f40"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("transitions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("pose", sa.LargeBinary(), nullable=True))
        batch_op.add_column(sa.Column("reward_terms", sa.LargeBinary(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("transitions", schema=None) as batch_op:
        batch_op.drop_column("reward_terms")
        batch_op.drop_column("pose")
