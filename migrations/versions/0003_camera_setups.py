"""camera setups, and the setup a recording was uploaded with

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 20:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "camera_setups",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("pitch_deg", sa.Double(), nullable=False),
        sa.Column("roll_deg", sa.Double(), nullable=False),
        sa.Column("method", sa.String(length=32), nullable=False),
        sa.Column("confidence", sa.Double(), nullable=False),
        sa.Column("image_width", sa.Integer(), nullable=True),
        sa.Column("image_height", sa.Integer(), nullable=True),
        sa.Column("focal_px", sa.Double(), nullable=True),
        sa.Column("source", sa.String(length=200), nullable=True),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["created_by_id"],
            ["users.id"],
            name=op.f("fk_camera_setups_created_by_id_users"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_camera_setups")),
        sa.UniqueConstraint("name", name=op.f("uq_camera_setups_name")),
    )
    # batch mode: SQLite recreates the table to add the foreign key; PostgreSQL alters in place
    with op.batch_alter_table("recordings") as batch:
        batch.add_column(sa.Column("camera_setup_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(
            op.f("fk_recordings_camera_setup_id_camera_setups"),
            "camera_setups",
            ["camera_setup_id"],
            ["id"],
            ondelete="SET NULL",
        )


def downgrade() -> None:
    with op.batch_alter_table("recordings") as batch:
        batch.drop_constraint(
            op.f("fk_recordings_camera_setup_id_camera_setups"), type_="foreignkey"
        )
        batch.drop_column("camera_setup_id")
    op.drop_table("camera_setups")
