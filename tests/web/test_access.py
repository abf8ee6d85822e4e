"""The access matrix: every route × anonymous / therapist / admin.

Every route of every router is listed here with who may use it; a route added without a line
here fails ``test_every_route_is_in_the_matrix``.
"""

from __future__ import annotations

from typing import Any

import pytest

from app.routes import admin, auth, calibration, health, patients, recordings, reports

from .conftest import csrf

PUBLIC, LOGIN, ADMIN = "public", "login", "admin"
# (method, path template, who)
MATRIX = [
    ("GET", "/healthz", PUBLIC),
    ("GET", "/login", PUBLIC),
    ("POST", "/login", PUBLIC),
    ("GET", "/", LOGIN),
    ("POST", "/logout", LOGIN),
    ("GET", "/patients", LOGIN),
    ("GET", "/patients/new", LOGIN),
    ("POST", "/patients", LOGIN),
    ("GET", "/patients/{patient_id}", LOGIN),
    ("GET", "/patients/{patient_id}/edit", LOGIN),
    ("POST", "/patients/{patient_id}", LOGIN),
    ("POST", "/patients/{patient_id}/visits", LOGIN),
    ("GET", "/patients/{patient_id}/report", LOGIN),
    ("GET", "/visits/{visit_id}", LOGIN),
    ("POST", "/visits/{visit_id}", LOGIN),
    ("POST", "/visits/{visit_id}/recordings", LOGIN),
    ("GET", "/recordings/{recording_id}", LOGIN),
    ("GET", "/api/recordings/{recording_id}/status", LOGIN),
    ("POST", "/recordings/{recording_id}/retry", LOGIN),
    ("POST", "/recordings/{recording_id}/delete", LOGIN),
    ("GET", "/recordings/{recording_id}/files/{name}", LOGIN),
    ("GET", "/recordings/{recording_id}/overlays/{name}", LOGIN),
    ("GET", "/recordings/{recording_id}/calibration/frame.jpg", LOGIN),
    ("POST", "/recordings/{recording_id}/calibration", LOGIN),
    ("POST", "/recordings/{recording_id}/camera-setup", LOGIN),
    ("GET", "/camera-setups", LOGIN),
    ("POST", "/camera-setups/{setup_id}/delete", ADMIN),
    ("GET", "/admin/users", ADMIN),
    ("POST", "/admin/users", ADMIN),
    ("POST", "/admin/users/{user_id}/active", ADMIN),
    ("GET", "/admin/audit", ADMIN),
    ("GET", "/admin/healthy", ADMIN),
    ("POST", "/admin/healthy", ADMIN),
    ("GET", "/admin/healthy/{subject_id}", ADMIN),
    ("POST", "/admin/healthy/{subject_id}/recordings", ADMIN),
    ("GET", "/admin/references", ADMIN),
    ("POST", "/admin/references", ADMIN),
    ("GET", "/admin/references/{reference_id}", ADMIN),
    ("POST", "/admin/references/{reference_id}/activate", ADMIN),
    ("POST", "/admin/references/{reference_id}/rescore", ADMIN),
]
ROLES = ("anonymous", "therapist", "admin")


def test_every_route_is_in_the_matrix() -> None:
    declared = set()
    for module in (admin, auth, calibration, health, patients, recordings, reports):
        for route in module.router.routes:
            for method in getattr(route, "methods", set()) - {"HEAD"}:
                declared.add((method, route.path))  # type: ignore[attr-defined]
    assert declared == {(m, p) for m, p, _ in MATRIX}


@pytest.fixture()
def world(factory: Any, db: Any) -> dict[str, int]:
    patient = factory("patient")
    visit = factory("visit", patient=patient)
    rec = factory("recording", visit=visit, status="failed", error_reason="x")
    subject = factory("healthy")
    from app.models import CameraSetup, ReferenceSet, User
    from app.security import hash_password

    setup = CameraSetup(name="Room 1", pitch_deg=20.0, roll_deg=0.0, method="corners",
                        confidence=1.0)  # fmt: skip
    ref = ReferenceSet(version="R-test", status="ready")
    other = User(email="other@clinic.test", password_hash=hash_password("whatever1"))
    db.add_all([ref, other, setup])
    db.commit()
    return {
        "patient_id": patient.id,
        "visit_id": visit.id,
        "recording_id": rec.id,
        "subject_id": subject.id,
        "reference_id": ref.id,
        "user_id": other.id,
        "name": "angles.csv",
        "setup_id": setup.id,
    }


@pytest.mark.parametrize("role", ROLES)
@pytest.mark.parametrize(("method", "path", "who"), MATRIX, ids=[f"{m} {p}" for m, p, _ in MATRIX])
def test_access(
    role: str,
    method: str,
    path: str,
    who: str,
    auth: Any,
    client: Any,
    world: dict[str, int],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from app.services import jobs

    monkeypatch.setattr(jobs, "enqueue_analysis", lambda *a, **k: "t")
    monkeypatch.setattr(jobs, "enqueue_reference_build", lambda **k: None)
    monkeypatch.setattr(jobs, "enqueue_rescore", lambda **k: None)
    monkeypatch.setattr(jobs, "enqueue_scoring", lambda **k: None)
    token = auth.login(role) if role != "anonymous" else csrf(client)
    url = path.format(**world)
    if method == "GET":
        r = client.get(url)
    else:
        r = client.post(url, data={"csrf_token": token}, headers={"X-CSRF-Token": token})
    allowed = (
        who == PUBLIC
        or (who == LOGIN and role != "anonymous")
        or (who == ADMIN and role == "admin")
    )
    if allowed:
        assert r.status_code not in (401, 403), (r.status_code, r.text[:200])
        if not (method == "GET" and r.status_code == 303):
            assert r.status_code < 500, r.text[:300]
    elif role == "anonymous":
        assert r.status_code in (401, 303), r.status_code
        if r.status_code == 303:
            assert r.headers["location"].startswith("/login")
    else:
        assert r.status_code == 403, (r.status_code, r.text[:200])


def test_anonymous_pages_show_no_patient_data(client: Any, world: dict[str, int], db: Any) -> None:
    from app.models import Patient

    code = db.get(Patient, world["patient_id"]).code
    for url in ("/patients", f"/patients/{world['patient_id']}", "/patients/1/report"):
        r = client.get(url)
        assert code not in r.text
