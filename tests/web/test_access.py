"""The access matrix: every route × anonymous / therapist / admin.

Every route of every router is listed here with who may use it and what an allowed user gets
(the status and a known string of the page, or where it redirects); a route added without a
line here fails ``test_every_route_is_in_the_matrix``.
"""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass, field
from typing import Any

import pytest

from app.routes import (
    admin,
    auth,
    calibration,
    capture,
    health,
    norms,
    patients,
    people,
    recordings,
    reports,
)

from .conftest import PASSWORD, csrf

PUBLIC, LOGIN, ADMIN = "public", "login", "admin"
NEW_PASSWORD = "a brand new passphrase"
NOT_A_VIDEO = b"this is not a video"


@dataclass(frozen=True)
class Case:
    """A route, who may use it, and what an allowed user gets from it in the ``world``.

    ``shows`` is text of the rendered page, or (for a 303) a regular expression the redirect's
    target must match; both are formatted with the world's values. ``data`` is the form sent
    (the CSRF token is added), ``body`` a raw upload, ``values`` path values over the world's
    (themselves formatted with the world's values).
    """

    method: str
    path: str
    who: str
    status: int
    shows: str
    data: dict[str, str] = field(default_factory=dict)
    body: bytes | None = None
    values: dict[str, str] = field(default_factory=dict)


MATRIX = [
    Case("GET", "/healthz", PUBLIC, 200, '"broker"'),
    Case("GET", "/login", PUBLIC, 200, "Log in"),
    Case("POST", "/login", PUBLIC, 401, "Wrong e-mail or password",
         data={"email": "nobody@clinic.test", "password": "not-the-password"}),
    Case("GET", "/", LOGIN, 303, "/patients"),
    Case("POST", "/logout", LOGIN, 303, "/login"),
    Case("GET", "/account/password", LOGIN, 200, "Change password"),
    Case("POST", "/account/password", LOGIN, 303, "/patients",
         data={"current_password": PASSWORD, "new_password": NEW_PASSWORD,
               "confirm_password": NEW_PASSWORD}),
    Case("GET", "/patients", LOGIN, 200, "{patient_code}"),
    Case("GET", "/patients/new", LOGIN, 200, "New patient"),
    Case("POST", "/patients", LOGIN, 303, r"/patients/\d+", data={"code": "NEW-01"}),
    Case("GET", "/patients/{patient_id}", LOGIN, 200, "Patient {patient_code}"),
    Case("GET", "/patients/{patient_id}/edit", LOGIN, 200, "Edit patient {patient_code}"),
    Case("POST", "/patients/{patient_id}", LOGIN, 303, "/patients/{patient_id}",
         data={"code": "RENAMED-01"}),
    Case("POST", "/patients/{patient_id}/visits", LOGIN, 303, r"/visits/\d+",
         data={"date": "2026-03-04"}),
    Case("GET", "/patients/{patient_id}/report", LOGIN, 200, "Report: {patient_code}"),
    Case("GET", "/patients/{patient_id}/compare", LOGIN, 200, "Compare two visits"),
    Case("GET", "/patients/{patient_id}/report.csv", LOGIN, 200, "visit_date"),
    Case("GET", "/recordings/{recording_id}/angles.mot", LOGIN, 200, "inDegrees=yes"),
    Case("GET", "/favicon.ico", PUBLIC, 200, "<svg"),
    Case("GET", "/visits/{visit_id}", LOGIN, 200, "upload-form"),
    Case("POST", "/visits/{visit_id}", LOGIN, 303, "/visits/{visit_id}",
         data={"date": "2026-03-04"}),
    Case("POST", "/visits/{visit_id}/recordings", LOGIN, 400, '"ok":false', body=NOT_A_VIDEO),
    Case("GET", "/recordings/{recording_id}", LOGIN, 200, "Recording #{recording_id}"),
    Case("GET", "/api/recordings/{recording_id}/status", LOGIN, 200, '"status":"failed"'),
    Case("POST", "/recordings/{recording_id}/retry", LOGIN, 303, "/recordings/{recording_id}"),
    Case("POST", "/recordings/{recording_id}/delete", LOGIN, 303, "/visits/{visit_id}"),
    Case("GET", "/admin/recordings/deleted", ADMIN, 200, "Deleted recordings"),
    Case("POST", "/admin/recordings/{recording_id}/restore", ADMIN, 303, "/recordings/{deleted_id}",
         values={"recording_id": "{deleted_id}"}),
    Case("POST", "/admin/recordings/{recording_id}/purge", ADMIN, 303, "/admin/recordings/deleted",
         values={"recording_id": "{deleted_id}"}),
    Case("GET", "/recordings/{recording_id}/files/{name}", LOGIN, 200, "time_s",
         values={"name": "angles.csv"}),
    Case("GET", "/recordings/{recording_id}/overlays/{name}", LOGIN, 200, "overlay",
         values={"name": "frame_0001.png"}),
    Case("GET", "/recordings/{recording_id}/calibration/frame.jpg", LOGIN, 200, "frame"),
    Case("POST", "/recordings/{recording_id}/calibration", LOGIN, 303,
         "/recordings/{recording_id}#calibration"),
    Case("POST", "/recordings/{recording_id}/camera-setup", LOGIN, 303,
         "/recordings/{recording_id}#calibration"),
    Case("GET", "/camera-setups", LOGIN, 200, "Room 1"),
    Case("POST", "/camera-setups/{setup_id}/delete", ADMIN, 303, "/camera-setups"),
    Case("GET", "/admin/users", ADMIN, 200, "other@clinic.test"),
    Case("POST", "/admin/users", ADMIN, 200, "One-time password",
         data={"email": "new@clinic.test"}),
    Case("POST", "/admin/users/{user_id}/active", ADMIN, 303, "/admin/users",
         data={"active": "0"}),
    Case("POST", "/admin/users/{user_id}/role", ADMIN, 303, "/admin/users",
         data={"role": "admin"}),
    Case("POST", "/admin/users/{user_id}/password", ADMIN, 200, "One-time password"),
    Case("GET", "/admin/audit", ADMIN, 200, "Audit log"),
    Case("GET", "/admin/norms", ADMIN, 200, "No norms loaded"),
    Case("POST", "/admin/norms", ADMIN, 400, "Nothing saved: norms CSV: missing column",
         data={"table": "not,a,table"}),
    Case("GET", "/admin/healthy", ADMIN, 200, "{subject_code}"),
    Case("POST", "/admin/healthy", ADMIN, 303, r"/admin/healthy/\d+", data={"code": "HS-NEW"}),
    Case("GET", "/admin/healthy/{subject_id}", ADMIN, 200, "Healthy subject {subject_code}"),
    Case("POST", "/admin/healthy/{subject_id}/recordings", ADMIN, 400, '"ok":false',
         body=NOT_A_VIDEO),
    Case("GET", "/admin/references", ADMIN, 200, "R-test"),
    Case("POST", "/admin/references", ADMIN, 303, "/admin/references"),
    Case("GET", "/admin/references/{reference_id}", ADMIN, 200, "Reference R-test"),
    Case("POST", "/admin/references/{reference_id}/activate", ADMIN, 303,
         "/admin/references/{reference_id}"),
    Case("POST", "/admin/references/{reference_id}/rescore", ADMIN, 303,
         "/admin/references/{reference_id}"),
    Case("POST", "/admin/references/import", ADMIN, 400, "not a readable BBT Vision reference",
         body=b"not a reference file"),
    Case("GET", "/admin/references/{reference_id}/export", ADMIN, 303,
         "/admin/references/{reference_id}"),
    Case("POST", "/recordings/{recording_id}/calibration/setup", LOGIN, 303,
         "/recordings/{recording_id}#calibration", data={"setup_id": "{setup_id}"}),
    Case("GET", "/recordings/{recording_id}/people/frame.jpg", LOGIN, 404, "no people frame"),
    Case("POST", "/recordings/{recording_id}/person", LOGIN, 409, "current analysis",
         data={"person": "1"}),
    Case("GET", "/visits/{visit_id}/capture", LOGIN, 200, "capture"),
    Case("POST", "/visits/{visit_id}/capture/gravity", LOGIN, 400, "not JSON",
         body=b"not json"),
    Case("POST", "/visits/{visit_id}/capture/recordings", LOGIN, 400, '"ok":false',
         body=NOT_A_VIDEO),
]  # fmt: skip
ROLES = ("anonymous", "therapist", "admin")


def test_every_route_is_in_the_matrix() -> None:
    declared = set()
    for module in (admin, auth, calibration, capture, health, norms, patients, people,
                   recordings, reports):  # fmt: skip
        for route in module.router.routes:
            for method in getattr(route, "methods", set()) - {"HEAD"}:
                declared.add((method, route.path))  # type: ignore[attr-defined]
    assert declared == {(c.method, c.path) for c in MATRIX}


@pytest.fixture()
def world(factory: Any, db: Any) -> dict[str, Any]:
    """One of everything; the recording failed but has an analysis folder to download from."""
    from app.models import CameraSetup, ReferenceSet, User
    from app.security import hash_password
    from app.storage import analysis_dir, stored_path
    from worker.pipeline import artifacts

    patient = factory("patient")
    visit = factory("visit", patient=patient)
    rec = factory("recording", visit=visit, status="failed", error_reason="x")
    long_ago = dt.datetime.now(dt.UTC) - dt.timedelta(days=400)  # past any retention period
    deleted = factory("recording", visit=visit, status="done", deleted_at=long_ago)
    folder = analysis_dir(rec.id)
    (folder / "overlays").mkdir(parents=True)
    (folder / artifacts.ANGLES_CSV).write_text(",".join(artifacts.CSV_COLUMNS) + "\n")
    (folder / "overlays" / "frame_0001.png").write_bytes(b"overlay")
    (folder / artifacts.CALIBRATION_FRAME).write_bytes(b"frame")
    rec.artifact_dir = stored_path(folder)
    subject = factory("healthy")
    setup = CameraSetup(name="Room 1", pitch_deg=20.0, roll_deg=0.0, method="corners",
                        confidence=1.0)  # fmt: skip
    ref = ReferenceSet(version="R-test", status="ready")
    other = User(email="other@clinic.test", password_hash=hash_password("whatever1"))
    db.add_all([ref, other, setup])
    db.commit()
    return {
        "patient_id": patient.id,
        "patient_code": patient.code,
        "visit_id": visit.id,
        "recording_id": rec.id,
        "subject_id": subject.id,
        "subject_code": subject.code,
        "reference_id": ref.id,
        "user_id": other.id,
        "setup_id": setup.id,
        "deleted_id": deleted.id,
    }


@pytest.mark.parametrize("role", ROLES)
@pytest.mark.parametrize("case", MATRIX, ids=[f"{c.method} {c.path}" for c in MATRIX])
def test_access(
    role: str,
    case: Case,
    auth: Any,
    client: Any,
    world: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from app.services import jobs

    monkeypatch.setattr(jobs, "enqueue_analysis", lambda *a, **k: "t")
    monkeypatch.setattr(jobs, "enqueue_reference_build", lambda **k: None)
    monkeypatch.setattr(jobs, "enqueue_rescore", lambda **k: None)
    monkeypatch.setattr(jobs, "enqueue_scoring", lambda **k: None)
    token = auth.login(role) if role != "anonymous" else csrf(client)
    values = {**world, **{k: v.format(**world) for k, v in case.values.items()}}
    url = case.path.format(**values)
    headers = {"X-CSRF-Token": token}
    if case.method == "GET":
        r = client.get(url)
    elif case.body is not None:
        r = client.post(url, content=case.body, headers=headers)
    else:
        r = client.post(url, data={**case.data, "csrf_token": token}, headers=headers)
    allowed = (
        case.who == PUBLIC
        or (case.who == LOGIN and role != "anonymous")
        or (case.who == ADMIN and role == "admin")
    )
    if allowed:
        assert r.status_code == case.status, (r.status_code, r.text[:300])
        expected = case.shows.format(**values)
        if r.status_code == 303:
            assert re.fullmatch(expected, r.headers["location"]), r.headers["location"]
        else:
            assert expected in r.text, r.text[:300]
    elif role == "anonymous":
        assert r.status_code in (401, 303), r.status_code
        if r.status_code == 303:
            assert r.headers["location"].startswith("/login")
    else:
        assert r.status_code == 403, (r.status_code, r.text[:200])


def test_anonymous_pages_show_no_patient_data(client: Any, world: dict[str, Any], db: Any) -> None:
    from app.models import Patient

    code = db.get(Patient, world["patient_id"]).code
    for url in ("/patients", f"/patients/{world['patient_id']}", "/patients/1/report"):
        r = client.get(url)
        assert code not in r.text
