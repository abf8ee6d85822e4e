"""Task logic called directly (no broker): analysis, failure + retry, idempotency, scoring."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import pytest

from app.models import Recording, Score
from worker import jobs


def _recording_from(client: Any, auth: Any, factory: Any, clip: Path, monkeypatch: Any) -> int:
    from app.services import jobs as web_jobs

    monkeypatch.setattr(web_jobs, "enqueue_analysis", lambda *a, **k: "t")
    token = auth.login()
    visit = factory("visit")
    r = client.post(
        f"/visits/{visit.id}/recordings?hand=right&side=MI&filename=c.mp4",
        content=clip.read_bytes(),
        headers={"X-CSRF-Token": token},
    )
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_nobody_in_view_fails_with_reason_and_retry(
    client: Any, auth: Any, db: Any, factory: Any, blank_clip: Path, monkeypatch: Any
) -> None:
    rid = _recording_from(client, auth, factory, blank_clip, monkeypatch)
    assert jobs.run_analysis(rid) == "failed"
    db.expire_all()
    rec = db.get(Recording, rid)
    assert rec.status == "failed" and rec.error_code == "no_person"
    page = client.get(f"/recordings/{rid}").text
    assert "No person was found" in page and 'id="retry"' in page
    assert client.get(f"/api/recordings/{rid}/status").json()["error_code"] == "no_person"
    assert not list((jobs.get_settings().media_root / "analyses").glob("*"))  # nothing half-written
    token = client.get("/patients").text.split('name="csrf-token" content="')[1].split('"')[0]
    r = client.post(f"/recordings/{rid}/retry", data={"csrf_token": token})
    assert r.status_code == 303
    db.expire_all()
    assert db.get(Recording, rid).status == "queued" and db.get(Recording, rid).error_reason is None
    assert client.get("/healthz").json()["db"]["ok"]


@pytest.mark.slow
@pytest.mark.media
def test_real_clip_analysed_then_idempotent(
    client: Any,
    auth: Any,
    db: Any,
    factory: Any,
    person_clip: Path,
    monkeypatch: Any,
    active_reference: Any,
) -> None:
    rid = _recording_from(client, auth, factory, person_clip, monkeypatch)
    seen: list[str] = []
    real = jobs.ProgressWriter.__call__

    def spy(self: Any, status: str, stage: str, fraction: float, *, force: bool = False) -> None:
        seen.append(status)
        real(self, status, stage, fraction, force=force)

    monkeypatch.setattr(jobs.ProgressWriter, "__call__", spy)
    assert jobs.run_analysis(rid) == "done"
    assert "pose" in seen and "scoring" in seen
    db.expire_all()
    rec = db.get(Recording, rid)
    assert rec.status == "done" and rec.progress == 1.0 and rec.attempts == 1
    assert rec.angle_series.frames_total > 100 and 0 < rec.angle_series.valid_fraction <= 1
    assert rec.calibration is not None
    page = client.get(f"/recordings/{rid}").text
    assert 'id="valid-fraction"' in page and "angles-plot" in page
    r = client.get(f"/recordings/{rid}/files/angles.csv")
    assert r.status_code == 200 and r.text.startswith("time_s,valid")
    assert client.get(f"/recordings/{rid}/files/summary.json").json()["hand"] == "right"
    assert client.get(f"/recordings/{rid}/files/keypoints.npz").status_code == 404
    assert client.get(f"/recordings/{rid}/files/..%2F..%2Fbbt.sqlite3").status_code == 404
    # run again: a done recording is left alone
    assert jobs.run_analysis(rid) == "done"
    db.expire_all()
    assert db.get(Recording, rid).attempts == 1


def test_scoring_keeps_reference_version(
    db: Any, factory: Any, active_reference: Any, tmp_path: Path, auth: Any, client: Any
) -> None:
    from app.services.demo import add_synthetic_patient

    patient = add_synthetic_patient(
        db,
        code="SYN-T1",
        condition="trunk_compensation",
        severities=[0.8, 0.3],
        out_dir=tmp_path,
        seed=3,
        duration_s=15.0,
        start=dt.date(2026, 1, 5),
    )
    scores = list(db.query(Score).all())
    assert len(scores) == 4
    assert {s.reference_version for s in scores} == {"R-SYN-TEST"}
    mi = sorted((s for s in scores if s.recording.side == "MI"), key=lambda s: s.recording.id)
    assert mi[0].ratio > mi[1].ratio  # the more severe visit scores further from healthy
    assert all(s.umap_path for s in scores)
    # re-scoring replaces, never duplicates
    jobs.run_scoring(mi[0].recording_id, active_reference.id)
    assert db.query(Score).count() == 4
    auth.login()
    page = client.get(f"/patients/{patient.id}/report").text
    for plot in ("score-plot", "blocks-plot", "umap-plot", "dist-plot"):
        assert f'id="{plot}"' in page
    assert "R-SYN-TEST" in page and "SYNTHETIC" in page
    rec_page = client.get(f"/recordings/{mi[0].recording_id}").text
    assert 'id="score-value"' in rec_page and "R-SYN-TEST" in rec_page


def test_reference_build_job(db: Any, factory: Any, tmp_path: Path, monkeypatch: Any) -> None:
    from app.services import references
    from app.services.demo import add_synthetic_healthy

    ids = add_synthetic_healthy(db, out_dir=tmp_path, subjects=3, seed=9, duration_s=12.0)
    ref = references.create_reference_set(db, recording_ids=ids, user=None)
    db.commit()
    assert ref.status == "building" and len(ref.members) == 3
    assert jobs.run_reference_build(ref.id) == "ready"
    db.expire_all()
    ref = db.get(type(ref), ref.id)
    assert ref.baseline_b and ref.n_subjects == 3 and ref.content_hash
    assert ref.explained_variance["ratio"]
    assert jobs.run_reference_build(ref.id) == "ready"  # idempotent
    references.activate(db, reference=ref)
    db.commit()
    assert jobs.active_reference_id() == ref.id


def test_orphans_requeued_and_stale_offers_retry(
    web_env: dict[str, str], db: Any, factory: Any, auth: Any, client: Any
) -> None:
    from app.models import utcnow
    from tests.web.conftest import purge_queues

    purge_queues(web_env)
    rec = factory("recording", status="pose", progress=0.4, video_path="videos/x.mp4")
    assert jobs.requeue_orphans() == [rec.id]
    db.expire_all()
    assert db.get(Recording, rec.id).status == "queued"
    purge_queues(web_env)
    old = factory("recording", status="pose", progress=0.4)
    old.updated_at = utcnow() - dt.timedelta(hours=1)
    db.commit()
    auth.login()
    assert 'id="retry"' in client.get(f"/recordings/{old.id}").text
    assert 'id="retry"' not in client.get(f"/recordings/{rec.id}").text
