"""Log in and out."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import CsrfDep, CurrentUser, SessionDep
from app.security import log_in, log_out
from app.services import audit, users
from app.templating import render

router = APIRouter()


def _safe_next(target: str | None) -> str:
    if target and target.startswith("/") and not target.startswith("//"):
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
    email: Annotated[str, Form()],
    password: Annotated[str, Form()],
    next: Annotated[str, Form()] = "/patients",
) -> Response:
    user = users.authenticate(session, email=email, password=password)
    if user is None:
        audit.record(session, user=None, action="login_failed", object_type="user")
        session.commit()
        return render(
            request,
            "login.html",
            {
                "next": _safe_next(next),
                "error": "Wrong e-mail or password, or the account is disabled.",
            },
            status_code=401,
        )
    audit.record(session, user=user, action="login", object_type="user", object_id=user.id)
    session.commit()
    log_in(request, user.id)
    return RedirectResponse(_safe_next(next), status_code=303)


@router.post("/logout", dependencies=[CsrfDep])
def logout(request: Request, session: SessionDep, user: CurrentUser) -> Response:
    audit.record(session, user=user, action="logout", object_type="user", object_id=user.id)
    session.commit()
    log_out(request)
    return RedirectResponse("/login", status_code=303)
