"""Log in/out, CSRF, disabled users, the first admin, `bbt create-user`, the audit log.

Sessions, throttling, passwords and headers have their own files (test_sessions, test_throttle,
test_passwords, test_hardening)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select

from app.models import AuditEvent, User

from .conftest import PASSWORD, csrf


def test_login_logout(auth: Any, client: Any) -> None:
    token = auth.login("therapist")
    assert client.get("/patients").status_code == 200
    r = client.post("/logout", data={"csrf_token": token})
    assert r.status_code == 303
    assert client.get("/patients").headers["location"].startswith("/login")


def test_wrong_password(auth: Any, client: Any) -> None:
    user = auth.make_user("therapist")
    r = client.post(
        "/login", data={"email": user.email, "password": "nope-nope", "csrf_token": csrf(client)}
    )
    assert r.status_code == 401
    assert "Wrong e-mail or password" in r.text


def test_password_is_hashed_with_argon2(auth: Any, db: Any) -> None:
    user = auth.make_user("admin")
    assert user.password_hash.startswith("$argon2")
    assert PASSWORD not in user.password_hash


def test_login_needs_csrf(auth: Any, client: Any) -> None:
    user = auth.make_user("therapist")
    client.get("/login")
    r = client.post("/login", data={"email": user.email, "password": PASSWORD})
    assert r.status_code == 403


def test_state_change_without_csrf_refused(auth: Any, client: Any, db: Any) -> None:
    auth.login("therapist")
    r = client.post("/patients", data={"code": "P1"})
    assert r.status_code == 403
    r = client.post("/patients", data={"code": "P1", "csrf_token": "forged"})
    assert r.status_code == 403
    r = client.post("/visits/1/recordings?hand=right", content=b"x" * 10)
    assert r.status_code == 403


def test_disabled_user_is_logged_out(auth: Any, client: Any, db: Any) -> None:
    auth.login("therapist")
    user = db.scalar(select(User).where(User.email == "therapist@clinic.test"))
    user.is_active = False
    db.commit()
    assert client.get("/patients").status_code == 303
    r = client.post(
        "/login", data={"email": user.email, "password": PASSWORD, "csrf_token": csrf(client)}
    )
    assert r.status_code == 401


def test_admin_creates_and_disables_users(auth: Any, client: Any, db: Any) -> None:
    token = auth.login("admin")
    r = client.post(
        "/admin/users", data={"email": "New@Clinic.test", "role": "therapist", "csrf_token": token}
    )
    assert r.status_code == 200
    assert "One-time password" in r.text
    new = db.scalar(select(User).where(User.email == "new@clinic.test"))
    assert new is not None and new.role == "therapist"
    r = client.post(f"/admin/users/{new.id}/active", data={"active": "0", "csrf_token": token})
    assert r.status_code == 303
    db.expire_all()
    assert not db.get(User, new.id).is_active
    actions = set(db.scalars(select(AuditEvent.action)))
    assert {"login", "create", "disable"} <= actions


def test_first_start_admin(db: Any) -> None:
    from app.services.users import authenticate, ensure_first_admin

    password = ensure_first_admin(db)
    db.commit()
    assert password
    assert ensure_first_admin(db) is None
    admin = authenticate(db, email="admin@localhost", password=password)
    assert admin is not None and admin.must_change_password


def test_create_user_command(web_env: dict[str, str], db: Any, capsys: Any) -> None:
    from app.cli import main

    assert main(["create-user", "cli@clinic.test", "--role", "admin"]) == 0
    out = capsys.readouterr().out
    assert "one-time password:" in out
    user = db.scalar(select(User).where(User.email == "cli@clinic.test"))
    assert user is not None and user.is_admin and user.must_change_password
    assert main(["create-user", "cli@clinic.test"]) == 2  # already exists


def test_no_patient_data_in_audit_or_logs(auth: Any, client: Any, db: Any, caplog: Any) -> None:
    token = auth.login("therapist")
    client.post(
        "/patients", data={"code": "SECRET-CODE-42", "diagnosis": "stroke", "csrf_token": token}
    )
    details = " ".join(str(e.detail) for e in db.scalars(select(AuditEvent)))
    assert "SECRET-CODE-42" not in details
    assert "SECRET-CODE-42" not in caplog.text
