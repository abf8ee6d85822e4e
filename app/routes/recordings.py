"""Upload into a visit (or the healthy set), processing status, the recording page, downloads;
deletion (soft, by any user) and the admin's page of deleted recordings (restore, purge)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from functools import partial
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response
from sqlalchemy.orm import Session
from starlette.requests import ClientDisconnect

from app.config import Settings
from app.deps import (
    AdminUser,
    CsrfDep,
    CurrentUser,
    Id,
    RecordingDep,
    SessionDep,
    SettingsDep,
    VisitDep,
)
from app.models import HealthySubject, Recording, Status, User, Visit
from app.services import audit, face_privacy, jobs, progress, recordings, results
from app.services.recordings import DeletionError, UploadError
from app.storage import media_path
from app.templating import flash, render
from worker.pipeline.artifacts import ANGLES_CSV, SUMMARY_JSON

log = logging.getLogger(__name__)
router = APIRouter(dependencies=[CsrfDep])
ANGLES_PNG = "angles.png"  # shown inline on the page; the others download
DOWNLOADS = {
    ANGLES_CSV: "text/csv",
    SUMMARY_JSON: "application/json",
    ANGLES_PNG: "image/png",
}


async def receive_upload(
    request: Request,
    session: SessionDep,
    settings: Settings,
    user: User,
    *,
    visit: Visit | None = None,
    healthy: HealthySubject | None = None,
    default_filename: str = "",
    after_store: Callable[[Recording], dict[str, object]] | None = None,
    detail: str | None = None,
) -> Response:
    """Stream the request body (the raw file) to storage; JSON answer for the page's XHR.

    ``after_store(recording)`` runs once the row and its video are stored, before the job is
    queued (the phone capture moves its gravity samples beside the video there); what it
    returns joins the answer. ``detail`` goes into the upload's audit event.

    No database connection is held while the body streams: the login and the visit were
    checked on ``session`` by the dependencies, which is committed and closed (its connection
    back to the pool) first; storing the row opens a new short transaction on it afterwards.
    """
    qp = request.query_params
    await run_in_threadpool(jobs.release_connection, session)
    try:
        meta = recordings.parse_meta(
            hand=qp.get("hand", ""),
            side=qp.get("side", ""),
            block_count=qp.get("block_count", ""),
            filename=qp.get("filename", default_filename),
            camera_setup=qp.get("camera_setup", ""),
            blur_video=qp.get("blur_video", ""),
        )
        length = request.headers.get("content-length")
        stored = await recordings.stream_to_disk(
            request.stream(),
            settings=settings,
            declared_length=int(length) if length and length.isdigit() else None,
        )
        # probing the file and the database work run off the event loop
        rec = await run_in_threadpool(
            partial(recordings.create_recording, session, settings=settings, stored=stored,
                    meta=meta, user=user, visit=visit, healthy_subject=healthy)
        )  # fmt: skip
        extra = after_store(rec) if after_store is not None else {}
    except ClientDisconnect:
        session.rollback()  # the part file is already gone (stream_to_disk cleans up)
        log.info("upload interrupted by the client")
        return JSONResponse({"ok": False, "error": "The upload was interrupted."}, status_code=400)
    except UploadError as exc:
        session.rollback()
        body: dict[str, object] = {"ok": False, "error": exc.message}
        if exc.existing_id:
            body["existing_url"] = f"/recordings/{exc.existing_id}"
        return JSONResponse(body, status_code=exc.status)
    sent = await run_in_threadpool(
        partial(jobs.enqueue_upload, session, user=user, recording=rec, detail=detail)
    )
    log.info("recording %s uploaded (%d bytes) %s", rec.id, rec.size_bytes or 0, extra or "")
    body = {"ok": True, "id": rec.id, "url": f"/recordings/{rec.id}", "queued": sent, **extra}
    if not sent:
        body["message"] = "Stored; the analysis starts when the job queue is back."
    return JSONResponse(body, status_code=201)


@router.post("/visits/{visit_id}/recordings")
async def upload_to_visit(
    request: Request, session: SessionDep, settings: SettingsDep, user: CurrentUser, visit: VisitDep
) -> Response:
    return await receive_upload(request, session, settings, user, visit=visit)


@router.get("/recordings/{recording_id}")
def recording_page(
    request: Request, session: SessionDep, settings: SettingsDep, user: CurrentUser,
    rec: RecordingDep,
) -> Response:  # fmt: skip
    audit.record(session, user=user, action="view", object_type="recording", object_id=rec.id)
    session.commit()
    ctx = results.recording_context(session, recording=rec, settings=settings)
    return render(request, "recording.html", ctx)


@router.get("/api/recordings/{recording_id}/status")
def recording_status(rec: RecordingDep) -> JSONResponse:
    return JSONResponse(progress.status_payload(rec))


@router.post("/recordings/{recording_id}/retry")
def recording_retry(session: SessionDep, user: CurrentUser, rec: RecordingDep) -> Response:
    if rec.status == Status.done.value:
        raise HTTPException(409, "This recording is already processed.")
    recordings.reset_for_retry(session, recording=rec)
    audit.record(session, user=user, action="retry", object_type="recording", object_id=rec.id)
    session.commit()
    jobs.enqueue_analysis(session, recording=rec)
    session.commit()
    return RedirectResponse(f"/recordings/{rec.id}", status_code=303)


@router.post("/recordings/{recording_id}/delete")
def recording_delete(
    request: Request, session: SessionDep, settings: SettingsDep, user: CurrentUser,
    rec: RecordingDep,
) -> Response:  # fmt: skip
    back = f"/visits/{rec.visit_id}" if rec.visit_id else f"/admin/healthy/{rec.healthy_subject_id}"
    recordings.delete_recording(session, recording=rec, user=user)
    session.commit()
    days = settings.deleted_retention_days
    flash(request, f"Recording #{rec.id} deleted. An admin can restore it for {days} days.")
    return RedirectResponse(back, status_code=303)


DELETED_PAGE = "/admin/recordings/deleted"


@router.get(DELETED_PAGE)
def deleted_list(
    request: Request, session: SessionDep, settings: SettingsDep, admin: AdminUser
) -> Response:
    rows = recordings.deleted_recordings(session, settings=settings)
    ctx = {"rows": rows, "retention_days": settings.deleted_retention_days}
    return render(request, "admin_deleted.html", ctx)


def _deleted_or_404(session: Session, recording_id: int) -> Recording:
    rec = recordings.get_deleted(session, recording_id=recording_id)
    if rec is None:
        raise HTTPException(404, "No such deleted recording.")
    return rec


@router.post("/admin/recordings/{recording_id}/restore")
def deleted_restore(
    request: Request, session: SessionDep, admin: AdminUser, recording_id: Id
) -> Response:
    rec = _deleted_or_404(session, recording_id)
    try:
        recordings.restore_recording(session, recording=rec, user=admin)
    except DeletionError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse(DELETED_PAGE, status_code=303)
    session.commit()
    flash(request, f"Recording #{recording_id} restored.")
    return RedirectResponse(f"/recordings/{recording_id}", status_code=303)


@router.post("/admin/recordings/{recording_id}/purge")
def deleted_purge(
    request: Request, session: SessionDep, settings: SettingsDep, admin: AdminUser,
    recording_id: Id,
) -> Response:  # fmt: skip
    rec = _deleted_or_404(session, recording_id)
    try:
        recordings.purge_recording(session, recording=rec, user=admin, settings=settings)
    except DeletionError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse(DELETED_PAGE, status_code=303)
    session.commit()
    flash(request, f"Recording #{recording_id} purged: its video and results are gone.")
    return RedirectResponse(DELETED_PAGE, status_code=303)


def _artifact(rec: Recording, settings: Settings, rel: str) -> Path:
    """A file inside the recording's analysis folder (never outside it), or 404."""
    if not rec.artifact_dir:
        raise HTTPException(404, "Not analysed yet.")
    base = media_path(rec.artifact_dir, settings)
    path = (base / rel).resolve()
    if not path.is_relative_to(base.resolve()) or not path.is_file():
        raise HTTPException(404, "No such file.")
    return path


@router.get("/recordings/{recording_id}/files/{name}")
def recording_file(
    session: SessionDep, settings: SettingsDep, user: CurrentUser, rec: RecordingDep, name: str
) -> Response:
    if name not in DOWNLOADS:
        raise HTTPException(404, "No such file.")
    path = _artifact(rec, settings, name)
    audit.record(
        session,
        user=user,
        action="download",
        object_type="recording",
        object_id=rec.id,
        detail=name,
    )
    session.commit()
    dl = name != ANGLES_PNG
    return FileResponse(
        path, media_type=DOWNLOADS[name], filename=f"recording-{rec.id}-{name}" if dl else None
    )


@router.get("/recordings/{recording_id}/overlays/{name}")
def recording_overlay(settings: SettingsDep, rec: RecordingDep, name: str) -> Response:
    if "/" in name or not name.endswith((".png", ".jpg")):
        raise HTTPException(404, "No such file.")
    path = _artifact(rec, settings, f"overlays/{name}")
    return FileResponse(face_privacy.served_image(path, path.parent.parent, settings))
