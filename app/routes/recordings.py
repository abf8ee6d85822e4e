"""Upload into a visit (or the healthy set), processing status, the recording page, downloads."""

from __future__ import annotations

import logging
from functools import partial
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response
from sqlalchemy.orm import Session
from starlette.requests import ClientDisconnect

from app.config import Settings
from app.deps import CsrfDep, CurrentUser, RecordingDep, SessionDep, SettingsDep, VisitDep
from app.models import HealthySubject, Recording, Status, User, Visit
from app.services import audit, jobs, recordings, results
from app.services.recordings import UploadError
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
) -> Response:
    """Stream the request body (the raw file) to storage; JSON answer for the page's XHR."""
    qp = request.query_params
    try:
        meta = recordings.parse_meta(
            hand=qp.get("hand", ""),
            side=qp.get("side", ""),
            block_count=qp.get("block_count", ""),
            filename=qp.get("filename", ""),
            camera_setup=qp.get("camera_setup", ""),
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
    await run_in_threadpool(_commit_and_enqueue, session, user, rec)
    log.info("recording %s uploaded (%d bytes)", rec.id, rec.size_bytes or 0)
    return JSONResponse({"ok": True, "id": rec.id, "url": f"/recordings/{rec.id}"}, status_code=201)


def _commit_and_enqueue(session: Session, user: User, rec: Recording) -> None:
    audit.record(session, user=user, action="upload", object_type="recording", object_id=rec.id)
    session.commit()  # the row exists before the job does
    jobs.enqueue_analysis(session, recording=rec)
    session.commit()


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
    return JSONResponse(recordings.status_payload(rec))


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
    rid = rec.id  # read before the row is deleted
    back = f"/visits/{rec.visit_id}" if rec.visit_id else f"/admin/healthy/{rec.healthy_subject_id}"
    recordings.delete_recording(session, recording=rec, settings=settings)
    audit.record(session, user=user, action="delete", object_type="recording", object_id=rid)
    session.commit()
    flash(request, f"Recording #{rid} deleted.")
    return RedirectResponse(back, status_code=303)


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
    return FileResponse(_artifact(rec, settings, f"overlays/{name}"))
