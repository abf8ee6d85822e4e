"""Activity records about accounts: logins (server-side sessions), failed logins (throttling)
and the audit log. Kept apart from the clinical data model in ``app.models``, which re-exports
them."""

from __future__ import annotations

import datetime as dt
from typing import TYPE_CHECKING, Any

from sqlalchemy import ForeignKey, Index, String, func
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.models_base import Base, utcnow

if TYPE_CHECKING:
    from app.models import User


class UserSession(Base):
    """One login (app/services/sessions.py): the signed cookie carries a random token whose
    SHA-256 is ``token_hash``; checked on every request, ended by logout, a password change,
    disabling the account, the idle timeout or the absolute lifetime."""

    __tablename__ = "user_sessions"
    id: Mapped[int] = mapped_column(primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    last_seen_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[dt.datetime | None]
    address: Mapped[str | None] = mapped_column(String(64))
    user: Mapped[User] = relationship()


class LoginFailure(Base):
    """A failed login, counted per e-mail and per client address (app/services/logins.py)."""

    __tablename__ = "login_failures"
    id: Mapped[int] = mapped_column(primary_key=True)
    email: Mapped[str] = mapped_column(String(254), index=True)
    address: Mapped[str] = mapped_column(String(64), index=True)
    at: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)


class AuditEvent(Base):
    """Who did what to which object, from which address. ``detail`` is a short note (ids, a file
    name, the e-mail a failed login tried); ``changes`` holds before/after values of edits and
    deletes ({"before": {...}, "after": {...}}): the audit table is the one place for them,
    server logs name ids only."""

    __tablename__ = "audit_events"
    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    action: Mapped[str] = mapped_column(String(32), index=True)
    object_type: Mapped[str] = mapped_column(String(32))
    object_id: Mapped[int | None]
    detail: Mapped[str | None] = mapped_column(String(500))
    address: Mapped[str | None] = mapped_column(String(64))
    changes: Mapped[dict[str, Any] | None]
    at: Mapped[dt.datetime] = mapped_column(default=utcnow, server_default=func.now(), index=True)
    user: Mapped[User | None] = relationship()
    __table_args__ = (Index("ix_audit_events_object", "object_type", "object_id"),)
