"""recording integrity (ids never reused, "done" per upload, soft delete, unique video)

- recordings, patients, visits: ids never reused (SQLite ``AUTOINCREMENT``; the tables are
  recreated in batch mode there, with foreign keys off so dropping the old table cascades
  nothing; PostgreSQL sequences never reuse ids already);
- recordings: ``deleted_at``/``deleted_by_id`` (soft delete), ``analysed_sha256`` (the upload
  a "done" is for), and ``uq_recordings_live_video``: one live recording per video. Live
  duplicates left by concurrent uploads before this revision are soft-deleted (all but the
  oldest), with an audit event each.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-15 00:40:00
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

LIVE = "deleted_at IS NULL"
NEVER_REUSED = ("patients", "visits")  # recordings is recreated with its new columns


def _sqlite() -> bool:
    return op.get_bind().dialect.name == "sqlite"


def _foreign_keys(on: bool) -> None:
    """SQLite only: PRAGMA foreign_keys is ignored inside a transaction, so this commits the
    migration so far. Before switching them back on, checks that nothing dangles."""
    with op.get_context().autocommit_block():
        if on:
            broken = op.get_bind().exec_driver_sql("PRAGMA foreign_key_check").fetchall()
            if broken:
                raise RuntimeError(f"foreign keys broken by the migration: {broken[:5]}")
        op.execute(f"PRAGMA foreign_keys={'ON' if on else 'OFF'}")


def _soft_delete_live_duplicates() -> None:
    bind = op.get_bind()
    rows = bind.execute(
        sa.text(
            "SELECT id, video_sha256 FROM recordings WHERE video_sha256 IS NOT NULL "
            "AND video_sha256 IN (SELECT video_sha256 FROM recordings "
            "WHERE video_sha256 IS NOT NULL GROUP BY video_sha256 HAVING COUNT(*) > 1) "
            "ORDER BY video_sha256, id"
        )
    ).fetchall()
    now = sa.bindparam("now", dt.datetime.now(dt.UTC), type_=sa.DateTime(timezone=True))
    kept: dict[str, int] = {}
    for rid, sha in rows:
        if sha not in kept:
            kept[sha] = rid
            continue
        bind.execute(
            sa.text("UPDATE recordings SET deleted_at = :now WHERE id = :id").bindparams(now),
            {"id": rid},
        )
        bind.execute(
            sa.text(
                "INSERT INTO audit_events (action, object_type, object_id, detail, at) "
                "VALUES ('delete', 'recording', :id, :detail, :now)"
            ).bindparams(now),
            {"id": rid, "detail": f"duplicate upload of #{kept[sha]} (migration 0005)"},
        )


def upgrade() -> None:
    sqlite = _sqlite()
    if sqlite:
        _foreign_keys(False)
        for table in NEVER_REUSED:
            with op.batch_alter_table(
                table, recreate="always", table_kwargs={"sqlite_autoincrement": True}
            ):
                pass
    with op.batch_alter_table(
        "recordings",
        recreate="always" if sqlite else "auto",
        table_kwargs={"sqlite_autoincrement": True} if sqlite else {},
    ) as batch:
        batch.add_column(sa.Column("analysed_sha256", sa.String(length=64), nullable=True))
        batch.add_column(sa.Column("deleted_at", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column("deleted_by_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(
            op.f("fk_recordings_deleted_by_id_users"),
            "users",
            ["deleted_by_id"],
            ["id"],
            ondelete="SET NULL",
        )
    if sqlite:
        _foreign_keys(True)
    op.execute("UPDATE recordings SET analysed_sha256 = video_sha256 WHERE status = 'done'")
    _soft_delete_live_duplicates()
    op.create_index(
        "uq_recordings_live_video",
        "recordings",
        ["video_sha256"],
        unique=True,
        sqlite_where=sa.text(LIVE),
        postgresql_where=sa.text(LIVE),
    )


def downgrade() -> None:
    sqlite = _sqlite()
    op.drop_index("uq_recordings_live_video", table_name="recordings")
    if sqlite:
        _foreign_keys(False)
    # batch mode does not reflect AUTOINCREMENT, so a recreated table is a plain one again
    with op.batch_alter_table("recordings", recreate="always" if sqlite else "auto") as batch:
        batch.drop_constraint(op.f("fk_recordings_deleted_by_id_users"), type_="foreignkey")
        batch.drop_column("deleted_by_id")
        batch.drop_column("deleted_at")
        batch.drop_column("analysed_sha256")
    if sqlite:
        for table in NEVER_REUSED:
            with op.batch_alter_table(table, recreate="always"):
                pass
        _foreign_keys(True)
