"""movement cycles and phases (issue 13): per-phase scores on each score

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-15 02:45:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # {"phases": {phase: {...}}, "reason": ...}; NULL = scored before per-phase scores existed
    op.add_column("scores", sa.Column("phases", sa.JSON(), nullable=True))


def downgrade() -> None:
    # SQLite drops a column by rebuilding the table; no table refers to scores, and scores
    # itself never had AUTOINCREMENT (migration 0005 leaves it out), so a plain rebuild is right.
    with op.batch_alter_table("scores") as batch:
        batch.drop_column("phases")
