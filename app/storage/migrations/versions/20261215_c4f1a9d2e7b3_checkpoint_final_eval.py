"""checkpoint final evaluation: the larger evaluation a run's chosen checkpoint gets when the
run ends (100 missions with laser noise on and off, with intervals).

Revision ID: c4f1a9d2e7b3
Revises: eb987feabb2c
Create Date: 2026-12-15 01:05:00.000000
"""

from __future__ import annotations

import sqlalchemy as sa

from alembic import op

revision = "c4f1a9d2e7b3"
down_revision = "eb987feabb2c"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("checkpoints", schema=None) as batch_op:
        batch_op.add_column(sa.Column("final_eval", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("checkpoints", schema=None) as batch_op:
        batch_op.drop_column("final_eval")
