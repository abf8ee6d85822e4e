"""Faces on what the app serves and stores: stored pictures blurred before they are served, and
the per-upload choice to keep only a face-blurred copy of the video.

Pictures written since faces are blurred say so in their summary.json (``faces_blurred``);
an analysis folder written before (or with blurring off) has its pictures blurred in place the
first time one is served while the setting is on, so no route ever sends an unblurred face.

An upload made with "a face-blurred copy only" (``media["blur_video"]``) gets, once its
analysis succeeded, a blurred copy in place of the original: the copy is written beside the
uploads (``write_blurred_copy``), swapped in on the row and in ``videos/`` in one transaction
(``swap_in_blurred``), and the original deleted after the commit. The analysis results stay
those of the original; a re-analysis reads the copy. The row's ``video_sha256`` becomes the
copy's, so the same original uploaded again is not recognised as a duplicate.
"""

from __future__ import annotations

import hashlib
import logging
import os
import secrets
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app import storage
from app.config import Settings
from app.services import analyses
from app.services.analyses import AnalysisJob
from app.services.recordings import BLUR_VIDEO
from worker.pipeline import artifacts, faces

log = logging.getLogger(__name__)
VIDEO_BLURRED = "video_faces_blurred"  # media key: the stored video is the face-blurred copy
VIDEO_BLUR_ERROR = "video_blur_error"  # media key: why the copy could not be made


def served_image(path: Path, folder: Path, settings: Settings) -> Path:
    """``path`` (a picture inside the analysis ``folder``), its faces blurred first when the
    folder's summary does not say they are and blurring is on (``settings.face_blur``)."""
    if not settings.face_blur:
        return path
    try:
        blurred = bool(artifacts.read_summary(folder).get("faces_blurred"))
    except (OSError, ValueError):
        blurred = False
    if not blurred:
        faces.ensure_blurred(path, settings.face_blur_params())
    return path


# ---- the face-blurred copy of the video, in place of the original ------------------------


def video_blur_wanted(session: Session, *, job: AnalysisJob) -> bool:
    """Whether the job's upload asked for a face-blurred copy only and does not have it yet."""
    rec = analyses.current(session, job=job)
    media = (rec.media or {}) if rec is not None else {}
    return bool(media.get(BLUR_VIDEO)) and not media.get(VIDEO_BLURRED)


def write_blurred_copy(
    job: AnalysisJob, settings: Settings, progress: Callable[[float], None] | None = None
) -> tuple[Path, dict[str, Any]]:
    """Write the face-blurred copy of the job's video to a part file in the upload folder (no
    database work; slow). The patient's head from the analysis keypoints is blurred on every
    frame besides the faces found. Returns (the part file, ``BlurReport.as_dict()``)."""
    from worker.pipeline import video_blur

    try:
        pose = artifacts.read_pose(job.out_dir)
        heads: video_blur.HeadTrack | None = video_blur.HeadTrack.from_keypoints(
            pose.times_s, pose.body_image
        )
    except (OSError, KeyError, ValueError):
        heads = None  # the face detectors alone
    settings.upload_tmp_dir.mkdir(parents=True, exist_ok=True)
    part = settings.upload_tmp_dir / f"{secrets.token_hex(12)}.blurred.mp4"
    try:
        report = video_blur.blur_video(job.video, part, heads, progress=progress)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    return part, report.as_dict()


def swap_in_blurred(
    session: Session, *, job: AnalysisJob, part: Path, report: dict[str, Any], settings: Settings
) -> tuple[AnalysisJob, Path, Path] | None:
    """Put the blurred copy ``part`` in place of the job's video (not committed).

    The copy moves to ``videos/<its sha256>-<id>.mp4``; the row's path, sha256, size and media
    facts become the copy's (``media`` keeps ``blur_video`` and gets ``video_faces_blurred``,
    ``original_deleted`` and the blur report). Returns (the job for the new video, the copy's
    path, the original's path: delete it once committed; remove the copy if the commit fails),
    or None when the recording is gone (the part file is then deleted).
    """
    from worker.pipeline import video

    rec = analyses.current(session, job=job)
    if rec is None:
        part.unlink(missing_ok=True)
        return None
    sha, size = _digest(part)
    facts = video.probe(part, video.VideoParams(min_duration_s=0.0, max_duration_s=1e9))
    dest = storage.video_path(sha, rec.id, ".mp4", settings)
    dest.parent.mkdir(parents=True, exist_ok=True)
    os.replace(part, dest)
    original = storage.media_path(rec.video_path or "", settings)
    media = {**(rec.media or {}), **artifacts.finite_json(facts.as_dict())}
    media.update({VIDEO_BLURRED: True, "original_deleted": True, "video_blur": report})
    rec.video_path = storage.stored_path(dest, settings)
    rec.video_sha256, rec.size_bytes, rec.media = sha, size, media
    return replace(job, video_sha256=sha, video=dest), dest, original


def note_blur_failure(session: Session, *, job: AnalysisJob, reason: str) -> None:
    """The copy could not be made: the original stays, and the page says why (not committed)."""
    rec = analyses.current(session, job=job)
    if rec is not None:
        rec.media = {**(rec.media or {}), VIDEO_BLUR_ERROR: reason}


def _digest(path: Path) -> tuple[str, int]:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest(), path.stat().st_size
