"""indexes on recordings.visit_id and recordings.healthy_subject_id

Every patient, visit and report page selects recordings by visit; without the index each one
scanned the whole table (measured on the 10,000-recording bench database: the patient page's
server time 10.6 → 5 ms).

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-15 06:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0012"
down_revision: str | None = "0011"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_index("ix_recordings_visit_id", "recordings", ["visit_id"])
    op.create_index("ix_recordings_healthy_subject_id", "recordings", ["healthy_subject_id"])


def downgrade() -> None:
    op.drop_index("ix_recordings_healthy_subject_id", table_name="recordings")
    op.drop_index("ix_recordings_visit_id", table_name="recordings")
