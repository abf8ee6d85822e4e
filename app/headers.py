"""Security headers on every response (a pure ASGI middleware).

* ``Content-Security-Policy``: scripts, styles, images and connections from this origin only, no
  inline script or style (pages keep their JavaScript in ``static/``; figures travel as JSON in
  data attributes), no framing (``frame-ancestors 'none'``), forms post here only.
  ``'unsafe-eval'`` stays in ``script-src`` because plotly's WebGL traces (``scattergl``, via
  regl) compile their draw calls with ``Function``; no inline code runs, so injected markup
  still cannot script. Plotly's own stylesheet is ``static/plotly.css`` (``base.html`` marks it
  ``no-inline-styles`` so plotly adds no ``<style>`` element).
* ``X-Content-Type-Options: nosniff``, ``Referrer-Policy: same-origin``, ``X-Frame-Options``,
  ``Cross-Origin-Opener-Policy`` / ``-Resource-Policy``, a ``Permissions-Policy`` that turns off
  what no page uses.
* ``Cache-Control: no-store`` on everything but ``/static/``: pages, JSON and files all may
  show patient data, and must not stay in a shared browser's cache.
* ``Strict-Transport-Security`` when cookies are Secure (``BBT_COOKIE_SECURE``, production).
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

CSP = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self' 'unsafe-eval'",
        "style-src 'self'",
        "img-src 'self' data: blob:",
        "font-src 'self'",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    )
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "X-Frame-Options": "DENY",
    "Cross-Origin-Opener-Policy": "same-origin",
    "Cross-Origin-Resource-Policy": "same-origin",
    "Permissions-Policy": "camera=(), microphone=(), geolocation=(), payment=(), usb=()",
}
# The phone capture page (``/visits/{id}/capture``) needs the camera and the motion sensors.
CAPTURE_PERMISSIONS = "camera=(self), microphone=(), geolocation=(), payment=(), usb=()"
HSTS = "max-age=31536000; includeSubDomains"
STATIC_PREFIX = "/static/"


class SecurityHeadersMiddleware:
    def __init__(self, app: ASGIApp, *, hsts: bool = False) -> None:
        self.app = app
        self.hsts = hsts

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        cacheable = scope["path"].startswith(STATIC_PREFIX)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in HEADERS.items():
                    headers[name] = value
                if scope["path"].endswith("/capture"):
                    headers["Permissions-Policy"] = CAPTURE_PERMISSIONS
                if not cacheable:
                    headers["Cache-Control"] = "no-store"
                    headers["Pragma"] = "no-cache"
                if self.hsts:
                    headers["Strict-Transport-Security"] = HSTS
            await send(message)

        await self.app(scope, receive, send_with_headers)
