"""Passwords: the policy, changing one's own, one-time passwords forced to change (first admin,
made by an admin, reset), the first admin's password kept out of the log, and the last admin."""

from __future__ import annotations

import stat
from typing import Any

import pytest
from sqlalchemy import select
from starlette.testclient import TestClient

from app.models import AuditEvent, User
from app.passwords import PasswordPolicyError, check

from .conftest import PASSWORD
from .devapp import login, page_token

NEW = "a brand new passphrase"


@pytest.mark.parametrize(
    "password",
    ["12345678", "short", "password1234", "qwertyuiop", "1234567890", "iloveyou12", "therapist1"],
)
def test_policy_refuses_short_and_common(password: str) -> None:
    with pytest.raises(PasswordPolicyError):
        check(password, email="therapist@clinic.test")


def test_policy_accepts_a_passphrase() -> None:
    check(PASSWORD, email="therapist@clinic.test")
    check("Tr0ub4dor&3-horse", email="x@clinic.test")


def _change(client: TestClient, current: str, new: str, confirm: str | None = None) -> Any:
    token = page_token(client, "/account/password")
    return client.post("/account/password", data={"current_password": current,
                       "new_password": new, "confirm_password": confirm or new,
                       "csrf_token": token})  # fmt: skip


def test_change_password(auth: Any, client: TestClient, db: Any) -> None:
    auth.login("therapist")
    assert "Change password" in client.get("/account/password").text
    r = _change(client, "not my password", NEW)
    assert r.status_code == 422 and "current password is wrong" in r.text
    r = _change(client, PASSWORD, NEW, "something else entirely")
    assert r.status_code == 422 and "differ" in r.text
    r = _change(client, PASSWORD, "12345678")
    assert r.status_code == 422 and "at least 10 characters" in r.text
    r = _change(client, PASSWORD, "password1234")
    assert r.status_code == 422 and "stronger password" in r.text
    assert _change(client, PASSWORD, NEW).status_code == 303
    client.cookies.clear()
    assert login(client, "therapist@clinic.test").status_code == 401
    assert login(client, "therapist@clinic.test", NEW).status_code == 303
    actions = list(db.scalars(select(AuditEvent.action)))
    assert "password_change" in actions and "password_change_failed" in actions


def _one_time(page: str) -> str:
    import re

    m = re.search(r'id="one-time-password">([^<]+)<', page)
    assert m, page[:500]
    return m.group(1)


def test_admin_made_user_must_change_password_first(auth: Any, client: TestClient, db: Any) -> None:
    token = auth.login("admin")
    r = client.post("/admin/users", data={"email": "new@clinic.test", "csrf_token": token})
    password = _one_time(r.text)
    r = client.post("/admin/users", data={"email": "weak@clinic.test", "password": "12345678",
                                          "csrf_token": token}, follow_redirects=True)  # fmt: skip
    assert "at least 10 characters" in r.text
    assert db.scalar(select(User).where(User.email == "weak@clinic.test")) is None
    with TestClient(client.app, follow_redirects=False) as new:
        r = login(new, "new@clinic.test", password)
        assert r.headers["location"] == "/account/password"
        assert new.get("/patients").headers["location"] == "/account/password"
        assert new.get("/admin/users").status_code == 303
        token = page_token(new, "/account/password")
        assert new.post("/patients", data={"code": "X-1", "csrf_token": token}).status_code == 403
        assert new.get("/api/recordings/1/status").status_code == 403
        assert _change(new, password, NEW).status_code == 303
        assert new.get("/patients").status_code == 200
    db.expire_all()
    assert not db.scalar(select(User).where(User.email == "new@clinic.test")).must_change_password


def test_admin_reset_issues_one_time_password(auth: Any, client: TestClient, db: Any) -> None:
    user = auth.make_user("therapist")
    with TestClient(client.app, follow_redirects=False) as therapist:
        assert login(therapist, user.email).status_code == 303
        token = auth.login("admin")
        r = client.post(f"/admin/users/{user.id}/password", data={"csrf_token": token})
        assert r.status_code == 200
        password = _one_time(r.text)
        assert therapist.get("/patients").status_code == 303  # the reset ended that login
    with TestClient(client.app, follow_redirects=False) as again:
        assert login(again, user.email).status_code == 401  # the old password is gone
        assert login(again, user.email, password).headers["location"] == "/account/password"
    assert password not in " ".join(str(e.detail) for e in db.scalars(select(AuditEvent)))


def test_first_admin_password_goes_to_a_private_file(
    web_env: dict[str, str], db: Any, capsys: Any, client: TestClient
) -> None:
    from pathlib import Path

    from app.commands.serve import bootstrap

    bootstrap()
    out = capsys.readouterr().out
    path = Path(web_env["BBT_VAR_DIR"]) / "first-admin-password"
    password = path.read_text().strip()
    assert password and password not in out and str(path.resolve()) in out
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    admin = db.scalar(select(User).where(User.email == "admin@localhost"))
    assert admin.is_admin and admin.must_change_password
    assert login(client, "admin@localhost", password).headers["location"] == "/account/password"
    assert _change(client, password, NEW).status_code == 303
    assert not path.exists()  # spent


def test_last_admin_cannot_be_disabled_or_demoted(auth: Any, client: TestClient, db: Any) -> None:
    token = auth.login("admin")
    me = db.scalar(select(User).where(User.email == "admin@clinic.test"))
    r = client.post(f"/admin/users/{me.id}/role", data={"role": "therapist", "csrf_token": token},
                    follow_redirects=True)  # fmt: skip
    assert "last active admin" in r.text
    other = auth.make_user("admin", "second@clinic.test")
    r = client.post(f"/admin/users/{other.id}/active", data={"active": "0", "csrf_token": token})
    assert r.status_code == 303
    r = client.post(f"/admin/users/{me.id}/active", data={"active": "0", "csrf_token": token},
                    follow_redirects=True)  # fmt: skip
    assert "cannot disable your own account" in r.text
    r = client.post(f"/admin/users/{me.id}/role", data={"role": "therapist", "csrf_token": token},
                    follow_redirects=True)  # fmt: skip
    assert "last active admin" in r.text  # the other admin is disabled
    db.expire_all()
    assert db.get(User, me.id).is_admin and db.get(User, me.id).is_active
    r = client.post(f"/admin/users/{other.id}/active", data={"active": "1", "csrf_token": token})
    r = client.post(f"/admin/users/{me.id}/role", data={"role": "therapist", "csrf_token": token})
    assert r.status_code == 303
    db.expire_all()
    assert not db.get(User, me.id).is_admin  # two admins: one may step down
    role = db.scalar(select(AuditEvent).where(AuditEvent.action == "role"))
    assert role.changes == {"before": {"role": "admin"}, "after": {"role": "therapist"}}
