"""Bad input and headers: huge ids and NUL characters answered 4xx (PostgreSQL and SQLite),
no statement parameters in logs, security headers on every response, CSRF never from the query
string, cross-origin POSTs refused, private file modes; the audit log's search, addresses and
before/after values."""

from __future__ import annotations

import logging
import os
import re
import stat
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select, text
from starlette.testclient import TestClient

from app.models import AuditEvent, Patient

from .devapp import add_user, dev_client, dev_env, login, page_token

__all__ = ["dev_client", "dev_env"]  # fixtures
HUGE = "99999999999999999999"
ID_RE = re.compile(r"\{(\w+_id)\}")


def _id_routes(app: Any) -> list[tuple[str, str]]:
    """Every (method, path) of the app with an integer id in its path."""
    found = set()
    todo = list(app.routes)
    while todo:
        route = todo.pop()
        included = getattr(route, "original_router", None)  # an included router
        todo.extend(included.routes if included is not None else ())
        path = getattr(route, "path", "") or ""
        for method in getattr(route, "methods", None) or ():
            if method != "HEAD" and ID_RE.search(path):
                found.add((method, path))
    return sorted(found)


def _fill(path: str, value: str) -> str:
    return ID_RE.sub(value, path).replace("{name}", "angles.csv")


def _hit_every_id_route(client: TestClient, token: str) -> list[tuple[str, str, int]]:
    bad = []
    routes = _id_routes(client.app)
    assert len(routes) > 20
    for method, path in routes:
        for value in (HUGE, "0", "-1", "1e3", str(2**31)):
            url = _fill(path, value)
            if method == "GET":
                r = client.get(url)
            else:
                r = client.post(url, data={"csrf_token": token}, headers={"X-CSRF-Token": token})
            if r.status_code not in (404, 422):
                bad.append((method, url, r.status_code))
    return bad


def test_huge_ids_are_404_on_postgresql(auth: Any, client: TestClient) -> None:
    token = auth.login("admin")
    assert _hit_every_id_route(client, token) == []
    r = client.get(f"/patients/{HUGE}", headers={"Accept": "application/json"})
    assert r.status_code == 404 and r.json() == {"detail": "No such page."}


def test_huge_ids_are_404_on_sqlite(dev_client: TestClient) -> None:
    add_user("admin")
    assert login(dev_client, "admin@clinic.test").status_code == 303
    assert _hit_every_id_route(dev_client, page_token(dev_client)) == []


@pytest.mark.parametrize(
    "query", [f"page={HUGE}", "page=0", "page=x", "q=" + "a" * 500], ids=["huge", "0", "x", "long"]
)
def test_bad_query_values_are_422(auth: Any, client: TestClient, query: str) -> None:
    auth.login("admin")
    for path in ("/patients", "/admin/audit"):
        r = client.get(f"{path}?{query}")
        assert r.status_code in (200, 422), (path, query, r.status_code)
        if "page" in query:
            assert r.status_code == 422 and "Invalid value for: page" in r.text


def test_nul_bytes_are_400_with_a_message(
    auth: Any, client: TestClient, db: Any, caplog: Any
) -> None:
    token = auth.login("therapist")
    caplog.set_level(logging.INFO)
    r = client.get("/recordings/1/overlays/x%00.png")
    assert r.status_code == 400 and "NUL" in r.text
    assert client.get("/patients?q=a%00b").status_code == 400
    r = client.post("/patients", data={"code": "NUL\x00CODE", "notes": "x", "csrf_token": token})
    assert r.status_code == 400 and "NUL character" in r.text
    json_headers = {"Content-Type": "application/json", "X-CSRF-Token": token}
    r = client.post("/patients", content=b'{"code": "a\\u0000"}', headers=json_headers)
    assert r.status_code == 400
    r = client.post("/patients", files={"code": (None, "a\x00b")}, data={"csrf_token": token})
    assert r.status_code == 400
    client.cookies.clear()
    r = client.post("/login", data={"email": "x\x00@clinic.test", "password": "p",
                                    "csrf_token": "t"})  # fmt: skip
    assert r.status_code == 400
    assert db.scalar(select(Patient)) is None
    assert "NUL" not in caplog.text and "CODE" not in caplog.text


def test_large_form_is_413(auth: Any, client: TestClient) -> None:
    token = auth.login("therapist")
    r = client.post(
        "/patients", data={"code": "BIG", "notes": "x" * (2 << 20), "csrf_token": token}
    )
    assert r.status_code == 413


def test_statement_parameters_never_logged(db: Any, caplog: Any) -> None:
    from app.db import get_engine

    assert get_engine().hide_parameters
    caplog.set_level(logging.INFO, logger="sqlalchemy")
    with pytest.raises(Exception) as info:  # any database error
        db.execute(
            text("INSERT INTO audit_events (action, object_type, detail, at) "
                 "VALUES (:a, 'patient', :d, now())"),
            {"a": "x" * 40, "d": "SECRET-PATIENT-DETAIL"},
        )  # fmt: skip
    db.rollback()
    assert "SECRET-PATIENT-DETAIL" not in str(info.value)
    assert "SECRET-PATIENT-DETAIL" not in caplog.text


# ---- headers -------------------------------------------------------------------------------


def _check_headers(r: Any, *, static: bool = False) -> None:
    csp = r.headers["content-security-policy"]
    assert "'unsafe-inline'" not in csp
    assert "frame-ancestors 'none'" in csp and "script-src 'self'" in csp
    assert "default-src 'self'" in csp and "object-src 'none'" in csp
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["referrer-policy"] == "same-origin"
    if not static:
        assert r.headers["cache-control"] == "no-store"


def test_security_headers_on_every_page(
    auth: Any, client: TestClient, factory: Any, db: Any
) -> None:
    auth.login("admin")
    visit = factory("visit")
    for path in ("/login", "/patients", "/patients/new", f"/patients/{visit.patient_id}",
                 f"/patients/{visit.patient_id}/edit", f"/patients/{visit.patient_id}/report",
                 f"/visits/{visit.id}", "/camera-setups", "/admin/users", "/admin/audit",
                 "/admin/healthy", "/admin/references", "/healthz", "/patients/999",
                 "/account/password"):  # fmt: skip
        r = client.get(path)
        _check_headers(r)
        assert "strict-transport-security" not in r.headers
    r = client.get("/static/app.js")
    _check_headers(r, static=True)
    assert "no-store" not in r.headers.get("cache-control", "")
    _check_headers(client.get("/recordings/1/overlays/x%00.png"))  # refusals too
    _check_headers(client.post("/patients", data={}, headers={"Origin": "https://evil.test"}))


def test_production_forces_secure_cookies_and_hsts(db: Any) -> None:
    from app.config import get_settings
    from app.main import create_app

    prod = get_settings().model_copy(update={"environment": "production", "cookie_secure": False})
    with TestClient(create_app(prod), base_url="https://testserver") as c:
        r = c.get("/login")
        assert "secure" in r.headers["set-cookie"].lower()
        assert r.headers["strict-transport-security"].startswith("max-age=")


def test_templates_have_no_inline_script_or_handlers() -> None:
    """The CSP blocks inline code: behaviour lives in static/*.js (data-confirm, data-width)."""
    # owned by the recordings work; to move onsubmit= to data-confirm= and style= to data-width=
    pending: set[str] = set()
    root = Path(__file__).resolve().parents[2] / "templates"
    inline = re.compile(r"<script(?![^>]*\bsrc=)[^>]*>|\son[a-z]+\s*=|\sstyle\s*=", re.I)
    offenders = {
        p.name: inline.findall(p.read_text())
        for p in root.glob("*.html")
        if p.name not in pending and inline.search(p.read_text())
    }
    assert offenders == {}


def test_csrf_token_not_accepted_from_query_string(auth: Any, client: TestClient, db: Any) -> None:
    token = auth.login("therapist")
    r = client.post(f"/patients?csrf_token={token}", data={"code": "Q-1"})
    assert r.status_code == 403
    r = client.post("/visits/1/recordings?hand=right&csrf_token=" + token, content=b"x")
    assert r.status_code == 403
    assert db.scalar(select(Patient)) is None


@pytest.mark.parametrize(
    ("origin", "status"),
    [("https://evil.example", 403), ("null", 403), ("http://testserver.evil", 403),
     ("http://testserver", 303), (None, 303)],
)  # fmt: skip
def test_cross_origin_posts_refused(
    auth: Any, client: TestClient, origin: str | None, status: int
) -> None:
    token = auth.login("therapist")
    headers = {"Origin": origin} if origin else {}
    r = client.post("/patients", data={"code": "O-1", "csrf_token": token}, headers=headers)
    assert r.status_code == status


# ---- file modes ----------------------------------------------------------------------------


def test_var_and_media_files_are_private(upload: Any, blank_clip: Path, db: Any) -> None:
    from app.config import get_settings
    from app.models import Recording
    from app.storage import media_path

    s = get_settings()
    old = os.umask(0o022)
    os.umask(old)
    assert old == 0o077  # set by create_app
    for folder in (s.var_dir, s.media_root):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    r = upload(blank_clip)
    assert r.status_code == 201, r.text
    rec = db.get(Recording, r.json()["id"])
    video = media_path(rec.video_path)
    assert stat.S_IMODE(video.stat().st_mode) == 0o600
    assert stat.S_IMODE(video.parent.stat().st_mode) == 0o700


# ---- the audit log -------------------------------------------------------------------------


def test_audit_records_address_failed_email_and_changes(
    auth: Any, client: TestClient, db: Any, factory: Any, caplog: Any
) -> None:
    caplog.set_level(logging.INFO)
    client.post("/login", data={"email": "Mallory@Evil.test", "password": "guess-guess",
                                "csrf_token": page_token(client, "/login")})  # fmt: skip
    token = auth.login("admin")
    p = factory("patient", code="AUD-1", diagnosis="stroke")
    assert client.get(f"/patients/{p.id}/edit").status_code == 200
    r = client.post(f"/patients/{p.id}", data={"code": "AUD-1", "diagnosis": "TBI",
                                               "csrf_token": token})  # fmt: skip
    assert r.status_code == 303
    visit = factory("visit", patient=p)
    client.post(f"/visits/{visit.id}", data={"date": "2026-05-06", "fma_ue": "30",
                                             "csrf_token": token})  # fmt: skip
    events = list(db.scalars(select(AuditEvent).order_by(AuditEvent.id)))
    assert all(e.address == "testclient" for e in events)
    failed = next(e for e in events if e.action == "login_failed")
    assert failed.detail == "Mallory@Evil.test"
    assert any(e.action == "view_edit" and e.object_id == p.id for e in events)
    update = next(e for e in events if e.action == "update" and e.object_type == "patient")
    assert update.changes == {"before": {"diagnosis": "stroke"}, "after": {"diagnosis": "TBI"}}
    vupdate = next(e for e in events if e.action == "update" and e.object_type == "visit")
    assert vupdate.changes["after"] == {"date": "2026-05-06", "fma_ue": 30}
    assert "stroke" not in caplog.text and "TBI" not in caplog.text  # logs name ids only
    # search
    page = client.get("/admin/audit?action=update&object_type=patient").text
    assert page.count("<td>update</td>") == 1 and "stroke" in page and "TBI" in page
    page = client.get("/admin/audit?user=mallory").text
    assert "Mallory@Evil.test" in page and "<td>login</td>" not in page
    page = client.get(f"/admin/audit?object_type=patient&object_id={p.id}").text
    assert "<td>view_edit</td>" in page and "<td>login_failed</td>" not in page
    page = client.get("/admin/audit?user=admin@clinic&action=login").text
    assert page.count("<td>login</td>") == 1


def test_camera_setup_delete_keeps_before_values(auth: Any, client: TestClient, db: Any) -> None:
    from app.models import CameraSetup

    token = auth.login("admin")
    setup = CameraSetup(name="Room 9", pitch_deg=21.5, roll_deg=0.5, method="corners",
                        confidence=0.9)  # fmt: skip
    db.add(setup)
    db.commit()
    r = client.post(f"/camera-setups/{setup.id}/delete", data={"csrf_token": token})
    assert r.status_code == 303
    event = db.scalar(select(AuditEvent).where(AuditEvent.action == "delete"))
    assert event.changes["before"]["name"] == "Room 9"
    assert event.changes["before"]["pitch_deg"] == 21.5
