"""A recording's analysis in the database: the job's state on its row, and its results as rows.

Every function takes the caller's session and leaves committing to the caller, so a job (or the
demo, or a manual re-calibration) does its work in as many transactions as it needs, no more.

A job writes only to the upload it started on: every write goes through ``current``, which
locks the row and checks it still exists, is not deleted and holds the same video; and "done"
counts only for the video it was reached on (``is_done``), so one patient's results can never
land on, or stand in for, another recording's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.orm import Session

from app import storage
from app.models import (
    INCLUDE_DELETED,
    AngleSeries,
    CameraSetup,
    Recording,
    RecordingCalibration,
    Status,
    utcnow,
)
from worker.pipeline import artifacts
from worker.pipeline.calibration.setups import SavedSetup
from worker.pipeline.pose.base import Hand


@dataclass(frozen=True)
class AnalysisJob:
    """What the pipeline needs to analyse one recording (read from its row, then detached);
    ``video_sha256`` names the upload, so results land only on it."""

    recording_id: int
    video_sha256: str | None
    video: Path
    hand: Hand
    setup: SavedSetup | None
    out_dir: Path


def start(session: Session, *, recording: Recording) -> AnalysisJob:
    """Mark a new attempt (status calibrating, counters reset) and return the job's inputs."""
    recording.status, recording.stage, recording.progress = (
        Status.calibrating.value,
        "calibrating",
        0.0,
    )
    recording.error_code = recording.error_reason = None
    recording.attempts += 1
    recording.started_at = utcnow()
    hand: Hand = "left" if recording.hand == "left" else "right"
    return AnalysisJob(
        recording_id=recording.id,
        video_sha256=recording.video_sha256,
        video=storage.media_path(recording.video_path or ""),
        hand=hand,
        setup=saved_setup(recording.camera_setup),
        out_dir=storage.analysis_dir(recording.id),
    )


def is_done(recording: Recording) -> bool:
    """Analysed to the end, for the video it holds now (a job skips such a recording)."""
    return (
        recording.status == Status.done.value
        and recording.analysed_sha256 == recording.video_sha256
    )


def current(session: Session, *, job: AnalysisJob) -> Recording | None:
    """The job's recording, locked until the caller commits, if the job may still write to it:
    it exists, is not deleted and holds the video the job started on. None otherwise (the
    caller then drops its results)."""
    rec = session.get(Recording, job.recording_id, with_for_update=True)
    if rec is None or rec.deleted_at is not None or rec.video_sha256 != job.video_sha256:
        return None
    return rec


def exists(session: Session, *, recording_id: int) -> bool:
    """Whether the row is still there at all, deleted or not (False once purged)."""
    opts = {INCLUDE_DELETED: True}
    return session.get(Recording, recording_id, execution_options=opts) is not None


def set_progress(
    session: Session, *, job: AnalysisJob, status: str, stage: str, fraction: float
) -> bool:
    """Progress of a running job (a finished recording is left alone). False when the job's
    recording is gone (deleted or another upload): the job should stop."""
    rec = current(session, job=job)
    if rec is None:
        return False
    if rec.status not in (Status.done.value, Status.failed.value):
        rec.status, rec.stage, rec.progress = status, stage, float(fraction)
    return True


def fail(session: Session, *, job: AnalysisJob, code: str, reason: str) -> None:
    rec = current(session, job=job)
    if rec is None:
        return
    rec.status, rec.error_code, rec.error_reason = Status.failed.value, code, reason
    rec.finished_at = utcnow()


def finish(session: Session, *, recording: Recording, job: AnalysisJob) -> None:
    """Done, for the video the job analysed."""
    recording.status, recording.stage, recording.progress = Status.done.value, "done", 1.0
    recording.analysed_sha256 = job.video_sha256
    recording.finished_at = utcnow()


def store_result(session: Session, *, job: AnalysisJob, folder: Path) -> Recording | None:
    """``store`` the job's analysis folder on its recording, if the job may still write to it
    (``current``); the recording, or None when its results must be dropped."""
    rec = current(session, job=job)
    if rec is not None:
        store(session, recording=rec, folder=folder)
    return rec


def saved_setup(row: CameraSetup | None) -> SavedSetup | None:
    """The pipeline's view of a stored camera setup (None for None)."""
    if row is None:
        return None
    size = (row.image_width, row.image_height) if row.image_width and row.image_height else None
    return SavedSetup(
        name=row.name,
        pitch_deg=row.pitch_deg,
        roll_deg=row.roll_deg,
        method=row.method,
        confidence=row.confidence,
        image_size=size,
        focal_px=row.focal_px,
        source=row.source or "",
        created=row.created_at.isoformat(timespec="seconds") if row.created_at else "",
    )


def store(session: Session, *, recording: Recording, folder: Path) -> None:
    """Copy an analysis folder's summary into the recording's calibration and angle-series rows
    (created or replaced)."""
    summary = artifacts.read_summary(folder)
    cal = summary.get("calibration", {})
    frames = summary.get("frames", {})
    backend = summary.get("backend", {})
    method = str(cal.get("method", "uncalibrated"))
    if recording.calibration is None:
        recording.calibration = RecordingCalibration(method=method)
    row = recording.calibration
    row.method = method
    row.pitch_deg, row.roll_deg = finite(cal.get("pitch_deg")), finite(cal.get("roll_deg"))
    row.confidence = finite(cal.get("confidence"))
    row.details = artifacts.finite_json(
        {k: v for k, v in cal.items() if k not in ("pitch_deg", "roll_deg", "method")}
    )
    rel = storage.stored_path(folder)
    fps = finite(frames.get("fps"))
    values = {
        "artifact_dir": rel,
        "frames_total": int(frames.get("total") or 0),
        "frames_valid": int(frames.get("valid") or 0),
        "valid_fraction": finite(frames.get("valid_fraction")) or 0.0,
        "fps": fps,
        "backend": backend.get("name"),
        "backend_version": backend.get("version"),
        "pipeline_version": summary.get("versions", {}).get("bbt-vision"),
        "warnings": {"items": list(summary.get("warnings", []))},
        "stats": artifacts.finite_json(summary.get("angles")),
    }
    if recording.angle_series is None:
        recording.angle_series = AngleSeries(**values)
    else:
        for k, v in values.items():
            setattr(recording.angle_series, k, v)
    recording.artifact_dir = rel
    if summary.get("media") and not recording.media:
        recording.media = artifacts.finite_json(summary["media"])


def finite(x: object) -> float | None:
    """A number for a float column: None for a missing, NaN or infinite value."""
    if not isinstance(x, int | float) or isinstance(x, bool):
        return None
    return float(x) if math.isfinite(x) else None
