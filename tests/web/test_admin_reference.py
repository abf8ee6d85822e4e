"""Admin reference pages on PostgreSQL + Redis: candidates' quality (doubtful ones left out with
the reason), what a version's numbers mean, synthetic references refused for real patients,
activation re-scoring (with the score card saying so until done), ``.bbtref`` import/export."""

from __future__ import annotations

import datetime as dt
import json
import re
from pathlib import Path
from typing import Any

from sqlalchemy import select

from app.models import AuditEvent, Recording, ReferenceSet, Score
from worker import jobs

from .conftest import purge_queues

CHECKBOX = re.compile(r'<input type="checkbox" name="recording_id" value="(\d+)"([^>]*)>')


def make_doubtful(db: Any, recording_id: int) -> None:
    """The issue's case: a marker found at confidence 0.05 (an old summary: no ``trusted``)."""
    rec = db.get(Recording, recording_id)
    rec.calibration.confidence = 0.05
    rec.calibration.details = {"calibrated": True}
    db.commit()


def ticked(page: str) -> dict[int, bool]:
    return {int(i): " checked" in rest for i, rest in CHECKBOX.findall(page)}


def test_build_activate_rescore_flow(
    web_env: dict[str, str], auth: Any, client: Any, db: Any, tmp_path: Path,
    active_reference: Any,
) -> None:  # fmt: skip
    from app.services import jobs as web_jobs
    from app.services.demo import add_synthetic_healthy, add_synthetic_patient
    from worker.tasks import rescore_all_task, score_task

    token = auth.login("admin")
    page = client.get("/admin/references").text
    assert "No analysed healthy recordings yet" in page
    assert re.search(r'<button type="submit" id="build-button"\s+disabled', page)
    assert "at least 2 healthy subjects" in page  # shown before any build is tried

    patient = add_synthetic_patient(db, code="SYN-A", condition="wrist_flexion", severities=[0.6],
                                    out_dir=tmp_path / "p", seed=4, duration_s=12.0)  # fmt: skip
    ids = add_synthetic_healthy(db, out_dir=tmp_path / "h", subjects=4, seed=21, duration_s=22.0)
    db.commit()
    bad = ids[-1]
    make_doubtful(db, bad)
    page = client.get("/admin/references").text
    assert ticked(page) == {i: i != bad for i in ids}
    row = page[page.index(f'id="candidate-{bad}"') :].split("</tr>")[0]
    assert "not trusted" in row and "calibration not trusted" in row and "0.05" in row
    assert "3 subjects ticked" in page and "Only 3 healthy subjects" in page
    assert "paper" in page and "48" in page
    assert "The active reference, R-SYN-TEST, has 4 subjects: leaving any one" in page
    assert not re.search(r'id="build-button"\s+disabled', page)

    r = client.post("/admin/references", data={"recording_id": [str(i) for i, on in
                    ticked(page).items() if on], "csrf_token": token})  # fmt: skip
    assert r.status_code == 303
    ref = db.scalar(select(ReferenceSet).where(ReferenceSet.status == "building"))
    assert jobs.run_reference_build(ref.id) == "ready"  # what the worker runs
    assert sorted(m.recording_id for m in ref.members) == sorted(ids[:-1])
    page = client.get(f"/admin/references/{ref.id}").text
    codes = {db.get(Recording, i).healthy_subject.code for i in ids[:-1]}
    members = page[page.index('id="members"') :]
    assert all(f"<td>{c}</td>" in members for c in codes) and "subject #" not in page
    assert "typical distance, in degrees" in page  # B in words
    assert "nearest healthy frames each frame is compared with" in page and "(default)" in page
    assert "Parameters {}" not in page and "leaving any one subject out moves B" in page
    figs = [json.loads(m) for m in re.findall(r"data-figure='([^']*)'", page)]
    assert len(figs) == 3  # explained variance, healthy scores, healthy UMAP: axes named
    assert all(f["layout"][ax]["title"]["text"] for f in figs for ax in ("xaxis", "yaxis"))
    assert "fraction of finger-angle variance" in page and "UMAP 1 (unitless)" in page

    # activating queues the re-score: the score cards say so until it is done
    purge_queues(web_env)
    r = client.post(f"/admin/references/{ref.id}/activate", data={"csrf_token": token},
                    follow_redirects=True)  # fmt: skip
    assert f"being re-scored against {ref.version}" in r.text
    assert "0 of 2 analysed patient recordings" in r.text and 'http-equiv="refresh"' in r.text
    rec_ids = [rec.id for v in patient.visits for rec in v.recordings]
    card = client.get(f"/recordings/{rec_ids[0]}").text
    assert f"Being re-scored against {ref.version}" in card
    assert "R-SYN-TEST" in card  # the old score stays shown meanwhile
    rescore_all_task(ref.id)  # what the worker runs: the fan-out, then each score
    assert f"Being re-scored against {ref.version}" in client.get(f"/recordings/{rec_ids[0]}").text
    # a job removes its marker as it starts: while the last one runs, there is none left
    web_jobs.clear_markers(db, keys=[web_jobs.score_marker(r, ref.id) for r in rec_ids])
    db.commit()
    assert "Being re-scored" in client.get(f"/recordings/{rec_ids[0]}").text  # activated now
    db.refresh(ref)
    ref.activated_at -= dt.timedelta(minutes=2)
    db.commit()
    assert "Being re-scored" not in client.get(f"/recordings/{rec_ids[0]}").text  # stalled
    for rid in rec_ids:
        score_task(rid, ref.id)
    page = client.get(f"/admin/references/{ref.id}").text
    assert "2 of 2 analysed patient recordings" in page and "all done" in page
    assert 'http-equiv="refresh"' not in page
    card = client.get(f"/recordings/{rec_ids[0]}").text
    assert "Being re-scored" not in card and ref.version in card
    assert {s.reference_set_id for s in db.scalars(select(Score))} == {active_reference.id, ref.id}
    purge_queues(web_env)


def test_ticking_a_doubtful_recording_is_said_and_audited(
    auth: Any, client: Any, db: Any, tmp_path: Path, monkeypatch: Any
) -> None:
    from app.services import jobs as web_jobs
    from app.services.demo import add_synthetic_healthy

    monkeypatch.setattr(web_jobs, "enqueue_reference_build", lambda **_k: None)
    token = auth.login("admin")
    ids = add_synthetic_healthy(db, out_dir=tmp_path, subjects=2, seed=3, duration_s=8.0)
    db.commit()
    r = client.post("/admin/references", data={"recording_id": [str(i) for i in ids],
                    "csrf_token": token}, follow_redirects=True)  # fmt: skip
    assert "Included although in doubt" in r.text and "shorter than 20 s" in r.text
    event = db.scalar(select(AuditEvent).where(AuditEvent.action == "build"))
    assert event.detail.startswith("included although in doubt: #") and "8 s long" in event.detail


def test_synthetic_reference_never_scores_real_patients(
    auth: Any, client: Any, db: Any, factory: Any, synthetic_reference: Path
) -> None:
    from app.services import scores

    token = auth.login("admin")
    ref = ReferenceSet(version="R-SYN-TEST", status="ready", synthetic=True,
                       artifact_path=str(synthetic_reference))  # fmt: skip
    db.add(ref)
    db.commit()
    assert "Activate" in client.get(f"/admin/references/{ref.id}").text  # no real patient yet
    rec = factory("recording", status="done", artifact_dir="analyses/1", side="MI")
    r = client.post(f"/admin/references/{ref.id}/activate", data={"csrf_token": token},
                    follow_redirects=True)  # fmt: skip
    assert "is SYNTHETIC" in r.text and "never scored against a synthetic reference" in r.text
    assert 'id="activate-refused"' in r.text and 'id="activate"' not in r.text
    db.expire_all()
    assert db.get(ReferenceSet, ref.id).status == "ready"
    assert scores.score(db, recording=rec, reference=ref) == "skipped"  # nothing stored
    assert db.scalar(select(Score.id)) is None


def _import(client: Any, token: str, body: bytes, synthetic: bool = False) -> Any:
    q = "?filename=shared.bbtref" + ("&synthetic=1" if synthetic else "")
    headers = {"X-CSRF-Token": token, "Content-Type": "application/octet-stream"}
    return client.post(f"/admin/references/import{q}", content=body, headers=headers)


def test_import_and_export_reference_file(
    auth: Any, client: Any, db: Any, synthetic_reference: Path
) -> None:
    data = synthetic_reference.read_bytes()
    therapist = auth.login("therapist")
    assert _import(client, therapist, data, True).status_code == 403
    client.cookies.clear()
    token = auth.login("admin")
    page = client.get("/admin/references").text
    assert 'id="import-form"' in page and "this is a synthetic reference" in page

    r = _import(client, token, b"PK\x03\x04 not a reference")
    assert r.status_code == 400 and "not a readable BBT Vision reference file" in r.json()["error"]
    tampered = bytearray(data)
    tampered[len(data) // 2] ^= 0xFF
    assert _import(client, token, bytes(tampered)).status_code == 400
    r = _import(client, token, data)  # synthetic, not marked so
    assert r.status_code == 400 and "SYNTHETIC" in r.json()["error"]
    assert db.scalar(select(ReferenceSet.id)) is None

    r = _import(client, token, data, synthetic=True)
    assert r.status_code == 201, r.text
    ref = db.get(ReferenceSet, r.json()["id"])
    assert (ref.version, ref.status, ref.synthetic) == ("R-SYN-TEST", "ready", True)
    assert ref.n_subjects == 4 and ref.baseline_b and ref.content_hash
    page = client.get(r.json()["url"]).text
    assert "Imported from shared.bbtref" in page and "SYNTHETIC" in page
    members = page[page.index('id="members"') :]
    assert all(f"<tr><td>synth-5-00{i}</td>" in members for i in range(4))  # named in the file
    again = _import(client, token, data, synthetic=True)
    assert again.status_code == 400 and "already here, as version R-SYN-TEST" in again.text

    r = client.get(f"/admin/references/{ref.id}/export")
    assert r.status_code == 200 and r.content == data
    assert 'filename="R-SYN-TEST.bbtref"' in r.headers["content-disposition"]
    actions = {e.action: e.detail for e in db.scalars(select(AuditEvent))}
    assert "export" in actions and "shared.bbtref" in (actions["import"] or "")
