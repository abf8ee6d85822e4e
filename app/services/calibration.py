"""Calibration on the recording page: the overlay, manual corners, saved camera setups.

The job stores the frame the calibration looked at as ``calibration_frame.jpg`` in the
recording's analysis folder, at the frame's own size, so the box outline and horizon in
``Calibration.details`` (image pixels) and the corners a therapist clicks share its pixels.
A manual calibration is computed with the library's ``corners`` method and applied with
``artifacts.recalibrate`` (pose is not re-run) on a copy of the folder that is swapped in only
when it is complete, so a refused or failed calibration changes nothing.
"""

from __future__ import annotations

import logging
import os
import re
import secrets
import shutil
from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app import storage
from app.config import Settings
from app.models import CameraSetup, Recording, RecordingCalibration, Status, User
from app.services import analyses
from worker.pipeline import artifacts
from worker.pipeline.camera import Calibration as PipelineCalibration

log = logging.getLogger(__name__)


class CalibrationFormError(ValueError):
    """A manual calibration or camera setup refused, with the reason for the page."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


def analysis_folder(recording: Recording, settings: Settings) -> Path | None:
    return storage.media_path(recording.artifact_dir, settings) if recording.artifact_dir else None


def stored_video(recording: Recording, settings: Settings) -> Path | None:
    path = storage.media_path(recording.video_path, settings) if recording.video_path else None
    return path if path is not None and path.is_file() else None


def frame_path(recording: Recording, settings: Settings, *, extract: bool = False) -> Path | None:
    """The stored calibration frame, or None when the recording has none.

    With ``extract``, a recording analysed before frames were kept gets its frame now, decoded
    from its video (the calibration's best frame, else the first).
    """
    folder = analysis_folder(recording, settings)
    if folder is None or not folder.is_dir():
        return None
    path = folder / artifacts.CALIBRATION_FRAME
    if path.is_file():
        return path
    video_path = stored_video(recording, settings)
    if not extract or video_path is None:
        return None
    from worker.pipeline import video
    from worker.pipeline.analyze_file import calibration_frame
    from worker.pipeline.errors import PipelineError

    details = dict(recording.calibration.details or {}) if recording.calibration else {}
    try:
        info = video.probe(video_path, video.VideoParams(min_duration_s=0.0, max_duration_s=1e9))
    except PipelineError:
        return None
    rgb = calibration_frame(video_path, info, PipelineCalibration(None, details=details))
    return artifacts.write_calibration_frame(rgb, folder) if rgb is not None else None


NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def parse_corners(text: str) -> list[float]:
    """ "x1,y1,x2,y2,x3,y3,x4,y4" (any separators) -> eight numbers, or CalibrationFormError."""
    values = [float(v) for v in NUMBER.findall(text or "")]
    if len(values) != 8:
        n = len(values) // 2
        raise CalibrationFormError(
            f"Click exactly the four top-rim corners of the box ({n} point{'s' * (n != 1)} "
            "received)."
        )
    return values


def _read_rgb(path: Path) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise CalibrationFormError("The calibration frame could not be read; retry the analysis.")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def manual_calibration(
    *, recording: Recording, corners: list[float], settings: Settings
) -> PipelineCalibration:
    """Pitch and roll from four clicked corners on the stored frame (nothing is changed).

    Returns:
        the pipeline's Calibration (method "corners").

    Raises:
        CalibrationFormError: not analysed yet, no frame, or the library's CalibrationError reason.
    """
    from worker.pipeline.calibration import calibrate_frames
    from worker.pipeline.errors import CalibrationError

    if recording.status != Status.done.value or recording.artifact_dir is None:
        raise CalibrationFormError("Calibrate by hand once the recording has been analysed.")
    path = frame_path(recording, settings, extract=True)
    if path is None:
        raise CalibrationFormError("This recording has no calibration frame (its video is gone).")
    details = (recording.calibration.details or {}) if recording.calibration else {}
    index = int(details.get("best_frame", 0) or 0)
    try:
        return calibrate_frames([(index, _read_rgb(path))], "corners", corners=corners)
    except CalibrationError as exc:
        raise CalibrationFormError(exc.reason) from None


def apply_setup_calibration(
    session: Session, *, recording: Recording, setup_id: int, settings: Settings
) -> RecordingCalibration:
    """Apply a saved camera setup to an analysed recording (angles rewritten, no pose re-run),
    like ``apply_manual_calibration``; not committed.

    Raises:
        CalibrationFormError: no such setup, it does not fit this recording's frame shape, or
            it is not trusted; nothing was changed.
    """
    from worker.pipeline.calibration.setups import setup_to_calibration
    from worker.pipeline.errors import CalibrationError

    if recording.status != Status.done.value or recording.artifact_dir is None:
        raise CalibrationFormError("Apply a camera setup once the recording has been analysed.")
    row = session.get(CameraSetup, setup_id)
    if row is None:
        raise CalibrationFormError("That camera setup no longer exists.")
    setup = analyses.saved_setup(row)
    assert setup is not None
    media = recording.media or {}
    size = (int(media["width"]), int(media["height"])) if media.get("width") else None
    try:
        cal = setup_to_calibration(setup, size)
    except CalibrationError as exc:
        raise CalibrationFormError(exc.reason) from None
    if not cal.trusted:
        raise CalibrationFormError(str(cal.details.get("reason")))
    folder = analysis_folder(recording, settings)
    assert folder is not None
    try:
        _recalibrate_folder(folder, cal)
    except (OSError, ValueError, KeyError) as exc:
        log.warning("recording %s: setup recalibration failed (%s)", recording.id,
                    type(exc).__name__)  # fmt: skip
        raise CalibrationFormError(
            "The stored analysis could not be recalibrated; retry the analysis."
        ) from None
    recording.camera_setup_id = row.id
    analyses.store(session, recording=recording, folder=folder)
    assert recording.calibration is not None
    return recording.calibration


def _recalibrate_folder(folder: Path, cal: PipelineCalibration) -> None:
    """``artifacts.recalibrate`` on a copy of ``folder``, swapped in when complete."""
    token = secrets.token_hex(6)
    work = folder.with_name(f"{folder.name}.recal-{token}")
    old = folder.with_name(f"{folder.name}.old-{token}")
    shutil.copytree(folder, work)
    try:
        artifacts.recalibrate(work, cal)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    os.replace(folder, old)
    os.replace(work, folder)
    shutil.rmtree(old, ignore_errors=True)


def apply_manual_calibration(
    session: Session, *, recording: Recording, corners: list[float], settings: Settings
) -> RecordingCalibration:
    """Compute, apply (angles rewritten, no pose re-run) and store a manual calibration.

    The recording's Calibration and AngleSeries rows are updated (not committed); the caller
    commits and then queues the re-scoring.

    Raises:
        CalibrationFormError: the corners are refused; nothing was changed.
    """
    cal = manual_calibration(recording=recording, corners=corners, settings=settings)
    folder = analysis_folder(recording, settings)
    assert folder is not None
    try:
        _recalibrate_folder(folder, cal)
    except (OSError, ValueError, KeyError) as exc:
        log.warning("recording %s: recalibration failed (%s)", recording.id, type(exc).__name__)
        raise CalibrationFormError(
            "The stored analysis could not be recalibrated; retry the analysis."
        ) from None
    analyses.store(session, recording=recording, folder=folder)
    assert recording.calibration is not None
    return recording.calibration


def rescore_target(session: Session, *, recording: Recording) -> int | None:
    """The active reference to re-score a patient recording against, or None."""
    from app.services.scores import active_reference

    if recording.visit_id is None or recording.status != Status.done.value:
        return None
    active = active_reference(session)
    return active.id if active is not None else None


# ---- saved camera setups --------------------------------------------------------------------


def list_camera_setups(session: Session) -> list[CameraSetup]:
    return list(session.scalars(select(CameraSetup).order_by(CameraSetup.name)))


def save_camera_setup(
    session: Session, *, recording: Recording, name: str, user: User | None
) -> CameraSetup:
    """Store the recording's calibration as a named camera setup (added, not committed)."""
    from worker.pipeline.calibration.setups import setup_from_calibration
    from worker.pipeline.errors import CalibrationError

    name = " ".join((name or "").split())
    if not name:
        raise CalibrationFormError("Give the camera setup a name (e.g. “Room 2 tripod”).")
    if len(name) > 100:
        raise CalibrationFormError("The camera setup's name is too long (100 characters at most).")
    if session.scalar(select(CameraSetup.id).where(CameraSetup.name == name)) is not None:
        raise CalibrationFormError(f"A camera setup named {name!r} already exists.")
    row = recording.calibration
    if row is None or row.pitch_deg is None:
        raise CalibrationFormError("An uncalibrated result cannot be saved as a camera setup.")
    from app.services.calibration_view import trust_of

    trusted, applied = trust_of(row)
    if not (trusted and applied):
        raise CalibrationFormError(
            "This calibration is not trusted, so it cannot be saved as a camera setup."
        )
    details = dict(row.details or {})
    if not details.get("image_size") and recording.media:
        details["image_size"] = [recording.media.get("width"), recording.media.get("height")]
    cal = PipelineCalibration(
        row.pitch_deg, row.roll_deg or 0.0, row.method, row.confidence or 0.0, details, True
    )
    try:
        setup = setup_from_calibration(name, cal, source=f"recording #{recording.id}")
    except CalibrationError as exc:
        raise CalibrationFormError(exc.reason) from None
    size = setup.image_size
    out = CameraSetup(
        name=setup.name,
        pitch_deg=setup.pitch_deg,
        roll_deg=setup.roll_deg,
        method=setup.method,
        confidence=setup.confidence,
        image_width=size[0] if size else None,
        image_height=size[1] if size else None,
        focal_px=setup.focal_px,
        source=setup.source,
        created_by_id=user.id if user else None,
    )
    session.add(out)
    session.flush()
    return out


def delete_camera_setup(session: Session, *, setup_id: int) -> str | None:
    """Delete a setup (not committed); returns its name, or None when there is no such setup.

    Recordings uploaded with it keep their stored calibration; their link is cleared.
    """
    row = session.get(CameraSetup, setup_id)
    if row is None:
        return None
    name = row.name
    session.delete(row)
    session.flush()
    return name
