"""the patient found and followed (issue 10)

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-15 02:45:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # The patient the therapist chose among the people found (people.json's index).
    op.add_column("recordings", sa.Column("person_choice", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("recordings") as batch:
        batch.drop_column("person_choice")
