"""Recordings: streamed upload to storage, the row, the job; status and retry.

An upload is written to ``media/tmp/<random>.part`` while it is hashed and counted; only a
complete, probed, non-duplicate file is moved to ``media/videos/<sha256>.<ext>`` and gets a
row. Anything else deletes the part file, so nothing is left half-written.
"""

from __future__ import annotations

import hashlib
import logging
import os
import secrets
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from app import storage
from app.config import Settings
from app.models import SIDES, CameraSetup, HealthySubject, Recording, Status, User, Visit, utcnow

log = logging.getLogger(__name__)
VIDEO_EXTENSIONS = (".mp4", ".mov", ".m4v", ".webm", ".mkv", ".avi")


class UploadError(ValueError):
    """An upload refused with a message for the page; ``status`` is the HTTP status."""

    def __init__(self, message: str, status: int = 400, existing_id: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.status = status
        self.existing_id = existing_id


@dataclass(frozen=True)
class UploadMeta:
    hand: str
    side: str | None
    block_count: int | None
    suffix: str  # the video's file extension (".mp4" when unknown)
    camera_setup_id: int | None = None


@dataclass(frozen=True)
class StoredFile:
    path: Path
    sha256: str
    size: int


def parse_meta(
    *, hand: str, side: str, block_count: str, filename: str, camera_setup: str = ""
) -> UploadMeta:
    if hand not in ("left", "right"):
        raise UploadError("Choose the hand tested (left or right).")
    if side and side not in SIDES:
        raise UploadError("Choose whether this is the more- (MI) or less-impaired (LI) side.")
    count: int | None = None
    if block_count.strip():
        try:
            count = int(block_count)
        except ValueError:
            raise UploadError("The block count must be a whole number.") from None
        if not 0 <= count <= 150:
            raise UploadError("The block count must be between 0 and 150.")
    setup_id: int | None = None
    if camera_setup.strip():
        if not camera_setup.strip().isdigit():
            raise UploadError("Choose a camera setup from the list.")
        setup_id = int(camera_setup)
    ext = Path(filename or "").suffix.lower()
    return UploadMeta(
        hand, side or None, count, ext if ext in VIDEO_EXTENSIONS else ".mp4", setup_id
    )


async def stream_to_disk(
    chunks: AsyncIterator[bytes], *, settings: Settings, declared_length: int | None
) -> StoredFile:
    """Write the body to a part file, hashing as it goes; enforce the size limit."""
    limit = settings.max_upload_bytes
    if declared_length is not None and declared_length > limit:
        raise UploadError(f"The file is larger than the {settings.max_upload_mb} MB limit.", 413)
    settings.upload_tmp_dir.mkdir(parents=True, exist_ok=True)
    part = settings.upload_tmp_dir / f"{secrets.token_hex(12)}.part"
    digest = hashlib.sha256()
    size = 0
    try:
        with part.open("wb") as fh:
            async for chunk in chunks:
                if not chunk:
                    continue
                size += len(chunk)
                if size > limit:
                    raise UploadError(
                        f"The file is larger than the {settings.max_upload_mb} MB limit.", 413
                    )
                digest.update(chunk)
                fh.write(chunk)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    if size == 0:
        part.unlink(missing_ok=True)
        raise UploadError("The file is empty.")
    return StoredFile(part, digest.hexdigest(), size)


def find_duplicate(session: Session, *, sha256: str) -> Recording | None:
    return session.scalar(select(Recording).where(Recording.video_sha256 == sha256).limit(1))


def probe_upload(stored: StoredFile, *, settings: Settings) -> dict[str, object]:
    """Check that the part file is a usable video; raises UploadError with the reason."""
    from worker.pipeline import video
    from worker.pipeline.errors import PipelineError

    params = video.VideoParams(
        min_duration_s=settings.min_video_seconds, max_duration_s=settings.max_video_seconds
    )
    try:
        info = video.probe(stored.path, params)
    except PipelineError as exc:
        raise UploadError(exc.reason, 422) from None
    return dict(info.as_dict())


def create_recording(
    session: Session,
    *,
    settings: Settings,
    stored: StoredFile,
    meta: UploadMeta,
    user: User,
    visit: Visit | None = None,
    healthy_subject: HealthySubject | None = None,
) -> Recording:
    """Probe, refuse duplicates, move the file into place and add the row (not committed).

    The part file is always gone afterwards: moved into storage or deleted.
    """
    try:
        if (
            meta.camera_setup_id is not None
            and session.get(CameraSetup, meta.camera_setup_id) is None
        ):
            raise UploadError("The chosen camera setup no longer exists; choose another.")
        dup = find_duplicate(session, sha256=stored.sha256)
        if dup is not None:
            raise UploadError(
                f"This file was already uploaded (recording #{dup.id}).", 409, existing_id=dup.id
            )
        media = probe_upload(stored, settings=settings)
        dest = storage.video_path(stored.sha256, meta.suffix, settings)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stored.path, dest)
    finally:
        stored.path.unlink(missing_ok=True)
    rec = Recording(
        visit_id=visit.id if visit else None,
        healthy_subject_id=healthy_subject.id if healthy_subject else None,
        hand=meta.hand,
        side=meta.side,
        block_count=meta.block_count,
        video_sha256=stored.sha256,
        video_path=storage.stored_path(dest, settings),
        size_bytes=stored.size,
        media=media,
        status=Status.queued.value,
        uploaded_by_id=user.id,
        camera_setup_id=meta.camera_setup_id,
    )
    session.add(rec)
    session.flush()
    return rec


def delete_recording(session: Session, *, recording: Recording, settings: Settings) -> None:
    """Delete the row (scores, calibration, angles cascade), its video and its analysis folder."""
    import shutil

    paths = [storage.media_path(recording.video_path, settings)] if recording.video_path else []
    analysis = storage.analysis_dir(recording.id, settings)
    session.delete(recording)
    session.flush()
    for p in paths:
        p.unlink(missing_ok=True)
    shutil.rmtree(analysis, ignore_errors=True)


def reset_for_retry(session: Session, *, recording: Recording) -> None:
    """Back to queued so the task runs it again from the start."""
    recording.status = Status.queued.value
    recording.stage = None
    recording.progress = 0.0
    recording.error_code = None
    recording.error_reason = None
    recording.finished_at = None
    recording.updated_at = utcnow()


STALE_AFTER_S = 15 * 60


def is_stale(recording: Recording) -> bool:
    """Not finished and untouched for a long time: its worker probably died; offer a retry."""
    if recording.finished or recording.updated_at is None:
        return False
    updated = recording.updated_at
    if updated.tzinfo is None:
        updated = updated.replace(tzinfo=utcnow().tzinfo)
    return (utcnow() - updated).total_seconds() > STALE_AFTER_S


STAGE_LABELS = {
    "queued": "Queued",
    "calibrating": "Calibrating",
    "pose": "Pose",
    "scoring": "Scoring",
    "done": "Done",
    "failed": "Failed",
}


def status_payload(recording: Recording) -> dict[str, object]:
    label = STAGE_LABELS.get(recording.status, recording.status)
    if recording.status == Status.pose.value and recording.stage:
        label = recording.stage.capitalize()
    return {
        "id": recording.id,
        "status": recording.status,
        "stage": recording.stage,
        "progress": round(recording.progress, 4),
        "label": label,
        "finished": recording.finished,
        "error_code": recording.error_code,
        "error_reason": recording.error_reason,
    }
