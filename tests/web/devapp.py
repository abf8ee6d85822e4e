"""The README's default install as a fixture: development mode, no BBT_SECRET_KEY, a SQLite file
and the embedded broker in a var folder of the test's own. Test modules import ``dev_env``
(and ``dev_client``) from here; the session's PostgreSQL settings come back afterwards."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import PASSWORD, reset_settings

CSRF_RE = re.compile(r'name="csrf-token" content="([^"]+)"')


@pytest.fixture()
def dev_env(web_env: dict[str, str], tmp_path: Path) -> Iterator[Path]:
    """The var folder of a default development install (migrated SQLite, no users)."""
    from app import migrate
    from app.config import get_settings

    var = tmp_path / "var"
    mp = pytest.MonkeyPatch()
    mp.setenv("BBT_ENVIRONMENT", "development")
    mp.delenv("BBT_SECRET_KEY", raising=False)
    mp.setenv("BBT_VAR_DIR", str(var))
    mp.setenv("BBT_DATABASE_URL", "")
    mp.setenv("BBT_BROKER_URL", "")
    reset_settings()
    try:
        assert get_settings().db_url.startswith("sqlite:///")
        get_settings().ensure_dirs()
        migrate.upgrade(get_settings().db_url)
        yield var
    finally:
        reset_settings()
        mp.undo()
        reset_settings()


@pytest.fixture()
def dev_client(dev_env: Path) -> Iterator[Any]:
    from starlette.testclient import TestClient

    from app.main import create_app

    with TestClient(create_app(), follow_redirects=False) as c:
        yield c


def add_user(role: str = "therapist", email: str | None = None) -> Any:
    """A user in the configured database (committed), with the test password."""
    from app.db import session_scope
    from app.services.users import create_user

    with session_scope() as session:
        user = create_user(
            session, email=email or f"{role}@clinic.test", password=PASSWORD, role=role
        )
        session.commit()
        return user


def login(client: Any, email: str, password: str = PASSWORD) -> Any:
    token = CSRF_RE.search(client.get("/login").text)
    assert token
    return client.post(
        "/login", data={"email": email, "password": password, "csrf_token": token.group(1)}
    )


def page_token(client: Any, path: str = "/patients") -> str:
    m = CSRF_RE.search(client.get(path).text)
    assert m, f"no csrf token on {path}"
    return m.group(1)
