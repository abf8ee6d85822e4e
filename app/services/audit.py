"""The audit log: who uploaded, viewed, changed or deleted what. Ids only, never patient data."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import AuditEvent, User


def record(
    session: Session,
    *,
    user: User | None,
    action: str,
    object_type: str,
    object_id: int | None = None,
    detail: str | None = None,
) -> AuditEvent:
    event = AuditEvent(
        user_id=user.id if user else None,
        action=action,
        object_type=object_type,
        object_id=object_id,
        detail=detail,
    )
    session.add(event)
    return event


def recent(session: Session, *, limit: int = 200, offset: int = 0) -> list[AuditEvent]:
    q = select(AuditEvent).order_by(AuditEvent.id.desc()).limit(limit).offset(offset)
    return list(session.scalars(q))
