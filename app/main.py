"""App factory: wiring only (middleware, routers, static files, error pages)."""

from __future__ import annotations

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.middleware.sessions import SessionMiddleware

from app.assets import ensure_plotly
from app.config import Settings, get_settings
from app.deps import LoginRequiredError
from app.routes import admin, auth, calibration, health, patients, recordings, reports
from app.templating import STATIC_DIR, render
from app.timing import ServerTimingMiddleware


def _wants_json(request: Request) -> bool:
    return request.url.path.startswith("/api/") or "application/json" in request.headers.get(
        "accept", ""
    )


def create_app(settings: Settings | None = None) -> FastAPI:
    s = settings or get_settings()
    s.ensure_dirs()
    ensure_plotly()
    app = FastAPI(title="BBT Vision", docs_url=None, redoc_url=None, openapi_url=None)
    app.add_middleware(
        SessionMiddleware,
        secret_key=s.secret_key,
        session_cookie="bbt_session",
        max_age=s.session_max_age_s,
        same_site="lax",
        https_only=s.cookie_secure,
    )
    app.add_middleware(ServerTimingMiddleware)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    for module in (health, auth, patients, recordings, calibration, reports, admin):
        app.include_router(module.router)

    @app.exception_handler(LoginRequiredError)
    async def _login_required(request: Request, _exc: LoginRequiredError) -> Response:
        if _wants_json(request) or request.method != "GET":
            return JSONResponse({"detail": "Log in first."}, status_code=401)
        return RedirectResponse(f"/login?next={request.url.path}", status_code=303)

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException) -> Response:
        if _wants_json(request):
            return JSONResponse({"detail": exc.detail}, status_code=exc.status_code)
        return render(request, "error.html", {"status": exc.status_code, "detail": exc.detail},
                      status_code=exc.status_code)  # fmt: skip

    return app
