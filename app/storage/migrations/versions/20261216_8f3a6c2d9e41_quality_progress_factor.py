"""quality progress factor: the quality score now weighs a drive by its reward per step
(``app.storage.quality``), so the records computed by the earlier formula are cleared; they
are derived from the stored steps, and the learner's start (``fill_quality``) or the next
``/api/quality`` request computes them again. No demonstration, flag or audit entry changes.

Revision ID: 8f3a6c2d9e41
Revises: d438fc2f1c5b
Create Date: 2026-12-16 07:30:00.000000
"""

from __future__ import annotations

from alembic import op

revision = "8f3a6c2d9e41"
down_revision = "d438fc2f1c5b"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.execute("DELETE FROM episode_quality")


def downgrade() -> None:
    # the older code recomputes them by its own formula
    op.execute("DELETE FROM episode_quality")
