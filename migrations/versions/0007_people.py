"""the patient found and followed (issue 10)

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-15 02:45:00
"""

from __future__ import annotations

from collections.abc import Sequence

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    pass  # placeholder, pre-chained so parallel work cannot make two heads


def downgrade() -> None:
    pass
