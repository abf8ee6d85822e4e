"""Recording integrity on SQLite (the embedded default): ids never reused, a job writes only to
the upload it started on, "done" is per upload, deletion is soft with an audited purge,
duplicate uploads refused by the database even at the same moment, and the 0005 migration."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import shutil
import threading
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import create_engine, func, select, text

from app.config import get_settings
from app.db import session_scope
from app.models import INCLUDE_DELETED, AuditEvent, Recording, utcnow
from app.services import recordings, scores
from tests.clips import make_clip
from worker import jobs
from worker.pipeline import artifacts, synth

LATER = dt.timedelta(days=365)  # past any retention period


@pytest.fixture()
def other_clip(tmp_path: Path) -> Path:
    """Another patient's video (other content, so another hash)."""
    return make_clip(tmp_path / "other.mp4", duration_s=4.0)


@pytest.fixture()
def fake_pipeline(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """``analyze_file`` replaced by one that writes a synthetic analysis folder (no models);
    returns the ids of the recordings it analysed, in order."""
    calls: list[int] = []

    def analyze(path: Any, hand: Any, out_dir: Any, params: Any = None, **kw: Any) -> None:
        calls.append(int(Path(out_dir).name))
        synth.write_recording(synth.synthetic_recording(7, 0, duration_s=4.0), Path(out_dir),
                              plot=False)  # fmt: skip

    monkeypatch.setattr(jobs, "analyze_file", analyze)
    return calls


def _row(rid: int) -> Recording | None:
    """The row as it is in the database now, deleted or not (a fresh session)."""
    with session_scope() as s:
        rec = s.get(Recording, rid, execution_options={INCLUDE_DELETED: True})
        if rec is not None:
            _ = rec.angle_series, rec.scores, rec.calibration  # loaded before the session closes
        return rec


def _delete(rid: int, *, purge: bool = False) -> None:
    with session_scope() as s:
        rec = s.get(Recording, rid)
        assert rec is not None
        recordings.delete_recording(s, recording=rec, user=None)
        s.commit()
        if purge:
            rec = recordings.get_deleted(s, recording_id=rid)
            assert rec is not None
            recordings.purge_recording(
                s, recording=rec, user=None, settings=get_settings(), now=utcnow() + LATER
            )
            s.commit()


@pytest.mark.parametrize("stage", ["store", "progress"])
def test_recording_purged_during_its_job_lands_nothing_on_the_next_upload(
    db: Any, stored_recording: Any, blank_clip: Path, other_clip: Path, fake_pipeline: list[int],
    monkeypatch: pytest.MonkeyPatch, stage: str,
) -> None:  # fmt: skip
    """The issue's sequence: a recording's job is running; the recording is deleted (and
    purged, freeing its id on SQLite without AUTOINCREMENT); another patient's video is
    uploaded. The old job must write nothing to the new row (neither when it stores its
    results nor at its next progress write), and the new recording's own job must run."""
    first = stored_recording(blank_clip)
    later: dict[str, Any] = {}
    fake = jobs.analyze_file

    def analyze(path: Any, hand: Any, out_dir: Any, params: Any = None, **kw: Any) -> None:
        if int(Path(out_dir).name) == first.id and "second" not in later:
            _delete(first.id, purge=True)  # while the pose stage runs
            later["second"] = stored_recording(other_clip)
            if stage == "progress":
                kw["progress"]("pose", 0.5)  # the job notices here and stops
        fake(path, hand, out_dir, params, **kw)

    monkeypatch.setattr(jobs, "analyze_file", analyze)
    assert jobs.run_analysis(first.id) == "missing"
    second = later["second"]
    assert second.id > first.id  # ids are never reused
    row = _row(second.id)
    assert row is not None and row.status == "queued" and row.attempts == 0
    assert row.angle_series is None and row.artifact_dir is None and row.calibration is None
    assert row.analysed_sha256 is None and row.scores == []
    media = get_settings().media_root
    # the purged recording's results were dropped, not left on disk
    assert not (media / "analyses" / str(first.id)).exists()
    assert not list((media / "analyses").glob(f"{first.id}.*"))
    monkeypatch.setattr(jobs, "analyze_file", fake)
    assert jobs.run_analysis(second.id) == "done"  # its own job runs: not skipped as done
    row = _row(second.id)
    assert row is not None and row.status == "done" and row.attempts == 1
    assert row.analysed_sha256 == row.video_sha256 and row.angle_series is not None
    assert row.artifact_dir == f"analyses/{second.id}"


def test_recording_soft_deleted_during_its_job_stores_nothing(
    db: Any, stored_recording: Any, blank_clip: Path, fake_pipeline: list[int],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    first = stored_recording(blank_clip)
    real = jobs.analyze_file

    def analyze(path: Any, hand: Any, out_dir: Any, params: Any = None, **kw: Any) -> None:
        _delete(first.id)
        real(path, hand, out_dir, params, **kw)

    monkeypatch.setattr(jobs, "analyze_file", analyze)
    assert jobs.run_analysis(first.id) == "missing"
    row = _row(first.id)
    assert row is not None and row.deleted_at is not None
    assert row.angle_series is None and row.status != "done"
    # the same file may be uploaded again; that is a new recording with a job of its own
    monkeypatch.setattr(jobs, "analyze_file", real)
    again = stored_recording(blank_clip)
    assert again.id > first.id and again.video_path != row.video_path
    assert jobs.run_analysis(again.id) == "done"


def test_done_is_judged_per_upload(
    db: Any, stored_recording: Any, blank_clip: Path, fake_pipeline: list[int]
) -> None:
    rec = stored_recording(blank_clip)
    rec.status = "done"  # "done" left by a job on another upload: not this video's
    db.commit()
    assert jobs.run_analysis(rec.id) == "done"
    assert fake_pipeline == [rec.id]  # analysed, not skipped
    assert jobs.run_analysis(rec.id) == "done"
    assert fake_pipeline == [rec.id]  # now it is done for this video: skipped
    assert _row(rec.id).analysed_sha256 == rec.video_sha256  # type: ignore[union-attr]


def test_deleted_recording_leaves_lists_reports_and_scoring(
    db: Any, factory: Any, auth: Any, client: Any
) -> None:
    visit = factory("visit")
    kept = factory("recording", visit=visit, status="done", artifact_dir="analyses/x")
    gone = factory("recording", visit=visit, status="done", artifact_dir="analyses/y")
    recordings.delete_recording(db, recording=gone, user=None)
    db.commit()
    assert scores.scorable_recording_ids(db) == [kept.id]
    auth.login()
    page = client.get(f"/visits/{visit.id}").text
    assert f"#{kept.id}<" in page and f"#{gone.id}<" not in page
    assert client.get(f"/recordings/{gone.id}").status_code == 404
    assert client.get(f"/api/recordings/{gone.id}/status").status_code == 404
    assert client.get(f"/patients/{visit.patient_id}/report").status_code == 200
    with session_scope() as s:
        assert s.scalar(select(func.count(Recording.id))) == 1


def test_delete_is_soft_audited_and_purged_with_its_files(
    db: Any, stored_recording: Any, blank_clip: Path, fake_pipeline: list[int]
) -> None:
    settings = get_settings()
    rec = stored_recording(blank_clip)
    assert jobs.run_analysis(rec.id) == "done"
    media = settings.media_root
    video = media / rec.video_path
    folder = media / "analyses" / str(rec.id)
    killed = media / "analyses" / f"{rec.id}.tmp-123-456"  # a killed job's work folder
    killed.mkdir()
    neighbour = media / "analyses" / f"{rec.id}0"  # another recording's folder: kept
    neighbour.mkdir()
    _delete(rec.id)
    assert video.is_file() and folder.is_dir()  # kept for the retention period
    event = db.scalar(select(AuditEvent).where(AuditEvent.action == "delete"))
    before = event.changes["before"]
    assert before["hand"] == "right" and before["status"] == "done"
    assert before["video_sha256"] == rec.video_sha256
    with session_scope() as s:
        deleted = recordings.get_deleted(s, recording_id=rec.id)
        assert deleted is not None
        with pytest.raises(recordings.DeletionError, match="can be purged from"):
            recordings.purge_recording(s, recording=deleted, user=None, settings=settings)
        [row] = recordings.deleted_recordings(s, settings=settings)
        assert row.recording.id == rec.id and not row.purgeable
        recordings.purge_recording(
            s, recording=deleted, user=None, settings=settings, now=utcnow() + LATER
        )
        s.commit()
    assert _row(rec.id) is None
    assert not video.exists() and not folder.exists() and not killed.exists()
    assert neighbour.is_dir()
    assert db.scalar(select(AuditEvent).where(AuditEvent.action == "purge")).object_id == rec.id


def test_restore_refused_once_the_file_was_uploaded_again(
    db: Any, stored_recording: Any, blank_clip: Path
) -> None:
    first = stored_recording(blank_clip)
    _delete(first.id)
    again = stored_recording(blank_clip)
    with session_scope() as s:
        rec = recordings.get_deleted(s, recording_id=first.id)
        assert rec is not None
        with pytest.raises(recordings.DeletionError, match=f"recording #{again.id}"):
            recordings.restore_recording(s, recording=rec, user=None)
    _delete(again.id)
    with session_scope() as s:
        rec = recordings.get_deleted(s, recording_id=first.id)
        assert rec is not None
        recordings.restore_recording(s, recording=rec, user=None)
        s.commit()
    assert _row(first.id).deleted_at is None  # type: ignore[union-attr]


def test_same_file_uploaded_four_times_at_once_gives_one_recording(
    db: Any, factory: Any, blank_clip: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """All four pass the "already uploaded?" look-up before any row exists (the barrier in the
    probe holds them there); the database's unique index lets exactly one in."""
    from app.services import users
    from tests.conftest import PASSWORD

    settings = get_settings()
    visit = factory("visit")
    user = users.create_user(db, email="t@clinic.test", password=PASSWORD)
    db.commit()
    data = blank_clip.read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    barrier = threading.Barrier(4, timeout=30)
    real_probe = recordings.probe_upload

    def probe(stored: Any, *, settings: Any) -> dict[str, object]:
        barrier.wait()
        return real_probe(stored, settings=settings)

    monkeypatch.setattr(recordings, "probe_upload", probe)
    outcomes: list[Any] = []

    def upload(i: int) -> None:
        part = tmp_path / f"{i}.part"
        shutil.copyfile(blank_clip, part)
        stored = recordings.StoredFile(part, sha, len(data))
        meta = recordings.parse_meta(hand="right", side="MI", block_count="", filename="c.mp4")
        with session_scope() as s:
            try:
                rec = recordings.create_recording(
                    s, settings=settings, stored=stored, meta=meta, user=user, visit=visit
                )
                s.commit()
                outcomes.append(rec.id)
            except recordings.UploadError as exc:
                outcomes.append(exc)

    threads = [threading.Thread(target=upload, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    [rid] = [o for o in outcomes if isinstance(o, int)]
    refused = [o for o in outcomes if isinstance(o, recordings.UploadError)]
    assert len(refused) == 3
    assert all(e.status == 409 and e.existing_id == rid for e in refused)
    assert all("already uploaded" in e.message for e in refused)
    with session_scope() as s:
        assert s.scalar(select(func.count(Recording.id))) == 1
    videos = list((settings.media_root / "videos").iterdir())
    assert [v.name for v in videos] == [f"{sha}-{rid}.mp4"]
    assert not list(tmp_path.glob("*.part"))


# ---- the 0005 migration ------------------------------------------------------------------


def _sqlite(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'm.sqlite3'}"


def test_migration_keeps_every_row_and_ids_are_never_reused(tmp_path: Path) -> None:
    from app import migrate

    url = _sqlite(tmp_path)
    migrate.upgrade(url, "0004")
    engine = create_engine(url)
    with engine.begin() as c:
        c.execute(text("INSERT INTO patients (id, code, synthetic, created_at) "
                       "VALUES (1, 'P1', 0, '2026-01-01')"))  # fmt: skip
        c.execute(text("INSERT INTO visits (id, patient_id, date, created_at) "
                       "VALUES (1, 1, '2026-01-01', '2026-01-01')"))  # fmt: skip
        for rid, sha in ((1, "same"), (2, "same"), (3, "other")):  # 1 and 2: one file twice
            c.execute(
                text("INSERT INTO recordings (id, visit_id, hand, video_sha256, status, progress, "
                     "attempts, synthetic, created_at, updated_at) VALUES (:id, 1, 'left', :sha, "
                     "'done', 1, 0, 0, '2026-01-01', '2026-01-01')"),
                {"id": rid, "sha": sha},
            )  # fmt: skip
        c.execute(text("INSERT INTO calibrations (recording_id, method) VALUES (1, 'x')"))
        c.execute(text("INSERT INTO angle_series (recording_id, artifact_dir, frames_total, "
                       "frames_valid, valid_fraction) VALUES (2, 'a', 1, 1, 1.0)"))  # fmt: skip
    migrate.upgrade(url, "0005")
    with engine.begin() as c:
        for table in ("patients", "visits", "recordings"):
            ddl = c.execute(text("SELECT sql FROM sqlite_master WHERE name = :t"), {"t": table})
            assert "AUTOINCREMENT" in ddl.scalar_one()
        # the children survived recreating their parents
        assert c.execute(text("SELECT COUNT(*) FROM calibrations")).scalar() == 1
        assert c.execute(text("SELECT COUNT(*) FROM angle_series")).scalar() == 1
        rows = c.execute(text("SELECT id, deleted_at IS NOT NULL, analysed_sha256 "
                              "FROM recordings ORDER BY id")).fetchall()  # fmt: skip
        assert rows == [(1, 0, "same"), (2, 1, "same"), (3, 0, "other")]  # a duplicate hidden
        assert c.execute(text("SELECT detail FROM audit_events")).scalar() == (
            "duplicate upload of #1 (migration 0005)"
        )
        assert c.execute(text("PRAGMA foreign_key_check")).fetchall() == []
        c.execute(text("DELETE FROM recordings WHERE id = 3"))
        c.execute(text("INSERT INTO recordings (visit_id, hand, status, progress, attempts, "
                       "synthetic, created_at, updated_at) VALUES (1, 'left', 'queued', 0, 0, 0, "
                       "'2026-01-01', '2026-01-01')"))  # fmt: skip
        assert c.execute(text("SELECT MAX(id) FROM recordings")).scalar() == 4  # 3 not reused
        with pytest.raises(Exception, match="UNIQUE"):
            c.execute(text("UPDATE recordings SET video_sha256 = 'same' WHERE id = 4"))
    migrate.downgrade(url, "0004")
    with engine.begin() as c:
        assert c.execute(text("SELECT COUNT(*) FROM calibrations")).scalar() == 1
        assert c.execute(text("SELECT COUNT(*) FROM recordings")).scalar() == 3
    engine.dispose()


def test_head_keeps_autoincrement(tmp_path: Path) -> None:
    """A later migration that recreates one of these tables in batch mode must pass
    ``table_kwargs={"sqlite_autoincrement": True}`` (batch mode does not reflect it)."""
    from app import migrate

    url = _sqlite(tmp_path)
    migrate.upgrade(url)
    engine = create_engine(url)
    with engine.begin() as c:
        for table in ("patients", "visits", "recordings"):
            ddl = c.execute(text("SELECT sql FROM sqlite_master WHERE name = :t"), {"t": table})
            assert "AUTOINCREMENT" in ddl.scalar_one(), table
        index = c.execute(text("SELECT sql FROM sqlite_master WHERE name = :n"),
                          {"n": recordings.LIVE_VIDEO_INDEX}).scalar_one()  # fmt: skip
        assert "WHERE deleted_at IS NULL" in index
    engine.dispose()


def test_summary_and_rows_never_hold_nan(
    db: Any, stored_recording: Any, blank_clip: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "a"
    synth.write_recording(synth.synthetic_recording(3, 0, duration_s=4.0), folder, plot=False)
    summary = artifacts.read_summary(folder)
    summary.pop("schema")
    summary["frames"]["fps"] = float("nan")
    summary["media"] = {"duration_s": float("nan"), "fps": float("inf")}
    summary["calibration"]["confidence"] = float("nan")
    artifacts.write_summary(folder / artifacts.SUMMARY_JSON, summary)
    raw = (folder / artifacts.SUMMARY_JSON).read_text()
    assert "NaN" not in raw and "Infinity" not in raw
    json.loads(raw, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    rec = stored_recording(blank_clip)
    rec.media = None
    from app.services import analyses

    analyses.store(db, recording=rec, folder=folder)
    db.commit()
    assert rec.media == {"duration_s": None, "fps": None}
    assert rec.angle_series.fps is None and rec.calibration.confidence is None
