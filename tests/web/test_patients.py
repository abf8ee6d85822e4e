"""Patients (list, search, create, edit) and visits."""

from __future__ import annotations

from typing import Any

from app.models import Patient, Visit


def test_create_edit_search(auth: Any, client: Any, db: Any) -> None:
    token = auth.login()
    r = client.post(
        "/patients",
        data={
            "code": "BBT-001",
            "birth_year": "1955",
            "sex": "female",
            "dominant_hand": "right",
            "affected_side": "left",
            "diagnosis": "ischaemic stroke",
            "csrf_token": token,
        },
    )
    assert r.status_code == 303
    pid = int(r.headers["location"].rsplit("/", 1)[1])
    client.post("/patients", data={"code": "BBT-002", "diagnosis": "TBI", "csrf_token": token})
    r = client.post(
        f"/patients/{pid}",
        data={
            "code": "BBT-001",
            "birth_year": "1956",
            "diagnosis": "ischaemic stroke",
            "csrf_token": token,
        },
    )
    assert r.status_code == 303
    db.expire_all()
    assert db.get(Patient, pid).birth_year == 1956
    page = client.get("/patients?q=stroke").text
    assert "BBT-001" in page and "BBT-002" not in page
    page = client.get("/patients?q=bbt-00").text
    assert "BBT-001" in page and "BBT-002" in page


def test_validation_messages(auth: Any, client: Any) -> None:
    token = auth.login()
    r = client.post("/patients", data={"code": "", "csrf_token": token})
    assert r.status_code == 422 and "code is required" in r.text
    r = client.post("/patients", data={"code": "X", "birth_year": "18", "csrf_token": token})
    assert r.status_code == 422 and "Birth year" in r.text
    client.post("/patients", data={"code": "DUP", "csrf_token": token})
    r = client.post("/patients", data={"code": "DUP", "csrf_token": token})
    assert r.status_code == 422 and "already has this code" in r.text


def test_visits(auth: Any, client: Any, db: Any, factory: Any) -> None:
    token = auth.login()
    p = factory("patient")
    r = client.post(
        f"/patients/{p.id}/visits", data={"date": "2026-11-02", "fma_ue": "40", "csrf_token": token}
    )
    assert r.status_code == 303
    vid = int(r.headers["location"].rsplit("/", 1)[1])
    assert db.get(Visit, vid).fma_ue == 40
    page = client.get(f"/visits/{vid}")
    assert page.status_code == 200 and "upload-form" in page.text
    r = client.post(
        f"/visits/{vid}",
        data={"date": "2026-11-03", "fma_ue": "99", "csrf_token": token},
        follow_redirects=True,
    )
    assert "FMA-UE must be between 0 and 66" in r.text
    assert "2026-11-02" in client.get(f"/patients/{p.id}").text


def test_patient_list_paginates(auth: Any, client: Any, db: Any) -> None:
    auth.login()
    db.add_all([Patient(code=f"Q{i:03d}") for i in range(120)])
    db.commit()
    page = client.get("/patients").text
    assert "120 patients" in page and "page 1 / 3" in page
    assert "Q119" in client.get("/patients?page=3").text
