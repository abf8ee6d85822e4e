"""Server-side logins: one ``user_sessions`` row per login, revocable.

The cookie holds a random token; the table holds its SHA-256, so a copy of the database gives
no usable cookie. A login is valid while it is not revoked, was used within the idle timeout
(``session_idle_s``) and is younger than the absolute lifetime (``session_max_age_s``), and its
user is active. Logout revokes one; a password change or disabling the account revokes all of a
user's (re-enabling revives none).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import secrets

from sqlalchemy import delete, or_, select, update
from sqlalchemy.orm import Session

from app.config import Settings
from app.models import User, UserSession, utcnow

TOUCH_EVERY = dt.timedelta(seconds=60)  # last_seen_at is written at most once a minute


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def _aware(value: dt.datetime) -> dt.datetime:
    """SQLite returns naive datetimes; every stored time is UTC."""
    return value if value.tzinfo else value.replace(tzinfo=dt.UTC)


def start(session: Session, *, user: User, address: str | None) -> str:
    """A new login for ``user``; returns the token for the cookie (added, not committed)."""
    token = secrets.token_urlsafe(32)
    now = utcnow()
    session.add(
        UserSession(
            token_hash=_digest(token),
            user_id=user.id,
            created_at=now,
            last_seen_at=now,
            address=(address or "")[:64] or None,
        )
    )
    return token


def resolve(session: Session, *, token: str, settings: Settings) -> User | None:
    """The active user of a live login, touching its last-seen time; else None."""
    row = session.scalar(select(UserSession).where(UserSession.token_hash == _digest(token)))
    if row is None or row.revoked_at is not None:
        return None
    now = utcnow()
    seen = _aware(row.last_seen_at)
    if now - seen > dt.timedelta(seconds=settings.session_idle_s) or now - _aware(
        row.created_at
    ) > dt.timedelta(seconds=settings.session_max_age_s):
        return None
    user = session.get(User, row.user_id)
    if user is None or not user.is_active:
        return None
    if now - seen > TOUCH_EVERY:
        row.last_seen_at = now
    return user


def revoke(session: Session, *, token: str) -> None:
    session.execute(
        update(UserSession)
        .where(UserSession.token_hash == _digest(token), UserSession.revoked_at.is_(None))
        .values(revoked_at=utcnow())
    )


def revoke_all(session: Session, *, user_id: int) -> int:
    """End every login of a user; returns how many were live."""
    result = session.execute(
        update(UserSession)
        .where(UserSession.user_id == user_id, UserSession.revoked_at.is_(None))
        .values(revoked_at=utcnow())
    )
    return int(getattr(result, "rowcount", 0) or 0)


def live_count(session: Session, *, user_id: int) -> int:
    rows = session.scalars(
        select(UserSession.id).where(
            UserSession.user_id == user_id, UserSession.revoked_at.is_(None)
        )
    )
    return len(list(rows))


def prune(session: Session, *, settings: Settings) -> None:
    """Forget logins that ended more than a lifetime ago (called on each new login)."""
    cutoff = utcnow() - dt.timedelta(seconds=settings.session_max_age_s)
    session.execute(
        delete(UserSession).where(
            or_(UserSession.created_at < cutoff, UserSession.revoked_at < cutoff)
        )
    )
