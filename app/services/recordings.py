"""Recordings: streamed upload to storage, the row, the job; status and retry; deletion.

An upload is written to ``media/tmp/<random>.part`` while it is hashed and counted; only a
complete, probed, non-duplicate file gets a row and is moved to
``media/videos/<sha256>-<recording id>.<ext>`` (a file of its own, so removing one recording's
video never removes another's). Anything else deletes the part file, so nothing is left
half-written. "Non-duplicate" is a database constraint (one live recording per video), so
uploads of one file at the same moment give one recording and "already uploaded" answers.

Deletion is soft (``delete_recording``): the recording disappears from every list, report and
job but keeps its files for ``deleted_retention_days``; after that an admin can
``purge_recording`` it (row, video, analysis folder and any work folders gone) or, before,
``restore_recording`` it. Each step is audited with the recording's values before it.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import os
import secrets
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app import storage
from app.config import Settings
from app.models import (
    INCLUDE_DELETED,
    SIDES,
    CameraSetup,
    HealthySubject,
    Recording,
    Status,
    User,
    Visit,
    utcnow,
)
from app.services import audit
from worker.pipeline.calibration.device import sidecar_path

log = logging.getLogger(__name__)
BLUR_VIDEO = "blur_video"  # media key: the uploader asked for a face-blurred copy only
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
    blur_video: bool = False  # keep only a face-blurred copy of the video (services.face_privacy)


@dataclass(frozen=True)
class StoredFile:
    path: Path
    sha256: str
    size: int


def parse_meta(
    *,
    hand: str,
    side: str,
    block_count: str,
    filename: str,
    camera_setup: str = "",
    blur_video: str = "",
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
        text = camera_setup.strip()
        # ids are 32-bit in the database: anything longer is not one of ours (and must not 500)
        if not (text.isascii() and text.isdigit() and len(text) <= 10 and int(text) < 2**31):
            raise UploadError("Choose a camera setup from the list.")
        setup_id = int(text)
    if blur_video not in ("", "0", "1"):
        raise UploadError("Choose whether to keep the original video or a face-blurred copy.")
    ext = Path(filename or "").suffix.lower()
    return UploadMeta(
        hand, side or None, count, ext if ext in VIDEO_EXTENSIONS else ".mp4", setup_id,
        blur_video=blur_video == "1",
    )  # fmt: skip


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


LIVE_VIDEO_INDEX = "uq_recordings_live_video"


def find_duplicate(session: Session, *, sha256: str) -> Recording | None:
    """The live (not deleted) recording of this video, if any."""
    q = select(Recording).where(Recording.video_sha256 == sha256, Recording.deleted_at.is_(None))
    return session.scalar(q.limit(1))


def _already_uploaded(session: Session, sha256: str) -> UploadError:
    dup = find_duplicate(session, sha256=sha256)
    if dup is None:  # the other upload of it is still being stored
        return UploadError("This file is being uploaded already.", 409)
    return UploadError(
        f"This file was already uploaded (recording #{dup.id}).", 409, existing_id=dup.id
    )


def _is_live_video_clash(exc: IntegrityError) -> bool:
    text = str(exc.orig)
    return LIVE_VIDEO_INDEX in text or "recordings.video_sha256" in text


def probe_upload(stored: StoredFile, *, settings: Settings) -> dict[str, object]:
    """Check that the part file is a usable video; raises UploadError with the reason."""
    from worker.pipeline import video
    from worker.pipeline.errors import PipelineError

    params = video.VideoParams(
        min_duration_s=settings.min_video_seconds, max_duration_s=settings.max_video_seconds
    )
    from worker.pipeline.artifacts import finite_json

    try:
        info = video.probe(stored.path, params)
    except PipelineError as exc:
        raise UploadError(exc.reason, 422) from None
    media: dict[str, object] = finite_json(info.as_dict())  # never NaN in a JSON column
    return media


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
    """Probe, refuse duplicates, add the row, then move the file into place (not committed).

    The part file is always gone afterwards: moved into storage or deleted. A duplicate is
    refused by the database itself (``uq_recordings_live_video``), so of several uploads of one
    file at once exactly one gets a row; the others raise the 409 ``UploadError`` (after
    rolling the session back).
    """
    try:
        if (
            meta.camera_setup_id is not None
            and session.get(CameraSetup, meta.camera_setup_id) is None
        ):
            raise UploadError("The chosen camera setup no longer exists; choose another.")
        if find_duplicate(session, sha256=stored.sha256) is not None:
            raise _already_uploaded(session, stored.sha256)
        media = probe_upload(stored, settings=settings)
        if meta.blur_video:  # done by the job once the analysis succeeded (face_privacy)
            media[BLUR_VIDEO] = True
        rec = Recording(
            visit_id=visit.id if visit else None,
            healthy_subject_id=healthy_subject.id if healthy_subject else None,
            hand=meta.hand,
            side=meta.side,
            block_count=meta.block_count,
            video_sha256=stored.sha256,
            size_bytes=stored.size,
            media=media,
            status=Status.queued.value,
            uploaded_by_id=user.id,
            camera_setup_id=meta.camera_setup_id,
        )
        session.add(rec)
        try:
            session.flush()
        except IntegrityError as exc:
            if not _is_live_video_clash(exc):
                raise
            session.rollback()
            raise _already_uploaded(session, stored.sha256) from None
        dest = storage.video_path(stored.sha256, rec.id, meta.suffix, settings)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stored.path, dest)
        rec.video_path = storage.stored_path(dest, settings)
    finally:
        stored.path.unlink(missing_ok=True)
    return rec


def delete_recording(session: Session, *, recording: Recording, user: User | None) -> None:
    """Soft-delete: the recording leaves every list, report, score and job (a running analysis
    stops and stores nothing); its row and files stay until purged. Audited; not committed."""
    if recording.deleted_at is not None:
        return
    audit.record(
        session, user=user, action="delete", object_type="recording", object_id=recording.id,
        changes=audit.deleted(audit.snapshot(recording)),
    )  # fmt: skip
    recording.deleted_at = utcnow()
    recording.deleted_by_id = user.id if user else None
    session.flush()


class DeletionError(ValueError):
    """A restore or purge refused, with a message for the page."""


def purge_after(recording: Recording, settings: Settings) -> dt.datetime | None:
    """When a deleted recording may be purged (None: it is not deleted)."""
    if recording.deleted_at is None:
        return None
    deleted = recording.deleted_at
    if deleted.tzinfo is None:
        deleted = deleted.replace(tzinfo=dt.UTC)
    return deleted + dt.timedelta(days=settings.deleted_retention_days)


def get_deleted(session: Session, *, recording_id: int) -> Recording | None:
    """A deleted (not yet purged) recording by id; None for a live or unknown one."""
    rec = session.get(Recording, recording_id, execution_options={INCLUDE_DELETED: True})
    return rec if rec is not None and rec.deleted_at is not None else None


@dataclass(frozen=True)
class DeletedRow:
    recording: Recording
    deleted_by: str | None  # the e-mail of who deleted it
    purge_after: dt.datetime
    purgeable: bool


def deleted_recordings(
    session: Session, *, settings: Settings, now: dt.datetime | None = None
) -> list[DeletedRow]:
    """Deleted recordings awaiting purge, most recently deleted first."""
    now = now or utcnow()
    q = (
        select(Recording, User.email)
        .outerjoin(User, User.id == Recording.deleted_by_id)
        .where(Recording.deleted_at.is_not(None))
        .order_by(Recording.deleted_at.desc(), Recording.id.desc())
        .execution_options(**{INCLUDE_DELETED: True})
    )
    rows = []
    for rec, email in session.execute(q):
        after = purge_after(rec, settings)
        assert after is not None
        rows.append(DeletedRow(rec, email, after, after <= now))
    return rows


def restore_recording(session: Session, *, recording: Recording, user: User | None) -> None:
    """Undo a soft delete (refused when a later upload of the same file is live). Audited; not
    committed.

    Raises:
        DeletionError: the video was uploaded again since.
    """
    if recording.deleted_at is None:
        return
    dup = find_duplicate(session, sha256=recording.video_sha256) if recording.video_sha256 else None
    if dup is not None:
        raise DeletionError(
            f"Recording #{recording.id} cannot be restored: the same file was uploaded again "
            f"as recording #{dup.id}."
        )
    before = audit.snapshot(recording)
    recording.deleted_at = None
    recording.deleted_by_id = None
    session.flush()
    audit.record(
        session, user=user, action="restore", object_type="recording", object_id=recording.id,
        changes=audit.diff(before, audit.snapshot(recording)),
    )  # fmt: skip


def purge_recording(
    session: Session,
    *,
    recording: Recording,
    user: User | None,
    settings: Settings,
    now: dt.datetime | None = None,
) -> None:
    """Remove a deleted recording for good once its retention period is over: the row (its
    scores, calibration and angle rows cascade), its video (unless another row still names the
    same file, as duplicates from before uploads had files of their own do), its analysis
    folder and any work folders a killed job left. Audited; the caller commits.

    Raises:
        DeletionError: the recording is not deleted, or its retention period is not over.
    """
    from worker.pipeline import artifacts

    after = purge_after(recording, settings)
    if after is None:
        raise DeletionError(f"Recording #{recording.id} is not deleted.")
    if after > (now or utcnow()):
        raise DeletionError(
            f"Recording #{recording.id} can be purged from {after:%Y-%m-%d %H:%M} UTC "
            f"({settings.deleted_retention_days} days after it was deleted)."
        )
    rid, video = recording.id, recording.video_path
    audit.record(
        session, user=user, action="purge", object_type="recording", object_id=rid,
        changes=audit.deleted(audit.snapshot(recording)),
    )  # fmt: skip
    session.delete(recording)
    session.flush()
    if video:
        shared = select(func.count(Recording.id)).where(Recording.video_path == video)
        if not session.scalar(shared.execution_options(**{INCLUDE_DELETED: True})):
            path = storage.media_path(video, settings)
            path.unlink(missing_ok=True)
            sidecar_path(path).unlink(missing_ok=True)  # the phone's gravity samples
    artifacts.remove_analysis(storage.analysis_dir(rid, settings))


def reset_for_retry(session: Session, *, recording: Recording) -> None:
    """Back to queued so the task runs it again from the start."""
    recording.status = Status.queued.value
    recording.stage = None
    recording.progress = 0.0
    recording.error_code = None
    recording.error_reason = None
    recording.finished_at = None
    recording.updated_at = utcnow()
