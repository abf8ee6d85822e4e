"""Failed-login throttling, per account (e-mail) and per client address.

Kept in the database (``login_failures``), not in process memory, so the limits hold across
several web processes and restarts. Over ``login_window_s`` (15 min) an e-mail gets
``login_max_failures_account`` (5) failures and an address ``login_max_failures_address`` (20);
past either, logins are answered 429 with Retry-After until the oldest failure in the window
ages out, before any password is hashed. A successful login clears its e-mail's failures (not
its address's, so one valid account cannot reset the address limit). The e-mail is counted
whether or not such an account exists, so the answer tells nothing about which do.
"""

from __future__ import annotations

import datetime as dt
import math

from sqlalchemy import ColumnElement, delete, func, select
from sqlalchemy.orm import Session

from app.config import Settings
from app.models import LoginFailure, utcnow


def _key(email: str) -> str:
    return email.strip().lower()[:254]


def _wait(session: Session, where: ColumnElement[bool], limit: int, since: dt.datetime,
          window: dt.timedelta, now: dt.datetime) -> int:  # fmt: skip
    count, oldest = session.execute(
        select(func.count(LoginFailure.id), func.min(LoginFailure.at)).where(
            where, LoginFailure.at >= since
        )
    ).one()
    if count < limit or oldest is None:
        return 0
    # the (count - limit + 1)-th oldest ageing out opens one more try; the oldest is a bound
    rows = session.scalars(
        select(LoginFailure.at)
        .where(where, LoginFailure.at >= since)
        .order_by(LoginFailure.at)
        .offset(count - limit)
        .limit(1)
    )
    at = next(iter(rows), oldest)
    at = at if at.tzinfo else at.replace(tzinfo=dt.UTC)
    return max(1, math.ceil((at + window - now).total_seconds()))


def retry_after(session: Session, *, email: str, address: str, settings: Settings) -> int:
    """Seconds until a login for ``email`` from ``address`` may be tried again; 0 = now."""
    now = utcnow()
    window = dt.timedelta(seconds=settings.login_window_s)
    since = now - window
    return max(
        _wait(session, LoginFailure.email == _key(email), settings.login_max_failures_account,
              since, window, now),
        _wait(session, LoginFailure.address == address[:64], settings.login_max_failures_address,
              since, window, now),
    )  # fmt: skip


def record_failure(session: Session, *, email: str, address: str, settings: Settings) -> None:
    now = utcnow()
    session.add(LoginFailure(email=_key(email), address=address[:64], at=now))
    cutoff = now - dt.timedelta(seconds=settings.login_window_s)
    session.execute(delete(LoginFailure).where(LoginFailure.at < cutoff))


def reset(session: Session, *, email: str) -> None:
    session.execute(delete(LoginFailure).where(LoginFailure.email == _key(email)))
