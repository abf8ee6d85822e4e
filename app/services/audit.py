"""The audit log: who logged in (or tried), viewed, changed or deleted what, from where.

Each event has the client address (``session.info["client_address"]``, set for every request
by ``app.deps.get_session``; jobs and commands have none). Edits and deletes keep their
before/after values in ``changes``: the audit table is the one place patient data may be
copied to; server logs name ids only.
"""

from __future__ import annotations

import datetime as dt
import enum
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Select, func, inspect, select
from sqlalchemy.orm import Session, joinedload

from app.models import AuditEvent, User

NEVER_COPIED = frozenset({"password_hash"})


def record(
    session: Session,
    *,
    user: User | None,
    action: str,
    object_type: str,
    object_id: int | None = None,
    detail: str | None = None,
    changes: dict[str, Any] | None = None,
    address: str | None = None,
) -> AuditEvent:
    event = AuditEvent(
        user_id=user.id if user else None,
        action=action[:32],
        object_type=object_type[:32],
        object_id=object_id,
        detail=detail[:500] if detail else None,
        address=(address or session.info.get("client_address") or "")[:64] or None,
        changes=changes or None,
    )
    session.add(event)
    return event


def _plain(value: Any) -> Any:
    if isinstance(value, dt.date | dt.datetime):
        return value.isoformat()
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return str(value)


def snapshot(row: Any) -> dict[str, Any]:
    """A row's column values, JSON-ready (never a password hash)."""
    mapper = inspect(type(row))
    return {
        attr.key: _plain(getattr(row, attr.key))
        for attr in mapper.column_attrs
        if attr.key not in NEVER_COPIED
    }


def diff(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any] | None:
    """``{"before": {...}, "after": {...}}`` over the fields that changed; None if none did."""
    keys = [k for k in after if before.get(k) != after[k]]
    if not keys:
        return None
    return {"before": {k: before.get(k) for k in keys}, "after": {k: after[k] for k in keys}}


def deleted(before: dict[str, Any]) -> dict[str, Any]:
    return {"before": before}


@dataclass(frozen=True)
class Search:
    """Filters of the audit page; blank = any."""

    action: str = ""
    user: str = ""  # part of the e-mail
    object_type: str = ""
    object_id: int | None = None
    address: str = ""

    def apply(self, q: Select[Any]) -> Select[Any]:
        if self.action:
            q = q.where(AuditEvent.action == self.action)
        if self.object_type:
            q = q.where(AuditEvent.object_type == self.object_type)
        if self.object_id is not None:
            q = q.where(AuditEvent.object_id == self.object_id)
        if self.address:
            q = q.where(AuditEvent.address == self.address)
        if self.user:
            like = f"%{self.user.strip().lower()}%"
            q = q.where(
                AuditEvent.user_id.in_(select(User.id).where(User.email.like(like)))
                | (
                    AuditEvent.action.in_(("login_failed", "login_throttled"))
                    & func.lower(AuditEvent.detail).like(like)
                )
            )
        return q


def recent(
    session: Session, *, limit: int = 200, offset: int = 0, search: Search | None = None
) -> list[AuditEvent]:
    q = select(AuditEvent).options(joinedload(AuditEvent.user))
    q = (search or Search()).apply(q)
    q = q.order_by(AuditEvent.id.desc()).limit(limit).offset(offset)
    return list(session.scalars(q))


def known_actions(session: Session) -> list[str]:
    return sorted(session.scalars(select(AuditEvent.action).distinct()))


def known_object_types(session: Session) -> list[str]:
    return sorted(session.scalars(select(AuditEvent.object_type).distinct()))
