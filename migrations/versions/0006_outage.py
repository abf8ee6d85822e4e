"""job delivery (sweeper bookkeeping)

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-15 00:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # the lease of the task running a recording (worker heartbeats renew it; see app.services.jobs)
    with op.batch_alter_table("recordings") as batch:
        batch.add_column(sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=True))
    # pending-job markers: one queued re-score fan-out per reference, one score per pair
    op.create_table(
        "job_markers",
        sa.Column("key", sa.String(length=100), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_job_markers")),
    )


def downgrade() -> None:
    op.drop_table("job_markers")
    sqlite = op.get_bind().dialect.name == "sqlite"
    # SQLite drops a column by rebuilding the table: with foreign keys on, dropping the old
    # table would cascade-delete every recording's calibration, angles and scores, and the
    # rebuilt table must keep AUTOINCREMENT (ids never reused, migration 0005).
    if sqlite:
        with op.get_context().autocommit_block():
            op.execute("PRAGMA foreign_keys=OFF")
    kwargs = {"sqlite_autoincrement": True} if sqlite else {}
    with op.batch_alter_table("recordings", table_kwargs=kwargs) as batch:
        batch.drop_column("heartbeat_at")
    if sqlite:
        with op.get_context().autocommit_block():
            op.execute("PRAGMA foreign_keys=ON")
