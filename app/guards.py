"""Refusals at the edge, before routing (a pure ASGI middleware):

* a NUL character in the path, the query string or a form field → 400 with a message
  (PostgreSQL cannot store one, and no text here needs one);
* a state-changing request whose ``Origin`` is not this app's own → 403 (cross-site requests,
  beside the CSRF token; ``BBT_TRUSTED_ORIGINS`` adds a proxy's public origin);
* a form body (url-encoded, multipart or JSON) over ``MAX_FORM_BYTES`` → 413.

Raw uploads (``application/octet-stream``) stream through untouched.
"""

from __future__ import annotations

from urllib.parse import urlsplit

from starlette.datastructures import Headers
from starlette.responses import JSONResponse, PlainTextResponse, Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.security import SAFE_METHODS

MAX_FORM_BYTES = 1024 * 1024
NUL_MESSAGE = "The request contains a NUL character (\\0); remove it and try again."
ORIGIN_MESSAGE = "This request came from another site and was refused."


def _refusal(scope: Scope, status: int, message: str) -> Response:
    headers = Headers(scope=scope)
    if scope["path"].startswith("/api/") or "application/json" in headers.get("accept", ""):
        return JSONResponse({"detail": message}, status_code=status)
    return PlainTextResponse(message, status_code=status)


_NUL_FORMS = {  # how each body type writes a NUL character
    "application/x-www-form-urlencoded": (b"\x00", b"%00"),
    "multipart/form-data": (b"\x00",),
    "application/json": (b"\x00", b"\\u0000"),
}


def _has_nul(data: bytes, ctype: str = "application/x-www-form-urlencoded") -> bool:
    return any(form in data for form in _NUL_FORMS[ctype])


class RequestGuardMiddleware:
    def __init__(self, app: ASGIApp, *, trusted_origins: str = "") -> None:
        self.app = app
        self.trusted = {o.strip().rstrip("/").lower() for o in trusted_origins.split(",") if o}

    def _origin_ok(self, headers: Headers) -> bool:
        origin = headers.get("origin")
        if origin is None:
            return True  # not a browser's cross-origin request; the CSRF token still applies
        origin = origin.strip().rstrip("/").lower()
        if origin in self.trusted:
            return True
        parts = urlsplit(origin)
        host = headers.get("host", "").lower()
        return bool(parts.scheme in ("http", "https") and host and parts.netloc == host)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if "\x00" in scope["path"] or _has_nul(scope.get("query_string", b"")):
            await _refusal(scope, 400, NUL_MESSAGE)(scope, receive, send)
            return
        headers = Headers(scope=scope)
        if scope["method"] not in SAFE_METHODS and not self._origin_ok(headers):
            await _refusal(scope, 403, ORIGIN_MESSAGE)(scope, receive, send)
            return
        ctype = headers.get("content-type", "").split(";")[0].strip().lower()
        if scope["method"] in SAFE_METHODS or ctype not in _NUL_FORMS:
            await self.app(scope, receive, send)
            return
        body = bytearray()
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > MAX_FORM_BYTES:
                await _refusal(scope, 413, "The form is too large.")(scope, receive, send)
                return
        if _has_nul(bytes(body), ctype):
            await _refusal(scope, 400, NUL_MESSAGE)(scope, receive, send)
            return
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)
