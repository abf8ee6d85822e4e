"""Record on the phone: the capture page of a visit, its gravity samples and its upload.

The page (``static/capture.js``) records with ``getUserMedia`` + ``MediaRecorder`` and samples
the phone's gravity through the recording; it posts the samples (``/capture/gravity``, a token
back) and then the video with that token (``/capture/recordings``). The upload is the visit's
ordinary one, except that the samples are moved beside the stored video before the analysis is
queued, so the worker calibrates from them (method ``device``).
"""

from __future__ import annotations

import logging
from functools import partial

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response
from starlette.requests import ClientDisconnect

from app import storage
from app.deps import CsrfDep, CurrentUser, SessionDep, SettingsDep, VisitDep
from app.services import capture, jobs, recordings
from app.services.capture import CaptureError
from app.services.recordings import SIDES, UploadError
from app.templating import render

log = logging.getLogger(__name__)
router = APIRouter(dependencies=[CsrfDep])


@router.get("/visits/{visit_id}/capture")
def capture_page(request: Request, user: CurrentUser, visit: VisitDep) -> Response:
    ctx = {"visit": visit, "patient": visit.patient, "sides": SIDES}
    return render(request, "capture.html", ctx)


@router.post("/visits/{visit_id}/capture/gravity")
async def capture_gravity(
    request: Request, settings: SettingsDep, user: CurrentUser, visit: VisitDep
) -> Response:
    """The phone's gravity samples, kept until their video arrives; answers {"token": ...}."""
    raw = await request.body()
    try:
        token = await run_in_threadpool(partial(capture.store_pending, raw, settings=settings))
    except CaptureError as exc:
        return JSONResponse({"ok": False, "error": exc.message}, status_code=400)
    return JSONResponse({"ok": True, "token": token}, status_code=201)


@router.post("/visits/{visit_id}/capture/recordings")
async def capture_upload(
    request: Request, session: SessionDep, settings: SettingsDep, user: CurrentUser, visit: VisitDep
) -> Response:
    """The recorded video (raw body), with ``?gravity=TOKEN`` from ``capture_gravity``."""
    qp = request.query_params
    await run_in_threadpool(jobs.release_connection, session)
    try:
        meta = recordings.parse_meta(hand=qp.get("hand", ""), side=qp.get("side", ""),
                                     block_count=qp.get("block_count", ""),
                                     filename=qp.get("filename", "capture.webm"))  # fmt: skip
        length = request.headers.get("content-length")
        stored = await recordings.stream_to_disk(
            request.stream(),
            settings=settings,
            declared_length=int(length) if length and length.isdigit() else None,
        )
        rec = await run_in_threadpool(
            partial(recordings.create_recording, session, settings=settings, stored=stored,
                    meta=meta, user=user, visit=visit)
        )  # fmt: skip
        assert rec.video_path is not None
        video = storage.media_path(rec.video_path, settings)
        attached = capture.attach(qp.get("gravity", ""), video, settings=settings)
    except ClientDisconnect:
        session.rollback()
        return JSONResponse({"ok": False, "error": "The upload was interrupted."}, status_code=400)
    except (UploadError, CaptureError) as exc:
        session.rollback()
        status = exc.status if isinstance(exc, UploadError) else 400
        return JSONResponse({"ok": False, "error": exc.message}, status_code=status)
    sent = await run_in_threadpool(
        partial(jobs.enqueue_upload, session, user=user, recording=rec, detail="phone capture")
    )
    log.info("recording %s captured on a phone (gravity: %s)", rec.id, attached)
    body = {"ok": True, "id": rec.id, "url": f"/recordings/{rec.id}", "queued": sent,
            "gravity": attached}  # fmt: skip
    return JSONResponse(body, status_code=201)
