"""Log in and out (throttled, server-side sessions), and change one's own password."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import AccountUser, CsrfDep, CurrentUser, FormDep, SessionDep, SettingsDep
from app.schemas import FormError, PasswordChangeForm
from app.security import client_address, first_admin_file, log_in, log_out, session_token
from app.services import audit, logins, sessions, users
from app.services.users import FIRST_ADMIN_EMAIL, UserError, WrongPasswordError
from app.templating import flash, render

router = APIRouter()
WRONG = "Wrong e-mail or password, or the account is disabled."


def _safe_next(target: str | None) -> str:
    if target and target.startswith("/") and not target.startswith(("//", "/\\")):
        return target
    return "/patients"


@router.get("/")
def home(user: CurrentUser) -> RedirectResponse:
    return RedirectResponse("/patients", status_code=303)


@router.get("/login")
def login_page(request: Request, next: str | None = None) -> Response:
    return render(request, "login.html", {"next": _safe_next(next), "error": None})


@router.post("/login", dependencies=[CsrfDep])
def login(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    email: Annotated[str, Form(max_length=1000)],
    password: Annotated[str, Form(max_length=1000)],
    next: Annotated[str, Form(max_length=2000)] = "/patients",
) -> Response:
    address = client_address(request)
    ctx = {"next": _safe_next(next), "email": email[:254]}
    wait = logins.retry_after(session, email=email, address=address, settings=settings)
    if wait:
        audit.record(session, user=None, action="login_throttled", object_type="user",
                     detail=email)  # fmt: skip
        session.commit()
        minutes = max(1, round(wait / 60))
        error = f"Too many failed logins: try again in about {minutes} minute(s)."
        response = render(request, "login.html", {**ctx, "error": error}, status_code=429)
        response.headers["Retry-After"] = str(wait)
        return response
    user = users.find_for_login(session, email=email)
    session.commit()  # no database connection is held while waiting for a hashing slot
    if not users.check_password(user, password):
        logins.record_failure(session, email=email, address=address, settings=settings)
        audit.record(session, user=None, action="login_failed", object_type="user",
                     detail=email)  # fmt: skip
        session.commit()
        return render(request, "login.html", {**ctx, "error": WRONG}, status_code=401)
    assert user is not None
    users.record_login(user)
    session.add(user)
    logins.reset(session, email=email)
    sessions.prune(session, settings=settings)
    token = sessions.start(session, user=user, address=address)
    audit.record(session, user=user, action="login", object_type="user", object_id=user.id)
    session.commit()
    log_in(request, token)
    if user.must_change_password:
        return RedirectResponse("/account/password", status_code=303)
    return RedirectResponse(_safe_next(next), status_code=303)


@router.post("/logout", dependencies=[CsrfDep])
def logout(request: Request, session: SessionDep, user: AccountUser) -> Response:
    token = session_token(request)
    if token:
        sessions.revoke(session, token=token)
    audit.record(session, user=user, action="logout", object_type="user", object_id=user.id)
    session.commit()
    log_out(request)
    return RedirectResponse("/login", status_code=303)


@router.get("/account/password")
def password_page(request: Request, user: AccountUser) -> Response:
    return render(request, "account_password.html", {"error": None})


@router.post("/account/password", dependencies=[CsrfDep])
def password_change(
    request: Request, session: SessionDep, settings: SettingsDep, user: AccountUser, form: FormDep
) -> Response:
    """Every login of the user ends, this one included; a new one starts here. Wrong current
    passwords count as failed logins (the same throttle)."""
    address = client_address(request)
    wait = logins.retry_after(session, email=user.email, address=address, settings=settings)
    if wait:
        error = "Too many wrong passwords: try again later."
        response = render(request, "account_password.html", {"error": error}, status_code=429)
        response.headers["Retry-After"] = str(wait)
        return response
    try:
        data = PasswordChangeForm.parse(form)
        users.change_own_password(
            session, user=user, current=data.current_password, new=data.new_password
        )
    except (FormError, UserError) as exc:
        session.rollback()
        if isinstance(exc, WrongPasswordError):
            logins.record_failure(session, email=user.email, address=address, settings=settings)
            audit.record(session, user=user, action="password_change_failed",
                         object_type="user", object_id=user.id)  # fmt: skip
            session.commit()
        ctx = {"error": str(exc)}
        return render(request, "account_password.html", ctx, status_code=422)
    token = sessions.start(session, user=user, address=address)
    audit.record(session, user=user, action="password_change", object_type="user",
                 object_id=user.id)  # fmt: skip
    session.commit()
    if user.email == FIRST_ADMIN_EMAIL:
        first_admin_file(settings).unlink(missing_ok=True)  # that one-time password is spent
    log_in(request, token)
    flash(request, "Password changed. Other logins of this account have ended.")
    return RedirectResponse("/patients", status_code=303)
