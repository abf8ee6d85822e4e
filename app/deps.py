"""Request dependencies as ``Annotated`` aliases: routes take SessionDep, CurrentUser, AdminUser."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy.orm import Session

from app.config import Settings, get_settings
from app.db import get_sessionmaker
from app.models import User
from app.security import CSRF_FIELD, CSRF_HEADER, SAFE_METHODS, csrf_ok


class LoginRequiredError(Exception):
    """Raised for an anonymous request; pages redirect to /login, the API answers 401."""


def get_session() -> Iterator[Session]:
    session = get_sessionmaker()()
    try:
        yield session
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_current_user(request: Request, session: SessionDep) -> User:
    uid = request.session.get("uid")
    user = session.get(User, uid) if isinstance(uid, int) else None
    if user is None or not user.is_active:
        request.session.clear()
        raise LoginRequiredError()
    request.state.user = user
    return user


CurrentUser = Annotated[User, Depends(get_current_user)]


def get_admin_user(user: CurrentUser) -> User:
    if not user.is_admin:
        raise HTTPException(status_code=403, detail="Admins only.")
    return user


AdminUser = Annotated[User, Depends(get_admin_user)]


async def csrf_protect(request: Request) -> None:
    """On every state-changing request: the session's token, from the header or the form.

    Streamed uploads send it as the ``X-CSRF-Token`` header (or ``?csrf_token=``), so the body
    is never parsed here; url-encoded forms carry a hidden ``csrf_token`` field.
    """
    if request.method in SAFE_METHODS:
        return
    supplied = request.headers.get(CSRF_HEADER) or request.query_params.get(CSRF_FIELD)
    ctype = request.headers.get("content-type", "")
    if not supplied and ctype.startswith("application/x-www-form-urlencoded"):
        form = await request.form()
        value = form.get(CSRF_FIELD)
        supplied = value if isinstance(value, str) else None
    if not csrf_ok(request, supplied):
        raise HTTPException(
            status_code=403,
            detail="The form expired or was not sent by this site; reload the page and try again.",
        )


CsrfDep = Depends(csrf_protect)
