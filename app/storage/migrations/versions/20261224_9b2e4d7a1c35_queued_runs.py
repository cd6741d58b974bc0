"""queued runs: a run made ahead of its learner (``navcoach experiment`` makes every run of
an experiment first and starts them a few at a time) is ``queued``, not ``starting``, so a
server that starts on the pool meanwhile does not fail it for a missing heartbeat.

Revision ID: 9b2e4d7a1c35
Revises: 8f3a6c2d9e41
Create Date: 2026-12-24 18:10:00.000000
"""

from __future__ import annotations

from alembic import op

revision = "9b2e4d7a1c35"
down_revision = "8f3a6c2d9e41"
branch_labels = None
depends_on = None

OLD_STATUSES = "status IN ('starting', 'running', 'finished', 'stopped', 'failed')"
NEW_STATUSES = "status IN ('queued', 'starting', 'running', 'finished', 'stopped', 'failed')"


def upgrade() -> None:
    with op.batch_alter_table("training_runs", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_training_runs_status"), type_="check")
        batch_op.create_check_constraint(batch_op.f("ck_training_runs_status"), NEW_STATUSES)


def downgrade() -> None:
    # a queued run has no older status that says the same: a downgrade with any of them
    # stored fails on the constraint, rather than call a run that never started 'starting'
    with op.batch_alter_table("training_runs", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_training_runs_status"), type_="check")
        batch_op.create_check_constraint(batch_op.f("ck_training_runs_status"), OLD_STATUSES)
