"""The recording page's calibration card: what was measured, whether it is trusted and applied,
why, and what can be drawn over the frame (only a trusted, applied estimate has a box to draw).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import object_session

from app.config import Settings
from app.models import Recording, RecordingCalibration, Status
from app.services.calibration import frame_path, list_camera_setups, stored_video
from worker.pipeline.calibration import AUTOMATIC_METHODS
from worker.pipeline.camera import LOW_CONFIDENCE


@dataclass(frozen=True)
class CalibrationView:
    """What the recording page shows about the calibration.

    ``trusted``/``applied`` follow summary.json's contract; rows written before it have
    neither and count as trusted when calibrated at ``LOW_CONFIDENCE`` or more. Nothing is drawn
    as "the box" (``box_points``, ``horizon``) unless the calibration is trusted and applied.
    """

    method: str
    pitch_deg: float | None
    roll_deg: float | None
    confidence: float | None
    trusted: bool
    applied: bool
    reason: str | None
    estimate: tuple[float, float] | None  # (pitch, roll) of an estimate that was withheld
    needs_manual: bool
    banner: str | None
    has_frame: bool
    image_size: tuple[int, int] | None  # the overlay's pixel space (the frame's, in practice)
    box_points: str  # SVG polygon points "x,y x,y ..." in image pixels, "" when none
    horizon: tuple[float, float, float, float] | None  # x1, y1, x2, y2 in image pixels
    can_calibrate: bool
    setup_name: str | None
    capture_url: str | None  # the phone capture page of the recording's visit
    setups: list[tuple[int, str]]  # saved camera setups (id, name) that can be applied


def _size(details: dict[str, Any]) -> tuple[int, int] | None:
    """The pixel space of the overlay's coordinates; None = the frame's own (set by the page)."""
    size = details.get("image_size")
    if size and len(size) == 2 and size[0] and size[1]:
        return int(size[0]), int(size[1])
    return None


def trust_of(row: RecordingCalibration | None) -> tuple[bool, bool]:
    """(trusted, applied) of a stored calibration, with the rule for rows from before trust
    existed: applied when it has a pitch, trusted when also confident (>= LOW_CONFIDENCE) or
    stated by a person."""
    if row is None:
        return False, False
    details = row.details or {}
    applied = bool(details.get("applied", row.pitch_deg is not None))
    if "trusted" in details:
        return bool(details["trusted"]) and applied, applied
    legacy = row.pitch_deg is not None and (
        (row.confidence or 0.0) >= LOW_CONFIDENCE or row.method not in AUTOMATIC_METHODS
    )
    return legacy, applied


def _banner(trusted: bool, applied: bool, reason: str | None, conf: float | None) -> str | None:
    if trusted and applied:
        return None
    why = (reason or "").removeprefix("Not applied: ").strip()
    if applied:  # analysed before untrusted estimates were withheld
        return (
            f"This recording's automatic calibration is not trusted (confidence {conf or 0.0:.2f})"
            " but was applied when it was analysed, so its trunk angle may be wrong. "
            "Calibrate it with one of the ways below."
        )
    text = (
        "This recording is uncalibrated: the camera pitch is unknown, so the trunk angle is "
        "relative to the camera, not to gravity."
    )
    if why:
        text += f" Why: {why[0].upper()}{why[1:]}"
        text += "" if text.endswith(".") else "."
    return text + " Calibrate it with one of the ways below."


def calibration_view(*, recording: Recording, settings: Settings) -> CalibrationView:
    cal = recording.calibration
    details: dict[str, Any] = dict(cal.details or {}) if cal else {}
    method = cal.method if cal else "uncalibrated"
    pitch = cal.pitch_deg if cal else None
    conf = cal.confidence if cal else None
    trusted, applied = trust_of(cal)
    reason = details.get("reason") or details.get("auto_error")
    reason = str(reason) if reason else None
    banner = _banner(trusted, applied, reason, conf)
    shown = trusted and applied  # only then is there a box and a horizon to draw
    corners = details.get("box_corners_px") or details.get("marker_corners_px") or []
    points = (
        " ".join(f"{float(x):.1f},{float(y):.1f}" for x, y in corners)
        if shown and len(corners) == 4
        else ""
    )
    hz = details.get("horizon_px") or []
    horizon = (
        (float(hz[0][0]), float(hz[0][1]), float(hz[1][0]), float(hz[1][1]))
        if shown and len(hz) == 2
        else None
    )
    est = details.get("estimate") or {}
    estimate = (
        (float(est["pitch_deg"]), float(est.get("roll_deg") or 0.0))
        if isinstance(est, dict) and est.get("pitch_deg") is not None
        else None
    )
    has_frame = frame_path(recording, settings) is not None or (
        recording.artifact_dir is not None and stored_video(recording, settings) is not None
    )  # an older recording's frame is extracted when first asked for
    setup = recording.camera_setup
    return CalibrationView(
        method=method,
        pitch_deg=pitch,
        roll_deg=cal.roll_deg if cal else None,
        confidence=conf,
        trusted=trusted,
        applied=applied,
        reason=reason,
        estimate=estimate,
        needs_manual=banner is not None,
        banner=banner,
        has_frame=has_frame,
        image_size=_size(details),
        box_points=points,
        horizon=horizon,
        can_calibrate=has_frame and recording.status == Status.done.value,
        setup_name=str(details.get("setup") or (setup.name if setup else "")) or None,
        capture_url=f"/visits/{recording.visit_id}/capture" if recording.visit_id else None,
        setups=[] if shown else _setup_choices(recording),
    )


def _setup_choices(recording: Recording) -> list[tuple[int, str]]:
    session = object_session(recording)
    if session is None:
        return []
    return [(row.id, row.name) for row in list_camera_setups(session)]
