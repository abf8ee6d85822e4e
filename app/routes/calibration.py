"""Calibration: the frame behind the overlay, manual corners, saved camera setups."""

from __future__ import annotations

import logging
from functools import partial

from fastapi import APIRouter, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, RedirectResponse, Response
from starlette.datastructures import FormData

from app.deps import (
    AdminUser,
    CameraSetupDep,
    CsrfDep,
    CurrentUser,
    FormDep,
    RecordingDep,
    SessionDep,
    SettingsDep,
)
from app.services import audit, calibration, face_privacy, jobs
from app.services.calibration import CalibrationFormError
from app.templating import flash, render

log = logging.getLogger(__name__)
router = APIRouter(dependencies=[CsrfDep])


def _field(form: FormData, name: str) -> str:
    value = form.get(name)
    return value if isinstance(value, str) else ""


@router.get("/recordings/{recording_id}/calibration/frame.jpg")
def calibration_frame(settings: SettingsDep, rec: RecordingDep) -> Response:
    path = calibration.frame_path(rec, settings, extract=True)
    if path is None:
        raise HTTPException(404, "This recording has no calibration frame.")
    path = face_privacy.served_image(path, path.parent, settings)
    return FileResponse(path, media_type="image/jpeg", headers={"Cache-Control": "no-cache"})


@router.post("/recordings/{recording_id}/calibration")
async def calibrate_by_hand(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    user: CurrentUser,
    rec: RecordingDep,
    form: FormDep,
) -> Response:
    """Four clicked top-rim corners -> pitch/roll, angles recalibrated, score re-queued."""
    back = RedirectResponse(f"/recordings/{rec.id}#calibration", status_code=303)
    text = _field(form, "corners")
    try:
        corners = calibration.parse_corners(text)
        cal = await run_in_threadpool(
            partial(calibration.apply_manual_calibration, session, recording=rec,
                    corners=corners, settings=settings)
        )  # fmt: skip
    except CalibrationFormError as exc:
        session.rollback()
        flash(request, f"Manual calibration not applied: {exc.message}", "error")
        return back
    audit.record(session, user=user, action="calibrate", object_type="recording",
                 object_id=rec.id, detail="corners")  # fmt: skip
    ref_id = calibration.rescore_target(session, recording=rec)
    session.commit()  # the new calibration and angles exist before the scoring job does
    message = f"Calibrated by hand: pitch {cal.pitch_deg:.1f}°, roll {cal.roll_deg or 0.0:.1f}°."
    if ref_id is not None:
        jobs.enqueue_scoring(recording_id=rec.id, reference_set_id=ref_id)
        message += " The score is being recomputed against the active reference."
    log.info("recording %s calibrated by hand", rec.id)
    flash(request, message)
    return back


@router.post("/recordings/{recording_id}/calibration/setup")
async def calibrate_from_setup(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    user: CurrentUser,
    rec: RecordingDep,
    form: FormDep,
) -> Response:
    """A saved camera setup applied to this recording: angles recalibrated, score re-queued."""
    back = RedirectResponse(f"/recordings/{rec.id}#calibration", status_code=303)
    try:
        setup_id = int(_field(form, "setup_id"))
    except ValueError:
        flash(request, "Choose a camera setup to apply.", "error")
        return back
    try:
        cal = await run_in_threadpool(
            partial(calibration.apply_setup_calibration, session, recording=rec,
                    setup_id=setup_id, settings=settings)
        )  # fmt: skip
    except CalibrationFormError as exc:
        session.rollback()
        flash(request, f"Camera setup not applied: {exc.message}", "error")
        return back
    audit.record(session, user=user, action="calibrate", object_type="recording",
                 object_id=rec.id, detail=f"setup {setup_id}")  # fmt: skip
    ref_id = calibration.rescore_target(session, recording=rec)
    session.commit()
    message = f"Calibrated from the camera setup: pitch {cal.pitch_deg:.1f}°."
    if ref_id is not None:
        jobs.enqueue_scoring(recording_id=rec.id, reference_set_id=ref_id)
        message += " The score is being recomputed against the active reference."
    flash(request, message)
    return back


@router.post("/recordings/{recording_id}/camera-setup")
def save_camera_setup(
    request: Request, session: SessionDep, user: CurrentUser, rec: RecordingDep, form: FormDep
) -> Response:
    name = _field(form, "name")
    try:
        setup = calibration.save_camera_setup(session, recording=rec, name=name, user=user)
    except CalibrationFormError as exc:
        session.rollback()
        flash(request, exc.message, "error")
        return RedirectResponse(f"/recordings/{rec.id}#calibration", status_code=303)
    audit.record(session, user=user, action="create", object_type="camera_setup",
                 object_id=setup.id, detail=f"from recording {rec.id}")  # fmt: skip
    session.commit()
    flash(request, f"Saved as camera setup “{setup.name}”; choose it when uploading.")
    return RedirectResponse(f"/recordings/{rec.id}#calibration", status_code=303)


@router.get("/camera-setups")
def camera_setup_list(request: Request, session: SessionDep, user: CurrentUser) -> Response:
    rows = calibration.list_camera_setups(session)
    return render(request, "camera_setups.html", {"setups": rows})


@router.post("/camera-setups/{setup_id}/delete")
def camera_setup_delete(
    request: Request, session: SessionDep, admin: AdminUser, setup: CameraSetupDep
) -> Response:
    """Admins remove a setup; recordings calibrated from it keep their calibration."""
    setup_id, before = setup.id, audit.snapshot(setup)
    name = calibration.delete_camera_setup(session, setup_id=setup_id)
    if name is None:
        raise HTTPException(404, "No such camera setup.")
    audit.record(session, user=admin, action="delete", object_type="camera_setup",
                 object_id=setup_id, changes=audit.deleted(before))  # fmt: skip
    session.commit()
    flash(request, f"Camera setup “{name}” deleted.")
    return RedirectResponse("/camera-setups", status_code=303)
