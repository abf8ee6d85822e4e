"""Admin: healthy subjects + their uploads, reference versions (build, inspect, activate,
re-score), the audit log, /healthz."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from app.models import HealthySubject, Recording, ReferenceSet, Score
from worker import jobs


@pytest.fixture()
def no_queue(monkeypatch: pytest.MonkeyPatch) -> dict[str, list[int]]:
    from app.services import jobs as web_jobs

    sent: dict[str, list[int]] = {"analysis": [], "build": [], "rescore": []}

    def analysis(session: Any, *, recording: Recording) -> str:
        sent["analysis"].append(recording.id)
        return "t"

    monkeypatch.setattr(web_jobs, "enqueue_analysis", analysis)
    monkeypatch.setattr(
        web_jobs,
        "enqueue_reference_build",
        lambda *, reference_set_id: sent["build"].append(reference_set_id),
    )
    monkeypatch.setattr(
        web_jobs,
        "enqueue_rescore",
        lambda *, reference_set_id: sent["rescore"].append(reference_set_id),
    )
    return sent


def test_healthy_subject_and_upload(
    auth: Any, client: Any, db: Any, blank_clip: Path, no_queue: dict[str, list[int]]
) -> None:
    token = auth.login("admin")
    r = client.post(
        "/admin/healthy", data={"code": "HS-01", "age": "34", "sex": "female", "csrf_token": token}
    )
    assert r.status_code == 303
    subj = db.scalar(select(HealthySubject).where(HealthySubject.code == "HS-01"))
    r = client.post(
        f"/admin/healthy/{subj.id}/recordings?hand=right&side=dominant",
        content=blank_clip.read_bytes(),
        headers={"X-CSRF-Token": token},
    )
    assert r.status_code == 201, r.text
    rec = db.get(Recording, r.json()["id"])
    assert rec.healthy_subject_id == subj.id and rec.visit_id is None
    assert no_queue["analysis"] == [rec.id]
    assert "HS-01" in client.get("/admin/healthy").text


def test_reference_lifecycle(
    auth: Any,
    client: Any,
    db: Any,
    tmp_path: Path,
    no_queue: dict[str, list[int]],
    active_reference: Any,
) -> None:
    from app.services.demo import add_synthetic_healthy, add_synthetic_patient

    token = auth.login("admin")
    add_synthetic_patient(
        db,
        code="SYN-A",
        condition="wrist_flexion",
        severities=[0.6],
        out_dir=tmp_path / "p",
        seed=4,
        duration_s=12.0,
    )
    ids = add_synthetic_healthy(db, out_dir=tmp_path / "h", subjects=3, seed=21, duration_s=12.0)
    db.commit()
    page = client.get("/admin/references").text
    assert all(f'value="{i}"' in page for i in ids)
    r = client.post(
        "/admin/references", data={"recording_id": [str(i) for i in ids], "csrf_token": token}
    )
    assert r.status_code == 303
    ref_id = no_queue["build"][0]
    assert "building" in client.get(f"/admin/references/{ref_id}").text
    assert jobs.run_reference_build(ref_id) == "ready"  # what the worker runs
    page = client.get(f"/admin/references/{ref_id}").text
    assert "ev-plot" in page and "healthy-scores-plot" in page and "umap-plot" in page
    assert "SYNTHETIC" in page
    r = client.post(f"/admin/references/{ref_id}/activate", data={"csrf_token": token})
    assert r.status_code == 303
    db.expire_all()
    assert db.get(ReferenceSet, ref_id).status == "active"
    assert db.get(ReferenceSet, active_reference.id).status == "retired"
    assert no_queue["rescore"] == [ref_id]  # activating queues the re-score
    r = client.post(f"/admin/references/{ref_id}/rescore", data={"csrf_token": token})
    assert no_queue["rescore"] == [ref_id, ref_id]
    for rid in jobs.scorable_recording_ids():  # what bbt.rescore_reference fans out
        jobs.run_scoring(rid, ref_id)
    versions = {s.reference_version for s in db.scalars(select(Score))}
    new_version = db.get(ReferenceSet, ref_id).version
    assert versions == {"R-SYN-TEST", new_version}  # each score keeps the version it used
    audit = client.get("/admin/audit").text
    for action in ("build", "activate", "rescore"):
        assert f"<td>{action}</td>" in audit


def test_reference_needs_two_subjects(
    auth: Any, client: Any, db: Any, tmp_path: Path, no_queue: dict[str, list[int]]
) -> None:
    from app.services.demo import add_synthetic_healthy

    token = auth.login("admin")
    ids = add_synthetic_healthy(db, out_dir=tmp_path, subjects=1, seed=2, duration_s=8.0)
    db.commit()
    r = client.post(
        "/admin/references",
        data={"recording_id": [str(ids[0])], "csrf_token": token},
        follow_redirects=True,
    )
    assert "at least two healthy subjects" in r.text
    assert no_queue["build"] == []


def test_healthz_shape(client: Any) -> None:
    body = client.get("/healthz").json()
    assert set(body) == {"status", "db", "broker", "workers"}
    assert body["db"]["ok"] and body["broker"]["ok"]
    assert "count" in body["workers"]


def test_demo_clinic(web_env: dict[str, str], db: Any, auth: Any, client: Any) -> None:
    from app.models import Patient, Visit
    from app.services.demo import load_demo

    result = load_demo(db, healthy_subjects=3, duration_s=10.0)
    db.commit()
    assert result.patients == ["SYN-P01", "SYN-P02"] and result.recordings == 12
    patients = list(db.scalars(select(Patient)))
    assert len(patients) == 2 and all(p.synthetic for p in patients)
    assert db.query(Visit).count() == 6
    assert db.query(Score).count() == 12
    auth.login()
    assert client.get("/patients").text.count("SYNTHETIC") >= 2
    report = client.get(f"/patients/{patients[0].id}/report").text
    assert "SYNTHETIC" in report and result.reference_version in report
    with pytest.raises(ValueError, match="already loaded"):
        load_demo(db, healthy_subjects=3, duration_s=10.0)
