"""Signing key and server-side sessions: a cookie forged with the public development key gets
nothing; a saved cookie replayed after logout, a password change, or disable + enable gets the
login page; idle and absolute timeouts end a login."""

from __future__ import annotations

import base64
import datetime as dt
import json
import stat
from pathlib import Path
from typing import Any

import pytest
from itsdangerous import TimestampSigner
from sqlalchemy import select, update
from starlette.testclient import TestClient

from app.config import DEFAULT_SECRET, Settings
from app.models import Patient, User, UserSession

from .conftest import PASSWORD
from .devapp import add_user, dev_client, dev_env, login, page_token

__all__ = ["dev_client", "dev_env"]  # fixtures
COOKIE = "bbt_session"


def _forge(payload: dict[str, Any], key: str) -> str:
    data = base64.b64encode(json.dumps(payload).encode())
    return TimestampSigner(key).sign(data).decode()


def _replay(app: Any, cookie: str) -> TestClient:
    return TestClient(app, follow_redirects=False, cookies={COOKIE: cookie})


def _to_login(r: Any) -> bool:
    return r.status_code in (303, 401) and (
        r.status_code == 401 or r.headers["location"].startswith("/login")
    )


# ---- the signing key ---------------------------------------------------------------------------


def test_forged_cookie_on_default_install_gets_no_admin_page(
    dev_client: TestClient, dev_env: Path
) -> None:
    admin = add_user("admin")
    forged = _forge({"uid": admin.id}, DEFAULT_SECRET)
    with _replay(dev_client.app, forged) as c:
        r = c.get("/admin/users")
        assert _to_login(r), r.status_code
    key_file = dev_env / "secret_key"
    key = key_file.read_text().strip()
    assert len(key) >= 32 and key != DEFAULT_SECRET
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    # even signed with the install's own key, a user id alone is no login
    with _replay(dev_client.app, _forge({"uid": admin.id}, key)) as c:
        assert _to_login(c.get("/admin/users"))


def test_install_key_is_made_once_and_reused(dev_env: Path) -> None:
    from app.config import get_settings
    from app.security import signing_key

    first = signing_key(get_settings())
    assert signing_key(get_settings()) == first
    assert (dev_env / "secret_key").read_text().strip() == first


def test_production_refuses_to_start_without_a_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("BBT_SECRET_KEY", raising=False)
    for key in ("", DEFAULT_SECRET, "short"):
        with pytest.raises(ValueError, match="BBT_SECRET_KEY"):
            Settings(_env_file=None, environment="production", secret_key=key)  # type: ignore[call-arg]
    dev = Settings(_env_file=None, environment="development", secret_key=DEFAULT_SECRET)  # type: ignore[call-arg]
    assert dev.secret_key == ""  # the public default is never used as a key
    prod = Settings(_env_file=None, environment="production", secret_key="k" * 40)  # type: ignore[call-arg]
    assert prod.secure_cookies


# ---- revocable sessions ------------------------------------------------------------------------


def test_cookie_replayed_after_logout_gets_login_page(
    auth: Any, client: TestClient, db: Any
) -> None:
    token = auth.login("therapist")
    saved = client.cookies[COOKIE]
    assert client.post("/logout", data={"csrf_token": token}).status_code == 303
    with _replay(client.app, saved) as c:
        assert _to_login(c.get("/patients"))
        r = c.post("/patients", data={"code": "REPLAY-1", "csrf_token": token})
        assert r.status_code in (401, 403)
    assert db.scalar(select(Patient).where(Patient.code == "REPLAY-1")) is None
    row = db.scalar(select(UserSession))
    assert row is not None and row.revoked_at is not None
    assert saved not in {row.token_hash}  # the table holds a digest, not the token


def test_password_change_ends_other_sessions(auth: Any, client: TestClient, db: Any) -> None:
    auth.login("therapist")
    saved = client.cookies[COOKIE]
    with TestClient(client.app, follow_redirects=False) as other:
        assert login(other, "therapist@clinic.test").status_code == 303
        token = page_token(other, "/account/password")
        new = "another long passphrase"
        form = {"current_password": PASSWORD, "new_password": new, "confirm_password": new}
        r = other.post("/account/password", data={**form, "csrf_token": token})
        assert r.status_code == 303, r.text
        assert other.get("/patients").status_code == 200  # this one starts afresh
    with _replay(client.app, saved) as c:
        assert _to_login(c.get("/patients"))


def test_disable_then_enable_does_not_revive_cookies(
    auth: Any, client: TestClient, db: Any
) -> None:
    auth.login("therapist")
    saved = client.cookies[COOKIE]
    therapist = db.scalar(select(User).where(User.email == "therapist@clinic.test"))
    auth.make_user("admin")
    with TestClient(client.app, follow_redirects=False) as admin:
        assert login(admin, "admin@clinic.test").status_code == 303
        token = page_token(admin, "/admin/users")
        for active in ("0", "1"):
            r = admin.post(f"/admin/users/{therapist.id}/active",
                           data={"active": active, "csrf_token": token})  # fmt: skip
            assert r.status_code == 303
    db.expire_all()
    assert db.get(User, therapist.id).is_active
    with _replay(client.app, saved) as c:
        assert _to_login(c.get("/patients"))
    assert login(client, "therapist@clinic.test").status_code == 303  # a new login works


@pytest.mark.parametrize(
    ("field", "hours"), [("last_seen_at", 9), ("created_at", 13)], ids=["idle", "lifetime"]
)
def test_idle_and_absolute_timeouts(
    auth: Any, client: TestClient, db: Any, field: str, hours: int
) -> None:
    auth.login("therapist")
    assert client.get("/patients").status_code == 200
    past = dt.datetime.now(dt.UTC) - dt.timedelta(hours=hours)
    db.execute(update(UserSession).values({field: past}))
    db.commit()
    assert _to_login(client.get("/patients"))


def test_each_request_checks_the_session_row(auth: Any, client: TestClient, db: Any) -> None:
    auth.login("therapist")
    db.execute(update(UserSession).values(revoked_at=dt.datetime.now(dt.UTC)))
    db.commit()
    assert _to_login(client.get("/patients"))
