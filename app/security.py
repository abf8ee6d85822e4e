"""Password hashing (argon2id, bounded), the session cookie's contents, CSRF tokens, the
signing key, and private file modes.

The signed cookie (Starlette's SessionMiddleware) carries only a random session token (``sid``,
checked against the ``user_sessions`` table on every request: ``app/services/sessions.py``), the
CSRF token and a one-shot flash message; never a user id on its own.
"""

from __future__ import annotations

import hmac
import logging
import os
import secrets
import threading
from functools import lru_cache
from pathlib import Path

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from starlette.requests import Request

from app.config import Settings, get_settings

log = logging.getLogger(__name__)

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
CSRF_FIELD = "csrf_token"
CSRF_HEADER = "x-csrf-token"
SESSION_KEY = "sid"
SECRET_FILE = "secret_key"  # in the var dir: development's signing key, made once
FIRST_ADMIN_FILE = "first-admin-password"  # in the var dir: the first admin's one-time password
HASH_WAIT_S = 30.0


class HasherBusyError(RuntimeError):
    """Too many logins at once: no hashing slot came free in time (answered 503)."""


@lru_cache
def _hasher(time_cost: int, memory_kib: int) -> PasswordHasher:
    return PasswordHasher(time_cost=time_cost, memory_cost=memory_kib)


@lru_cache
def _slots(n: int) -> threading.BoundedSemaphore:
    return threading.BoundedSemaphore(max(1, n))


def hasher() -> PasswordHasher:
    """argon2id with the configured cost (defaults are argon2-cffi's; tests lower them)."""
    s = get_settings()
    return _hasher(s.password_time_cost, s.password_memory_kib)


class _HashSlot:
    """At most ``password_hash_concurrency`` argon2 computations at once in this process: each
    takes ``password_memory_kib`` of memory, and 40 concurrent logins must not take 40 times."""

    def __enter__(self) -> None:
        self._sem = _slots(get_settings().password_hash_concurrency)
        if not self._sem.acquire(timeout=HASH_WAIT_S):
            raise HasherBusyError("too many password checks at once")

    def __exit__(self, *_exc: object) -> None:
        self._sem.release()


def hash_password(password: str) -> str:
    with _HashSlot():
        return hasher().hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    with _HashSlot():
        try:
            return hasher().verify(password_hash, password)
        except (VerificationError, InvalidHashError):
            return False


def new_password() -> str:
    """A one-time password: 16 URL-safe characters (96 random bits)."""
    return secrets.token_urlsafe(12)


# ---- the signed cookie -------------------------------------------------------------------------


def csrf_token(request: Request) -> str:
    """The session's CSRF token, created on first use (templates put it in every form)."""
    token = request.session.get("csrf")
    if not token:
        token = secrets.token_urlsafe(32)
        request.session["csrf"] = token
    return str(token)


def csrf_ok(request: Request, supplied: str | None) -> bool:
    expected = request.session.get("csrf")
    return bool(expected and supplied and hmac.compare_digest(str(expected), supplied))


def session_token(request: Request) -> str | None:
    token = request.session.get(SESSION_KEY)
    return token if isinstance(token, str) and token else None


def log_in(request: Request, token: str) -> None:
    """Start a fresh cookie for the session ``token`` (no fixation: everything else is dropped,
    the CSRF token too)."""
    request.session.clear()
    request.session[SESSION_KEY] = token
    csrf_token(request)


def log_out(request: Request) -> None:
    request.session.clear()


def client_address(request: Request) -> str:
    """The peer's address (uvicorn's ``--proxy-headers`` puts a trusted proxy's client here)."""
    return (request.client.host if request.client else "") or "unknown"


# ---- the signing key and private files ---------------------------------------------------------


def write_private_file(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` readable by this user only (0600), replacing it atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
    return path


def signing_key(settings: Settings) -> str:
    """BBT_SECRET_KEY, or (development) a random key made once per install: ``var/secret_key``,
    mode 0600, reused on every start. The settings refuse to start production without a key."""
    if settings.secret_key:
        return settings.secret_key
    path = settings.var_dir / SECRET_FILE
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        if path.stat().st_mode & 0o077:
            path.chmod(0o600)
        key = path.read_text().strip()
        if len(key) >= 32:
            return key
        log.warning("%s is too short; making a new signing key", path)
        return write_private_file(path, secrets.token_urlsafe(48) + "\n").read_text().strip()
    key = secrets.token_urlsafe(48)
    with os.fdopen(fd, "w") as fh:
        fh.write(key + "\n")
    log.info("made a signing key for this install in %s", path)
    return key


def first_admin_file(settings: Settings) -> Path:
    return settings.var_dir / FIRST_ADMIN_FILE


def restrict_file_modes(settings: Settings) -> None:
    """Files this process creates are private (umask 077: 0600 files, 0700 folders), and the var
    and media folders are closed to other users. Called by the web app, `bbt serve` and workers."""
    os.umask(0o077)
    for folder in (settings.var_dir, settings.media_root):
        try:
            if folder.is_dir() and folder.stat().st_mode & 0o077:
                folder.chmod(0o700)
        except OSError as exc:  # e.g. a mounted volume owned by someone else
            log.warning("cannot restrict %s: %s", folder, exc)
