"""A recording's analysis in the database: the job's state on its row, and its results as rows.

Every function takes the caller's session and leaves committing to the caller, so a job (or the
demo, or a manual re-calibration) does its work in as many transactions as it needs, no more.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from app import storage
from app.models import AngleSeries, CameraSetup, Recording, RecordingCalibration, Status, utcnow
from worker.pipeline import artifacts
from worker.pipeline.calibration.setups import SavedSetup
from worker.pipeline.pose.base import Hand

RUNNING = (Status.calibrating.value, Status.pose.value, Status.scoring.value)


@dataclass(frozen=True)
class AnalysisJob:
    """What the pipeline needs to analyse one recording (read from its row, then detached)."""

    recording_id: int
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
        video=storage.media_path(recording.video_path or ""),
        hand=hand,
        setup=saved_setup(recording.camera_setup),
        out_dir=storage.analysis_dir(recording.id),
    )


def set_progress(
    session: Session, *, recording_id: int, status: str, stage: str, fraction: float
) -> None:
    """Progress of a running job; a finished (done/failed) recording is left alone."""
    rec = session.get(Recording, recording_id)
    if rec is None or rec.status in (Status.done.value, Status.failed.value):
        return
    rec.status, rec.stage, rec.progress = status, stage, float(fraction)


def fail(session: Session, *, recording_id: int, code: str, reason: str) -> None:
    rec = session.get(Recording, recording_id)
    if rec is None:
        return
    rec.status, rec.error_code, rec.error_reason = Status.failed.value, code, reason
    rec.finished_at = utcnow()


def finish(session: Session, *, recording: Recording) -> None:
    recording.status, recording.stage, recording.progress = Status.done.value, "done", 1.0
    recording.finished_at = utcnow()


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
    row.pitch_deg, row.roll_deg = cal.get("pitch_deg"), cal.get("roll_deg")
    row.confidence = cal.get("confidence")
    row.details = {k: v for k, v in cal.items() if k not in ("pitch_deg", "roll_deg", "method")}
    rel = storage.stored_path(folder)
    values = {
        "artifact_dir": rel,
        "frames_total": int(frames.get("total", 0)),
        "frames_valid": int(frames.get("valid", 0)),
        "valid_fraction": float(frames.get("valid_fraction", 0.0)),
        "fps": frames.get("fps"),
        "backend": backend.get("name"),
        "backend_version": backend.get("version"),
        "pipeline_version": summary.get("versions", {}).get("bbt-vision"),
        "warnings": {"items": list(summary.get("warnings", []))},
        "stats": summary.get("angles"),
    }
    if recording.angle_series is None:
        recording.angle_series = AngleSeries(**values)
    else:
        for k, v in values.items():
            setattr(recording.angle_series, k, v)
    recording.artifact_dir = rel
    if summary.get("media") and not recording.media:
        recording.media = summary["media"]


def mark_orphans_queued(session: Session) -> list[int]:
    """Recordings left in a running state (their worker died) set back to queued; their ids.
    The caller commits, then sends each one's analysis again (the job is idempotent)."""
    rows = list(session.scalars(select(Recording).where(Recording.status.in_(RUNNING))))
    for rec in rows:
        rec.status, rec.stage, rec.progress = Status.queued.value, "requeued", 0.0
    return [rec.id for rec in rows]
