"""steady measurements (issue 14)

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-15 02:45:00
"""

from __future__ import annotations

from collections.abc import Sequence

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    pass  # placeholder, pre-chained so parallel work cannot make two heads


def downgrade() -> None:
    pass
