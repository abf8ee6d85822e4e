"""Request dependencies as ``Annotated`` aliases: routes take SessionDep, CurrentUser, AdminUser,
and the row a path names (PatientDep, VisitDep, RecordingDep, ...), already checked: 404 when it
does not exist, 403 when this user may not see it.

An entity dependency takes the user dependency it needs itself, so the login (or admin) check
always runs before the lookup: an anonymous visitor is sent to the login page, never told
whether a row exists. Ids in paths are whole numbers in ``1..MAX_ID`` (a larger one is a 404,
never a database overflow).

The user comes from the server-side login the cookie names (``app/services/sessions.py``); a
user whose password is one-time may only change it or log out (``PasswordChangeRequiredError``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, TypeVar

from fastapi import Depends, HTTPException, Path, Request
from sqlalchemy.orm import Session
from starlette.datastructures import FormData

from app.config import Settings, get_settings
from app.db import get_sessionmaker
from app.models import CameraSetup, HealthySubject, Patient, Recording, ReferenceSet, User, Visit
from app.security import (
    CSRF_FIELD,
    CSRF_HEADER,
    SAFE_METHODS,
    client_address,
    csrf_ok,
    session_token,
)
from app.services import sessions

T = TypeVar("T")
MAX_ID = 2**31 - 1  # the INTEGER columns' range
Id = Annotated[int, Path(ge=1, le=MAX_ID)]


class LoginRequiredError(Exception):
    """Raised for an anonymous request; pages redirect to /login, the API answers 401."""


class PasswordChangeRequiredError(Exception):
    """The user logged in with a one-time password: pages redirect to /account/password."""


def get_session(request: Request) -> Iterator[Session]:
    """A session for this request; audit events it records carry the client's address."""
    session = get_sessionmaker()()
    session.info["client_address"] = client_address(request)
    try:
        yield session
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_account_user(request: Request, session: SessionDep, settings: SettingsDep) -> User:
    """The logged-in user, even one who still has to change a one-time password."""
    token = session_token(request)
    user = sessions.resolve(session, token=token, settings=settings) if token else None
    if user is None:
        request.session.clear()
        raise LoginRequiredError()
    if session.dirty:
        session.commit()  # the login's last-seen time
    request.state.user = user
    return user


AccountUser = Annotated[User, Depends(get_account_user)]


def get_current_user(user: AccountUser) -> User:
    if user.must_change_password:
        raise PasswordChangeRequiredError()
    return user


CurrentUser = Annotated[User, Depends(get_current_user)]


def get_admin_user(user: CurrentUser) -> User:
    if not user.is_admin:
        raise HTTPException(status_code=403, detail="Admins only.")
    return user


AdminUser = Annotated[User, Depends(get_admin_user)]


def _row(session: Session, model: type[T], ident: int, what: str) -> T:
    row = session.get(model, ident)
    if row is None:
        raise HTTPException(404, f"No such {what}.")
    return row


def patient_or_404(session: SessionDep, user: CurrentUser, patient_id: Id) -> Patient:
    return _row(session, Patient, patient_id, "patient")


def visit_or_404(session: SessionDep, user: CurrentUser, visit_id: Id) -> Visit:
    return _row(session, Visit, visit_id, "visit")


def recording_or_404(session: SessionDep, user: CurrentUser, recording_id: Id) -> Recording:
    """Any user's patient recordings; a healthy subject's recordings are admin-only (403)."""
    rec = _row(session, Recording, recording_id, "recording")
    if rec.healthy_subject_id is not None and not user.is_admin:
        raise HTTPException(403, "Healthy reference recordings are for admins.")
    return rec


def healthy_subject_or_404(session: SessionDep, admin: AdminUser, subject_id: Id) -> HealthySubject:
    return _row(session, HealthySubject, subject_id, "healthy subject")


def reference_or_404(session: SessionDep, admin: AdminUser, reference_id: Id) -> ReferenceSet:
    return _row(session, ReferenceSet, reference_id, "reference version")


def user_or_404(session: SessionDep, admin: AdminUser, user_id: Id) -> User:
    """Another account, as an admin manages it."""
    return _row(session, User, user_id, "user")


def camera_setup_or_404(session: SessionDep, admin: AdminUser, setup_id: Id) -> CameraSetup:
    return _row(session, CameraSetup, setup_id, "camera setup")


PatientDep = Annotated[Patient, Depends(patient_or_404)]
VisitDep = Annotated[Visit, Depends(visit_or_404)]
RecordingDep = Annotated[Recording, Depends(recording_or_404)]
HealthySubjectDep = Annotated[HealthySubject, Depends(healthy_subject_or_404)]
ReferenceSetDep = Annotated[ReferenceSet, Depends(reference_or_404)]
ManagedUser = Annotated[User, Depends(user_or_404)]
CameraSetupDep = Annotated[CameraSetup, Depends(camera_setup_or_404)]


async def form_data(request: Request) -> FormData:
    """The url-encoded form (parsed once per request; ``csrf_protect`` may have read it).
    ``app.guards`` has already refused one with a NUL character."""
    return await request.form()


FormDep = Annotated[FormData, Depends(form_data)]


async def csrf_protect(request: Request) -> None:
    """On every state-changing request: the session's token, from the header or the form.

    Streamed uploads send it as the ``X-CSRF-Token`` header, so their body is never parsed here;
    url-encoded forms carry a hidden ``csrf_token`` field. Never from the query string (URLs
    end up in logs, history and Referer headers). The Origin check is ``app.guards``'.
    """
    if request.method in SAFE_METHODS:
        return
    supplied = request.headers.get(CSRF_HEADER)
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
