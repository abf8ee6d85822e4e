"""Job bodies called directly on SQLite (no broker): what an analysis, a score and a reference
build store, failures that lose nothing, idempotency."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

import pytest

from app.config import get_settings
from app.models import Recording, ReferenceSet, Score
from app.services import scores
from worker import jobs


def test_nobody_in_view_fails_with_reason_and_nothing_half_written(
    db: Any, stored_recording: Any, blank_clip: Path
) -> None:
    rec = stored_recording(blank_clip)
    assert jobs.run_analysis(rec.id) == "failed"
    db.expire_all()
    rec = db.get(Recording, rec.id)
    assert rec.status == "failed" and rec.error_code == "no_person"
    assert "No person was found" in rec.error_reason
    assert rec.angle_series is None and rec.artifact_dir is None
    assert not list((get_settings().media_root / "analyses").glob("*"))
    assert (get_settings().media_root / rec.video_path).is_file()  # the upload is kept


@pytest.mark.slow
@pytest.mark.media
def test_real_clip_analysed_then_idempotent(
    db: Any, stored_recording: Any, person_clip: Path, stand_in_reference: Any, monkeypatch: Any
) -> None:
    rec = stored_recording(person_clip)
    seen: list[str] = []
    real = jobs.ProgressWriter.__call__

    def spy(self: Any, status: str, stage: str, fraction: float, *, force: bool = False) -> None:
        seen.append(status)
        real(self, status, stage, fraction, force=force)

    monkeypatch.setattr(jobs.ProgressWriter, "__call__", spy)
    assert jobs.run_analysis(rec.id) == "done"
    assert "pose" in seen and "scoring" in seen
    db.expire_all()
    rec = db.get(Recording, rec.id)
    assert rec.status == "done" and rec.progress == 1.0 and rec.attempts == 1
    assert rec.angle_series.frames_total > 100 and 0 < rec.angle_series.valid_fraction <= 1
    folder = get_settings().media_root / rec.artifact_dir
    stored = json.loads((folder / "summary.json").read_text())["calibration"]
    assert rec.calibration.method == stored["method"] != ""  # the row is the file's
    assert rec.calibration.pitch_deg == stored["pitch_deg"]
    assert rec.calibration.confidence == stored["confidence"]
    assert (folder / "angles.csv").read_text().startswith("time_s,valid")
    assert (folder / "calibration_frame.jpg").is_file()
    assert [s.reference_set_id for s in rec.scores] == [stand_in_reference.id]
    assert jobs.run_analysis(rec.id) == "done"  # a done recording is left alone
    db.expire_all()
    assert db.get(Recording, rec.id).attempts == 1


def test_scoring_keeps_reference_version(
    db: Any, active_reference: Any, tmp_path: Path, auth: Any, client: Any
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
    db.commit()
    rows = list(db.query(Score).all())
    assert len(rows) == 4
    assert {s.reference_version for s in rows} == {"R-SYN-TEST"}
    mi = sorted((s for s in rows if s.recording.side == "MI"), key=lambda s: s.recording.id)
    assert mi[0].ratio > mi[1].ratio  # the more severe visit scores further from healthy
    assert all(s.umap_path for s in rows)
    assert jobs.run_scoring(mi[0].recording_id, active_reference.id) == "scored"
    db.expire_all()
    assert db.query(Score).count() == 4  # re-scoring replaces, never duplicates
    auth.login()  # the pages on the embedded default (SQLite)
    page = client.get(f"/patients/{patient.id}/report").text
    for plot in ("score-plot", "blocks-plot", "umap-plot", "arm-plot"):
        assert f'id="{plot}"' in page
    assert "R-SYN-TEST" in page and "SYNTHETIC" in page
    rec_page = client.get(f"/recordings/{mi[0].recording_id}").text
    assert 'id="score-value"' in rec_page and "R-SYN-TEST" in rec_page


def test_reference_build_job(db: Any, tmp_path: Path) -> None:
    from app.services import references
    from app.services.demo import add_synthetic_healthy

    ids = add_synthetic_healthy(db, out_dir=tmp_path, subjects=3, seed=9, duration_s=12.0)
    ref = references.create_reference_set(db, recording_ids=ids, user=None)
    db.commit()
    assert ref.status == "building" and len(ref.members) == 3
    assert jobs.run_reference_build(ref.id) == "ready"
    db.expire_all()
    ref = db.get(ReferenceSet, ref.id)
    assert ref.baseline_b and ref.n_subjects == 3 and ref.content_hash
    assert ref.explained_variance["ratio"]
    assert (get_settings().media_root / ref.artifact_path).is_file()
    assert jobs.run_reference_build(ref.id) == "ready"  # idempotent
    references.activate(db, reference=ref)
    db.commit()
    assert scores.active_reference(db).id == ref.id


def test_reference_build_of_an_unanalysed_member_fails_with_reason(db: Any, factory: Any) -> None:
    from app.services import references

    recs = [
        factory("recording", healthy_subject_id=factory("healthy").id, status="done")
        for _ in range(2)
    ]
    ref = references.create_reference_set(db, recording_ids=[r.id for r in recs], user=None)
    db.commit()
    assert jobs.run_reference_build(ref.id) == "failed"
    db.expire_all()
    ref = db.get(ReferenceSet, ref.id)
    assert ref.status == "failed" and "has not been analysed" in ref.error_reason
    assert ref.artifact_path is None
