"""App factory: wiring only (middleware, routers, static files, error pages)."""

from __future__ import annotations

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.middleware.sessions import SessionMiddleware

from app.assets import ensure_plotly
from app.config import Settings, get_settings
from app.deps import LoginRequiredError, PasswordChangeRequiredError
from app.guards import RequestGuardMiddleware
from app.headers import SecurityHeadersMiddleware
from app.routes import (
    admin,
    auth,
    calibration,
    health,
    norms,
    patients,
    people,
    recordings,
    reports,
)
from app.routes import capture as capture_routes
from app.security import HasherBusyError, restrict_file_modes, signing_key
from app.templating import STATIC_DIR, render
from app.timing import ServerTimingMiddleware

PASSWORD_PAGE = "/account/password"


def _wants_json(request: Request) -> bool:
    return request.url.path.startswith("/api/") or "application/json" in request.headers.get(
        "accept", ""
    )


def _error(request: Request, status: int, detail: str, **headers: str) -> Response:
    if _wants_json(request):
        return JSONResponse({"detail": detail}, status_code=status, headers=headers)
    response = render(request, "error.html", {"status": status, "detail": detail},
                      status_code=status)  # fmt: skip
    response.headers.update(headers)
    return response


def create_app(settings: Settings | None = None) -> FastAPI:
    s = settings or get_settings()
    restrict_file_modes(s)  # before the first folder or file is made
    s.ensure_dirs()
    restrict_file_modes(s)  # the folders just made
    ensure_plotly()
    app = FastAPI(title="BBT Vision", docs_url=None, redoc_url=None, openapi_url=None)
    app.add_middleware(
        SessionMiddleware,
        secret_key=signing_key(s),
        session_cookie="bbt_session",
        max_age=s.session_max_age_s,
        same_site="lax",
        https_only=s.secure_cookies,
    )
    app.add_middleware(RequestGuardMiddleware, trusted_origins=s.trusted_origins)
    app.add_middleware(SecurityHeadersMiddleware, hsts=s.secure_cookies)
    app.add_middleware(ServerTimingMiddleware)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    for module in (health, auth, patients, recordings, calibration, people, reports, admin, norms):
        app.include_router(module.router)
    app.include_router(capture_routes.router)

    @app.exception_handler(LoginRequiredError)
    async def _login_required(request: Request, _exc: LoginRequiredError) -> Response:
        if _wants_json(request) or request.method != "GET":
            return JSONResponse({"detail": "Log in first."}, status_code=401)
        return RedirectResponse(f"/login?next={request.url.path}", status_code=303)

    @app.exception_handler(PasswordChangeRequiredError)
    async def _password_change(request: Request, _exc: PasswordChangeRequiredError) -> Response:
        if _wants_json(request) or request.method != "GET":
            return _error(request, 403, "Change your one-time password first.")
        return RedirectResponse(PASSWORD_PAGE, status_code=303)

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException) -> Response:
        return _error(request, exc.status_code, str(exc.detail), **(exc.headers or {}))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> Response:
        """A path that names no row (``/patients/99999999999999999999``) is a 404; a bad query
        value a 422 naming the parameter (never echoing the value)."""
        errors = exc.errors()
        if any(e.get("loc", ("",))[0] == "path" for e in errors):
            return _error(request, 404, "No such page.")
        names = sorted({str(e["loc"][-1]) for e in errors if e.get("loc")})
        return _error(request, 422, f"Invalid value for: {', '.join(names) or 'the request'}.")

    @app.exception_handler(HasherBusyError)
    async def _busy(request: Request, _exc: HasherBusyError) -> Response:
        return _error(request, 503, "Too many logins at once; try again in a few seconds.",
                      **{"Retry-After": "5"})  # fmt: skip

    return app
